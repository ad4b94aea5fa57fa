"""The runner's recordings and its replay, hooked into the loop as the compare follower is.

The runner asks the :class:`Recorder` for each leader target (:meth:`Recorder.target`: the
generator's, or in a replay the recorded one), hands it each finished step
(:meth:`Recorder.after_step`: a row of the recording, the replay's check) and tells it each
change (:meth:`Recorder.event`); starting, replaying and seeking stay the runner's, since
they rebuild its loop. The recordings themselves (model, export, upload) are
:mod:`app.sim.recording`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from app.sim.config import LiveCfg
from app.sim.recording import COL, Recording, RecordingStore, row_of
from app.sim.replay import Replay
from drrl_core.loop import StepRecord

TARGET_RING = 256
"""Steps of IK targets kept (for each step's row of a recording): more than the look-ahead."""


class Recorder:
    """The recordings in memory, the one being recorded and the replay running (if any)."""

    def __init__(self, period_s: float):
        self.period_s = period_s
        self.store = RecordingStore()
        self.recording: Recording | None = None
        self.replay: Replay | None = None
        self.live_cfg: LiveCfg | None = None
        """The config to return to after a replay."""
        self._targets = np.zeros((TARGET_RING, 3))  # the IK's target of each recent step

    def target(self, t_s: float, generator: Callable[[float], np.ndarray]) -> np.ndarray:
        """The leader's target at loop time ``t_s``: the generator's, or in a replay the
        recorded one; recorded while a recording runs."""
        x = self.replay.next_target(t_s) if self.replay is not None else generator(t_s)
        if self.recording is not None:
            self.recording.targets.append((float(t_s), x.copy()))
        k = int(round(t_s / self.period_s))
        if k == 0:  # a (re)start: the leader rests on it through its look-ahead
            self._targets[:] = x
        else:
            self._targets[k % TARGET_RING] = x
        return x

    def after_step(self, rec: StepRecord, estimate_q, compare: dict | None, t_s: float) -> None:
        """A step finished: its row of the recording (stopped when full), the replay's check
        of the follower against the recorded one."""
        if self.recording is not None:
            target = self._targets[rec.step % TARGET_RING]
            self.recording.add_row(row_of(rec, target, estimate_q, compare, t_s, self.period_s))
            if self.recording.full:
                self.stop("full")
        if self.replay is not None:
            self.replay.check(rec.follower_q)

    def event(self, kind: str, **fields) -> None:
        """A change (config, target, fault, reset, divergence) into the running recording."""
        if self.recording is not None:
            self.recording.event(kind, **fields)

    def start(self, cfg: LiveCfg, seed: int, t_s: float) -> Recording:
        """A new recording from now (the runner rebuilds its loop right after: its targets are
        the first recorded)."""
        rec = Recording(self.store.new_id(), cfg, seed, self.period_s,
                        cfg.loop.action_delay_steps, t_s)  # fmt: skip
        self.recording = rec
        self.store.add(rec)
        return rec

    def stop(self, why: str) -> dict:
        rec, self.recording = self.recording, None
        rec.stopped = why
        return rec.summary()

    def summaries(self) -> list[dict]:
        return [r.summary() for r in reversed(self.store.list())]

    def frozen(self, rec_id: str) -> Recording:
        """The recording (``RecordingNotFound``); one still growing as what it holds now."""
        rec = self.store.get(rec_id)
        if rec is self.recording:
            rec = replace(rec, _rows=rec.rows.copy(), events=list(rec.events),
                          targets=list(rec.targets))  # fmt: skip
        return rec

    def keep(self, rec: Recording) -> dict:
        """Store an uploaded recording under a new id (a running recording stays)."""
        rec.id = self.store.new_id()
        self.store.add(rec, keep=self.recording)
        return rec.summary()

    def replayed_target(self) -> np.ndarray | None:
        """The replayed leader's target now (None outside a replay)."""
        rp = self.replay
        if rp is None:
            return None
        t0 = COL["target_x"]
        return rp.rec.rows[max(rp.i - 1, 0), t0 : t0 + 3].copy()

    def status(self, paused: bool) -> tuple[dict | None, dict | None]:
        """(the recording's, the replay's) readouts of ``GET /api/state``."""
        rec, rp = self.recording, self.replay
        recording = None if rec is None else {"id": rec.id, "t_s": rec.duration_s,
                                              "steps": rec.n}  # fmt: skip
        return recording, None if rp is None else rp.status(paused)

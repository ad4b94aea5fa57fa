"""The runner's recordings and its replay, hooked into the loop as the compare follower is.

The runner asks the :class:`Recorder` for each leader target (:meth:`Recorder.target`: the
generator's, or in a replay the recorded one), hands it each finished step
(:meth:`Recorder.after_step`: a row of the recording, the replay's check) and tells it each
change (:meth:`Recorder.event`); starting, replaying and seeking stay the runner's, since
they rebuild its loop. The recordings themselves (model, export, upload) are
:mod:`app.sim.recording`; their files in the data folder :mod:`app.sim.recording_files`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from app.sim.config import LiveCfg
from app.sim.recording import COL, Recording, RecordingStore, row_of
from app.sim.recording_files import SAVE_WAIT_S, RecordingFiles, RecordingSettings, log_line
from app.sim.replay import Replay
from drrl_core.loop import StepRecord

TARGET_RING = 256
"""Steps of IK targets kept (for each step's row of a recording): more than the look-ahead."""


class Recorder:
    """The recordings in memory (and in the data folder, with one), the one being recorded and
    the replay running (if any)."""

    def __init__(self, period_s: float, settings: RecordingSettings | None = None,
                 seed: int = 0, log: Callable[[str], None] = log_line):  # fmt: skip
        self.period_s = period_s
        self.settings = settings or RecordingSettings()
        self.log = log
        self.store = RecordingStore(self.settings.max_recordings)
        self.files: RecordingFiles | None = None
        if self.settings.folder is not None:
            self.files = RecordingFiles(self.settings.folder, log)
            loaded, highest = self.files.load(period_s, seed, self.settings.max_recording_s)
            self.store.ids_after(highest)
            for rec in loaded:
                self._add(rec)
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

    def _add(self, rec: Recording, keep: Recording | None = None) -> None:
        """Into the store; those the cap drops leave the folder too, and the log says so."""
        for old in self.store.add(rec, keep):
            where = " and its file" if self.files is not None and old.file else ""
            self.log(f"dropped {old.id}{where}: the oldest beyond --max-recordings "
                     f"{self.store.kept} (to keep {rec.id})")  # fmt: skip
            if self.files is not None:
                self.files.delete(old.id)

    def start(self, cfg: LiveCfg, seed: int, t_s: float) -> Recording:
        """A new recording from now (the runner rebuilds its loop right after: its targets are
        the first recorded)."""
        rec = Recording(self.store.new_id(), cfg, seed, self.period_s,
                        cfg.loop.action_delay_steps, t_s,
                        max_s=self.settings.max_recording_s)  # fmt: skip
        self.recording = rec
        self._add(rec)
        return rec

    def stop(self, why: str) -> dict:
        """End the recording; with a data folder its file is written (on the writer's
        thread: :meth:`wait_saved`)."""
        rec, self.recording = self.recording, None
        rec.stopped = why
        self._save(rec)
        return rec.summary()

    def _save(self, rec: Recording) -> None:
        if self.files is None:
            return
        if rec.n == 0:
            rec.save_error = "not saved: it has no steps"
            return
        self.files.save(rec)

    def wait_saved(self, rec: Recording, timeout_s: float = SAVE_WAIT_S) -> None:
        """Until ``rec``'s file is written or refused (call it outside the step's lock)."""
        if rec.saved_event is not None:
            rec.saved_event.wait(timeout_s)

    def flush(self, timeout_s: float = SAVE_WAIT_S) -> None:
        """Until every file asked for is written."""
        if self.files is not None:
            self.files.flush(timeout_s)

    def storage(self) -> dict:
        """Where the recordings are saved, the caps, what they dropped and the files the start
        refused (``GET /api/recordings/storage``)."""
        s, f = self.settings, self.files
        names, size = f.listing() if f is not None else ([], 0)
        return {
            "data_dir": None if s.data_dir is None else str(s.data_dir),
            "folder": None if f is None else str(f.folder),
            "persistent": f is not None and not f.error,
            "error": "" if f is None else f.error,
            "max_recordings": s.max_recordings,
            "max_recording_s": s.max_recording_s,
            "kept": len(self.store.list()),
            "files": names,
            "bytes": size,
            "dropped": list(self.store.drops),
            "refused": [] if f is None else list(f.refused),
        }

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
        """Store an uploaded recording under a new id (a running recording stays); saved to
        the data folder like one recorded here."""
        rec.id = self.store.new_id()
        rec.max_s = self.settings.max_recording_s
        self._add(rec, keep=self.recording)
        self._save(rec)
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

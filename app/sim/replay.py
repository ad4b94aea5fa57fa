"""A recording played back: its targets fed to the leader, its events applied at their steps,
each replayed step checked against the recorded one (:meth:`Replay.check`)."""

from __future__ import annotations

import numpy as np

from app.sim.recording import COL, REPLAYED, Recording
from drrl_core.panda import NUM_JOINTS


class Replay:
    """A recording played back: the leader's targets from the recording, the events at
    their steps, and each replayed step checked against the recorded one."""

    def __init__(self, rec: Recording):
        self.rec = rec
        self.rewind()

    def rewind(self) -> None:
        self.i = 0  # steps replayed
        self._target = 0  # targets consumed
        self._event = 0
        self.max_deviation_rad = 0.0
        self.desync = ""

    @property
    def done(self) -> bool:
        return self.i >= self.rec.n

    def next_target(self, t_s: float) -> np.ndarray:
        """The recorded target of this IK call (held past the end)."""
        targets = self.rec.targets
        if self._target >= len(targets):
            self.desync = self.desync or "the leader asked for more targets than recorded"
            return targets[-1][1].copy()
        t, x = targets[self._target]
        if abs(t - t_s) > 1e-9 and not self.desync:
            self.desync = f"target {self._target}: asked at t={t_s:.3f} s, recorded {t:.3f} s"
        self._target += 1
        return x.copy()

    def due_events(self) -> list[dict]:
        """The events to apply before the next step."""
        out = []
        events = self.rec.events
        while self._event < len(events) and events[self._event]["step"] <= self.i:
            e = events[self._event]
            self._event += 1
            if e["kind"] in REPLAYED:
                out.append(e)
        return out

    def check(self, follower_q: np.ndarray) -> None:
        """Compare the step just replayed with the recording's."""
        q0 = COL["follower_q1"]
        recorded = self.rec.rows[self.i, q0 : q0 + NUM_JOINTS]
        self.max_deviation_rad = max(self.max_deviation_rad,
                                     float(np.max(np.abs(follower_q - recorded))))  # fmt: skip
        self.i += 1

    def status(self, paused: bool) -> dict:
        return {
            "id": self.rec.id,
            "t_s": self.i * self.rec.period_s,
            "duration_s": self.rec.duration_s,
            "step": self.i,
            "steps": self.rec.n,
            "done": self.done,
            "paused": paused,
            "max_deviation_rad": self.max_deviation_rad,
            "desync": self.desync,
        }

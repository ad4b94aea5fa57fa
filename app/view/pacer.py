"""The view's frame rate, set by the simulation's real time: the loop first.

With software WebGL on 2 cores the browser paints under one frame a second whatever the
server sends, and every frame the view sends costs the simulation CPU it needs (the lecture
issue: real time 0.55-0.95 with a page open). So the view's rate follows the loop's
real-time factor, as TCP's window follows losses: halved while the loop is behind, raised a
step at a time while it keeps real time, between ``MIN_VIEW_HZ`` and ``VIEW_HZ``. On a
machine with room to spare it stays at ``VIEW_HZ``.
"""

from __future__ import annotations

VIEW_HZ = 30.0
"""The view's rate when the machine has room."""
MIN_VIEW_HZ = 2.0
"""The slowest the view goes: the robots still move, twice a second."""
BEHIND_RTF = 0.97
"""Below this real-time factor the loop is behind: the view's rate halves."""
KEEPING_RTF = 0.99
"""From this real-time factor on the loop keeps real time: the view's rate may rise."""
STEP_HZ = 1.0
"""The rise per decision while the loop keeps real time."""
DECIDE_EVERY_S = 1.0
"""Wall time between two decisions (the real-time factor covers the last ~2 s)."""


class ViewPacer:
    """``period_s(rtf, now_s)`` gives the view's next frame period from the loop's current
    real-time factor (0 while paused: a paused loop is never behind)."""

    def __init__(self, max_hz: float = VIEW_HZ, min_hz: float = MIN_VIEW_HZ):
        if not (0 < min_hz <= max_hz):
            raise ValueError(f"need 0 < min_hz <= max_hz, got {min_hz} and {max_hz}")
        self.max_hz, self.min_hz = max_hz, min_hz
        self.hz = max_hz
        self._next_decision_s: float | None = None

    def period_s(self, rtf: float, now_s: float) -> float:
        if self._next_decision_s is None:
            self._next_decision_s = now_s + DECIDE_EVERY_S
        elif now_s >= self._next_decision_s:
            self._next_decision_s = now_s + DECIDE_EVERY_S
            if 0 < rtf < BEHIND_RTF:
                self.hz = max(self.min_hz, self.hz / 2)
            elif rtf >= KEEPING_RTF or rtf == 0:
                self.hz = min(self.max_hz, self.hz + STEP_HZ)
        return 1.0 / self.hz

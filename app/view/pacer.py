"""The view's frame rate, set by the simulation's real time: the loop first.

With software WebGL on 2 cores the browser paints under one frame a second whatever the
server sends, and every frame the view sends costs the simulation CPU it needs (the lecture
issue: real time 0.55-0.95 with a page open). So the view's rate follows the loop's
real-time factor, as TCP's window follows losses: halved while the loop is behind, raised a
step at a time while it keeps real time, between ``MIN_VIEW_HZ`` and ``VIEW_HZ``.

The browser is the other end: one that paints slower than the view sends works through a
growing queue (CI, the loop at real time on a roomier machine: the view ran 36 s behind).
So the view's lag (:mod:`app.view.lag`, the slowest client's round trip through its queue)
counts as being behind too, as TCP reads a growing round trip. On a machine with room to
spare for both it stays at ``VIEW_HZ``.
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
LAG_BEHIND_S = 1.0
"""Above this view lag the browser is behind: the view's rate halves."""
LAG_KEEPING_S = 0.5
"""At or below this view lag the browser keeps up: the view's rate may rise."""
DECIDE_EVERY_S = 1.0
"""Wall time between two decisions (the real-time factor covers the last ~2 s)."""


class ViewPacer:
    """``period_s(rtf, now_s, lag_s)`` gives the view's next frame period from the loop's
    current real-time factor (0 while paused: a paused loop is never behind) and the view's
    lag behind the server (seconds; 0 with no browser connected)."""

    def __init__(self, max_hz: float = VIEW_HZ, min_hz: float = MIN_VIEW_HZ):
        if not (0 < min_hz <= max_hz):
            raise ValueError(f"need 0 < min_hz <= max_hz, got {min_hz} and {max_hz}")
        self.max_hz, self.min_hz = max_hz, min_hz
        self.hz = max_hz
        self._next_decision_s: float | None = None

    def period_s(self, rtf: float, now_s: float, lag_s: float = 0.0) -> float:
        if self._next_decision_s is None:
            self._next_decision_s = now_s + DECIDE_EVERY_S
        elif now_s >= self._next_decision_s:
            self._next_decision_s = now_s + DECIDE_EVERY_S
            if 0 < rtf < BEHIND_RTF or lag_s > LAG_BEHIND_S:
                self.hz = max(self.min_hz, self.hz / 2)
            elif (rtf >= KEEPING_RTF or rtf == 0) and lag_s <= LAG_KEEPING_S:
                self.hz = min(self.max_hz, self.hz + STEP_HZ)
        return 1.0 / self.hz

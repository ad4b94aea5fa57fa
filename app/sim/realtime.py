"""The runner's real-time thread: the loop stepped against the wall clock, and the measured
real-time factor.

A mixin of :class:`~app.sim.runner.LiveRunner` (``start``, ``stop`` and ``running`` are the
``Runner``'s); one step is the runner's ``_step_locked``, taken under its ``_lock``.
"""

from __future__ import annotations

import threading
import time

CATCH_UP_S = 0.5
"""Up to this far behind the wall clock, missed steps are made up at once (a busy machine
deschedules the thread for a few ms now and then); further behind, the schedule restarts
from now and the loss shows as a real-time factor below 1."""
RTF_MARK_S = 0.5
RTF_WINDOW_MARKS = 5
"""The real-time factor spans the last 4 marks, 0.5 s apart: about 2 s of wall time."""


class RealTime:
    """Steps the runner at the control rate (slowed by ``sim_speed``) on its daemon thread."""

    def _run(self, stop: threading.Event) -> None:
        """Step at the control rate against the wall clock. Late steps are caught up with at
        once; more than ``CATCH_UP_S`` behind, the schedule restarts from now (slower than
        real time, visible in ``realtime_factor``)."""
        next_t = time.perf_counter()
        while not stop.is_set():
            rp = self.recorder.replay
            if self.paused or (rp is not None and rp.done):
                self._rtf_marks.clear()
                time.sleep(0.01)
                next_t = time.perf_counter()
                continue
            with self._lock:
                self._step_locked()
                self._update_rtf()
            self._flush_notify()
            next_t += self.period_s / self.cfg.sim_speed  # slow motion stretches the schedule
            now = time.perf_counter()
            if next_t > now:
                time.sleep(next_t - now)
            elif now - next_t > CATCH_UP_S:
                next_t = now

    def _update_rtf(self) -> None:
        """Simulated over wall time across the last ~2 s (marks every 0.5 s)."""
        now = time.perf_counter()
        marks = self._rtf_marks
        if not marks or now - marks[-1][0] >= RTF_MARK_S:
            marks.append((now, self.total_steps))
            t0, k0 = marks[0]
            if now > t0:
                self.realtime_factor = (self.total_steps - k0) * self.period_s / (now - t0)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._thread.stop()

    @property
    def running(self) -> bool:
        return self._thread.running

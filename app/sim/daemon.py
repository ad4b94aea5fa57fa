"""One background loop on a daemon thread, started and stopped the same way everywhere (the
simulation's real-time loop and the 3D view's frame loop)."""

from __future__ import annotations

import threading
from collections.abc import Callable


class DaemonLoop:
    """Runs ``body(stop)`` on a daemon thread; ``body`` returns once ``stop`` is set.

    Daemon, so that a forgotten ``stop()`` never keeps the process alive; ``start`` and
    ``stop`` may be called any number of times.
    """

    def __init__(self, body: Callable[[threading.Event], None], name: str):
        self.body = body
        self.name = name
        self.stop_event = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is not None:
            return
        self.stop_event.clear()
        self._thread = threading.Thread(
            target=self.body, args=(self.stop_event,), name=self.name, daemon=True
        )
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        self.stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

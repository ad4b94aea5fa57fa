"""How far behind the server each browser's view runs: a round trip through its message queue.

viser's client applies the messages it receives in order, once per painted frame, so a
browser that paints slower than the view sends falls behind without the server noticing:
the socket drains into the browser's queue, the loop keeps real time, and the view shows
what happened seconds ago (CI saw the readout 36 s old, every GUI change late by as much).
A request through the same queue measures exactly that wait: viser's localStorage read
(``client.local_storage.get_item``) is answered when the client reaches it, behind every
message queued before it. The slowest driving client's round trip is the view's lag, which
:class:`app.view.pacer.ViewPacer` reads beside the loop's real-time factor. Spectators
(``app.view.roles``) are not probed: a class's slowest laptop must not slow the view of the
page that drives it (a spectator whose browser falls behind sees its own view late).
"""

from __future__ import annotations

import threading
import time

import viser

from app.sim.daemon import DaemonLoop
from app.view.roles import is_spectator

PROBE_EVERY_S = 0.5
"""Wall time between two rounds of probes."""
PROBE_TIMEOUT_S = 10.0
"""A client that has not answered after this long is given up on for this round (counted
this far behind): one stuck browser must not hold the view of the others for ever."""
PROBE_KEY = "drrl-lag-probe"
"""The localStorage key read (never written: the answer's value is unused)."""


class ViewLag:
    """Probes each connected client in turn, on its own thread.

    ``pending_s`` is the age of the probe in flight (0 when none is): while it grows, the
    client has not yet reached what was sent before it. ``lag_s`` is the larger of that and
    the last round's slowest round trip (0 with no client connected).
    """

    def __init__(self, server: viser.ViserServer, every_s: float = PROBE_EVERY_S,
                 timeout_s: float = PROBE_TIMEOUT_S):  # fmt: skip
        if not (every_s > 0 and timeout_s > 0):
            raise ValueError(f"need every_s > 0 and timeout_s > 0, got {every_s}, {timeout_s}")
        self.server = server
        self.every_s, self.timeout_s = every_s, timeout_s
        self.probes = 0
        self._last_s = 0.0
        self._sent_at: float | None = None
        self._thread = DaemonLoop(self._run, "drrl-view-lag")

    @property
    def pending_s(self) -> float:
        sent = self._sent_at
        return 0.0 if sent is None else time.perf_counter() - sent

    @property
    def lag_s(self) -> float:
        return max(self._last_s, self.pending_s)

    def probe_once(self) -> float:
        """One round over the connected driving clients; returns (and keeps) the slowest
        trip."""
        worst = 0.0
        for client in list(self.server.get_clients().values()):
            if is_spectator(self.server, client):
                continue
            t0 = self._sent_at = time.perf_counter()
            try:
                client.local_storage.get_item(PROBE_KEY, timeout=self.timeout_s)
            except TimeoutError:
                pass  # still queued: the client is at least timeout_s behind
            except RuntimeError:
                continue  # gone (or its browser refuses localStorage): not a lagging view
            finally:
                self._sent_at = None
            worst = max(worst, time.perf_counter() - t0)
        self._last_s = worst
        self.probes += 1
        return worst

    def _run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                self.probe_once()
            except Exception:  # noqa: BLE001  (a probe glitch must not stop the view)
                self._last_s, self._sent_at = 0.0, None
            stop.wait(self.every_s)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._thread.stop(timeout_s=self.timeout_s + 1.0)

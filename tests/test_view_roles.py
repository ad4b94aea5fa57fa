"""Which of the view's clients are spectators (``app/view/roles.py``), and the lag probe that
waits on the driving ones only (``app/view/lag.py``): a real viser server and bare clients."""

import time

import pytest
import viser
from websockets.sync.client import connect

from app.devtools import free_port
from app.view.lag import ViewLag
from app.view.roles import is_spectator
from app.web.proxy import UPSTREAM_WATCH_PATH
from tests.test_web_proxy import SUBPROTOCOL, _send

pytestmark = pytest.mark.slow


def _client(port: int, path: str):
    """A bare client of viser at ``path`` that counts as connected (its camera sent)."""
    ws = connect(f"ws://127.0.0.1:{port}{path}", subprotocols=[SUBPROTOCOL], proxy=None,
                 max_size=None, open_timeout=10)  # fmt: skip
    m = viser._messages
    _send(ws, m.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(1.0, 0.0, 0.0),
                                    fov=1.0, near=0.01, far=10.0, image_height=10,
                                    image_width=10, look_at=(0.0, 0.0, 0.0),
                                    up_direction=(0.0, 0.0, 1.0)))  # fmt: skip
    return ws


def test_the_view_tells_spectators_apart_and_its_lag_probe_waits_on_drivers_only():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    port = int(server.get_port())
    try:
        watcher = _client(port, UPSTREAM_WATCH_PATH)  # never answers a probe
        deadline = time.monotonic() + 10
        while len(server.get_clients()) < 1:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        (spectator,) = server.get_clients().values()
        assert is_spectator(server, spectator)
        lag = ViewLag(server, timeout_s=2.0)
        t0 = time.perf_counter()
        assert lag.probe_once() == 0.0
        assert time.perf_counter() - t0 < 1.0  # not waited on for its 2 s
        driver = _client(port, "/")  # a bare client does not answer either
        while len(server.get_clients()) < 2:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        drivers = [c for c in server.get_clients().values() if not is_spectator(server, c)]
        assert len(drivers) == 1
        assert lag.probe_once() >= 2.0  # a driving client is waited on, as before
        watcher.close()
        driver.close()
    finally:
        server.stop()

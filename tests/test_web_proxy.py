"""The 3D view through the API's port (``app/web/proxy.py``): viser on loopback only, its page and
WebSocket under ``/viser``, and no control path without the token when the server has one.
Spectators (a page at ``/?watch``): their socket passes nothing that changes the playground and
needs no token; the API refuses a spectator's change (``app/web/deps.py``).

Real servers on free loopback ports: a ``Playground`` with a token (as one bound beyond
loopback must have) and one without.
"""

import time
from pathlib import Path

import httpx
import msgspec
import pytest
import viser
import zstandard
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from app.devtools import can_bind, free_port
from app.web.deps import SPECTATOR_REFUSED, WATCH_HEADER
from app.web.proxy import COOKIE, WATCH_PATH, message_type
from app.web.server import Playground, ServeCfg

TOKEN = "proxy-test-token"
BEARER = {"Authorization": f"Bearer {TOKEN}"}
SUBPROTOCOL = f"viser-v{viser.__version__}"
VISER_HTML = Path(viser.__file__).parent / "client" / "build" / "index.html"

pytestmark = pytest.mark.slow


def _base(pg: Playground) -> str:
    return f"http://127.0.0.1:{pg.cfg.port}"


def _view_socket(pg: Playground, path: str = "/viser", **headers):
    return connect(f"ws://127.0.0.1:{pg.cfg.port}{path}", subprotocols=[SUBPROTOCOL],
                   additional_headers=headers, max_size=None, proxy=None,
                   open_timeout=10)  # fmt: skip


def _viser_messages(frame: bytes) -> list[dict]:
    """viser's wire format: sizes (2 x 8 bytes), zstd-compressed msgpack, raw buffers."""
    size = int.from_bytes(frame[:8], "little")
    n = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + n], max_output_size=size)
    return msgspec.msgpack.decode(inner)["messages"]


def _find_gui(ws, label: str, timeout_s: float = 20.0) -> dict:
    """Read viser's first messages until the GUI element labelled ``label`` arrives."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        frame = ws.recv(timeout=timeout_s)
        assert isinstance(frame, bytes)
        for m in _viser_messages(frame):
            if m.get("type", "").startswith("Gui") and m.get("props", {}).get("label") == label:
                return m
    raise AssertionError(f"no GUI element {label!r} among viser's first messages")


def _send(ws, msg) -> None:
    ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))


def _set_gui(ws, uuid: str, value) -> None:
    """What viser's client sends: its camera first (viser counts a client as connected from
    then on), then the change of a GUI element, as a user's."""
    m = viser._messages
    _send(ws, m.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(1.5, -0.8, 1.0),
                                    fov=1.0, near=0.01, far=100.0, image_height=600,
                                    image_width=800, look_at=(0.0, 0.0, 0.3),
                                    up_direction=(0.0, 0.0, 1.0)))  # fmt: skip
    _send(ws, m.GuiUpdateMessage(uuid, {"value": value}))


def _wait_for(pred, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.05)


def _listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp writes them) listening on ``port``."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            addr, p = local.split(":")
            if state == "0A" and int(p, 16) == port:
                out.add(addr)
    return out


@pytest.fixture(scope="module")
def guarded():
    pg = Playground(ServeCfg(port=free_port(), viser_port=free_port(), token=TOKEN))
    pg.start_in_thread()
    yield pg
    pg.stop()


def test_the_view_socket_without_the_token_is_refused_and_changes_nothing(guarded):
    before = httpx.get(_base(guarded) + "/api/config").json()
    wrong = {"Cookie": f"{COOKIE}=forged", "Authorization": "Bearer wrong-token"}
    for path, headers in (("/viser", {}), ("/viser/", {}), ("/viser", wrong),
                          ("/viser?token=wrong-token", {})):  # fmt: skip
        with pytest.raises(InvalidStatus) as e:
            _view_socket(guarded, path, **headers)
        assert e.value.response.status_code == 401, path
    assert guarded.runner.view_clients == 0  # viser was never reached
    assert httpx.get(_base(guarded) + "/api/config").json() == before


def test_the_proxied_page_needs_the_token(guarded):
    r = httpx.get(_base(guarded) + "/viser/")
    assert r.status_code == 401 and "/login" in r.text
    assert r.content != VISER_HTML.read_bytes() and len(r.content) < 5000
    assert httpx.get(_base(guarded) + "/viser/", headers={"Cookie": f"{COOKIE}=x"}).status_code == (
        401
    )
    ok = httpx.get(_base(guarded) + "/viser/", headers=BEARER)
    assert ok.status_code == 200 and "text/html" in ok.headers["content-type"]
    assert ok.content == VISER_HTML.read_bytes()  # viser's own client, gzip undone by httpx


def test_login_sets_a_cookie_and_never_echoes_the_token(guarded):
    base = _base(guarded)
    assert httpx.get(base + "/login").status_code == 200  # the form
    bad = httpx.get(base + "/login", params={"token": "wrong-token"})
    assert bad.status_code == 401 and COOKIE not in bad.headers.get("set-cookie", "")
    r = httpx.get(base + "/login", params={"token": TOKEN})
    assert r.status_code == 303 and r.headers["location"] == "/"
    set_cookie = r.headers["set-cookie"]
    assert "httponly" in set_cookie.lower() and "samesite=strict" in set_cookie.lower()
    assert "path=/viser" in set_cookie.lower()
    assert TOKEN not in str(r.headers)  # the cookie holds a derived key, not the token
    # A token in the view's own URL: the same cookie, and a redirect without it.
    for path, where in (("/viser/?token=T&x=1", "/viser/?x=1"), ("/viser?token=T", "/viser/")):
        r = httpx.get(base + path.replace("=T", f"={TOKEN}"))
        assert r.status_code == 303 and r.headers["location"] == where
        assert TOKEN not in str(r.headers) and COOKIE in r.headers["set-cookie"]
    with httpx.Client(base_url=base) as browser:  # keeps cookies, follows redirects
        page = browser.get("/login", params={"token": TOKEN}, follow_redirects=True)
        assert page.status_code == 200 and "<iframe" in page.text and TOKEN not in str(page.url)
        assert browser.get("/viser/").content == VISER_HTML.read_bytes()
        # The cookie opens the view only: the API's mutating calls still need the header.
        assert browser.post("/api/pause", json={"paused": True}).status_code == 401


def test_with_the_token_the_gui_works_through_the_proxy(guarded):
    cookie = httpx.get(_base(guarded) + "/login", params={"token": TOKEN}).cookies[COOKIE]
    assert httpx.get(_base(guarded) + "/api/config").json()["controller"] == "extrapolate"
    with _view_socket(guarded, Cookie=f"{COOKIE}={cookie}") as ws:
        assert ws.subprotocol == SUBPROTOCOL
        controller = _find_gui(ws, "Controller")
        _set_gui(ws, controller["uuid"], "hold")  # as a user picking it in the panel
        _wait_for(lambda: httpx.get(_base(guarded) + "/api/config").json()["controller"] == "hold")
    with _view_socket(guarded, "/viser/", **BEARER) as ws:  # the header works too
        paused = _find_gui(ws, "Paused")
        _set_gui(ws, paused["uuid"], True)
        _wait_for(lambda: httpx.get(_base(guarded) + "/api/config").json()["paused"] is True)
    r = httpx.put(_base(guarded) + "/api/config", json={"controller": "extrapolate"},
                  headers=BEARER)  # fmt: skip
    assert r.status_code == 200
    httpx.post(_base(guarded) + "/api/pause", json={"paused": False}, headers=BEARER)


def test_viser_listens_on_loopback_only_whatever_the_api_binds():
    if not Path("/proc/net/tcp").exists():
        pytest.skip("reads Linux's /proc/net/tcp")
    vport = free_port()
    # Built, not started: viser is listening already, the API is not.
    pg = Playground(ServeCfg(host="0.0.0.0", port=free_port(), viser_port=vport, token=TOKEN))
    try:
        assert _listening_addresses(pg.viser_port) == {"0100007F"}  # 127.0.0.1
        assert "0.0.0.0" in pg.url  # the API alone binds beyond loopback
    finally:
        pg.close()


def test_on_loopback_without_a_token_the_view_needs_none_and_a_stop_closes_it():
    pg = Playground(ServeCfg(port=free_port(), viser_port=free_port()))
    pg.start_in_thread()
    try:
        base = _base(pg)
        assert httpx.get(base + "/viser/").content == VISER_HTML.read_bytes()
        r = httpx.get(base + "/login", params={"token": "anything"})
        assert r.status_code == 303 and r.headers["location"] == "/"
        assert "set-cookie" not in r.headers
        ws = _view_socket(pg)
        assert ws.subprotocol == SUBPROTOCOL
        _find_gui(ws, "Controller")
        t0 = time.monotonic()
        pg.stop()
        assert time.monotonic() - t0 < 5.0  # an open view never holds the stop up
        with pytest.raises(ConnectionClosed):
            while True:
                ws.recv(timeout=5)
        ws.close()
    finally:
        pg.stop()
    assert can_bind(pg.cfg.port) and can_bind(pg.viser_port)


def test_a_spectator_sees_the_view_without_the_token_and_its_changes_never_reach_it(guarded):
    base = _base(guarded)
    page = httpx.get(base + "/viser/", params={"watch": "", "websocket": "x"})
    assert page.status_code == 200 and page.content == VISER_HTML.read_bytes()
    assert httpx.get(base + "/viser/").status_code == 401  # the driving view still needs it
    before = httpx.get(base + "/api/config").json()
    with _view_socket(guarded, WATCH_PATH) as ws:
        controller = _find_gui(ws, "Controller")  # it sees the panel, and moves a control
        _set_gui(ws, controller["uuid"], "hold")
        # Its camera passed (viser counts a client from its first camera message).
        deadline = time.monotonic() + 10
        while guarded.runner.view_clients < 1:
            assert time.monotonic() < deadline, "the spectator's camera never reached viser"
            time.sleep(0.05)
        time.sleep(1.5)  # what a change through the driving socket takes well within
        assert httpx.get(base + "/api/config").json() == before
    # The same change through the driving socket (with the token) does take.
    with _view_socket(guarded, "/viser", **BEARER) as ws:
        _set_gui(ws, _find_gui(ws, "Controller")["uuid"], "hold")
        deadline = time.monotonic() + 10
        while httpx.get(base + "/api/config").json()["controller"] != "hold":
            assert time.monotonic() < deadline
            time.sleep(0.05)
    httpx.put(base + "/api/config", json={"controller": before["controller"]}, headers=BEARER)


def test_the_api_refuses_a_spectators_change_whatever_its_token(guarded):
    base = _base(guarded)
    before = httpx.get(base + "/api/config").json()
    for headers in ({WATCH_HEADER: "1"}, {WATCH_HEADER: "1", **BEARER}):
        r = httpx.put(base + "/api/config", json={"loss": 0.5}, headers=headers)
        assert r.status_code == 403 and r.json()["detail"] == SPECTATOR_REFUSED
        assert "/?watch" in r.json()["detail"]
        r = httpx.post(base + "/api/reset", headers=headers)
        assert r.status_code == 403
    assert httpx.get(base + "/api/config").json() == before
    assert httpx.get(base + "/api/state", headers={WATCH_HEADER: "1"}).status_code == 200


def test_only_a_viewers_messages_pass_the_spectators_socket():
    m = viser._messages
    camera = m.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(1.0, 0.0, 0.0),
                                   fov=1.0, near=0.01, far=10.0, image_height=10,
                                   image_width=10, look_at=(0.0, 0.0, 0.0),
                                   up_direction=(0.0, 0.0, 1.0))  # fmt: skip

    def frame(msg):
        return msgspec.msgpack.encode(msg.as_serializable_dict())

    assert message_type(frame(camera)) == "ViewerCameraMessage"
    assert message_type(frame(m.GuiUpdateMessage("u", {"value": 1}))) == "GuiUpdateMessage"
    assert message_type(b"\xff not msgpack") is None
    assert message_type("text") is None
    assert message_type(msgspec.msgpack.encode([1, 2])) is None

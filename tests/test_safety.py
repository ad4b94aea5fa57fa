"""Safety defaults of the playground (issue 7): loopback unless a token is given, the token
on every mutating call and on the 3D view, no file outside static/ and results/, broken
controllers set aside."""

import pytest
from fastapi.testclient import TestClient

from app.sim.config import LiveCfg
from app.sim.runner import LiveRunner
from app.web.server import REPO_ROOT, ServeCfg, create_app, is_loopback
from drrl_core.controllers import REGISTRY, register
from drrl_core.policy_io import load_policy

TOKEN = "s3cret-token"


def test_binding_beyond_loopback_needs_a_token():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("example.org")
    ServeCfg()  # the default binds to loopback and needs none
    with pytest.raises(ValueError, match="--token"):
        ServeCfg(host="0.0.0.0")
    with pytest.raises(ValueError, match="at least 8"):
        ServeCfg(host="0.0.0.0", token="short")
    assert ServeCfg(host="0.0.0.0", token=TOKEN).token == TOKEN


@pytest.fixture
def guarded():
    runner = LiveRunner()
    with TestClient(create_app(runner, viser_port=18082, token=TOKEN)) as c:
        yield runner, c
    runner.stop()


@pytest.mark.parametrize(
    "method, path, body",
    [("put", "/api/config", {"receiver": "newest"}), ("post", "/api/target",
     {"position": [0.4, 0.0, 0.4]}), ("post", "/api/reset", None), ("post", "/api/pause", None),
     ("post", "/api/step", None), ("post", "/api/fault", {"spec": "outage:0:1"}),
     ("delete", "/api/fault", None)],
)  # fmt: skip
def test_mutating_calls_need_the_token(guarded, method, path, body):
    runner, c = guarded
    before = runner.cfg
    kw = {} if body is None else {"json": body}
    assert getattr(c, method)(path, **kw).status_code == 401
    bad = {"Authorization": "Bearer wrong-token"}
    assert getattr(c, method)(path, headers=bad, **kw).status_code == 401
    assert runner.cfg == before and not runner.paused
    ok = {"Authorization": f"Bearer {TOKEN}"}
    assert getattr(c, method)(path, headers=ok, **kw).status_code == 200
    # Reading needs no token.
    assert c.get("/api/state").status_code == 200 and c.get("/api/config").status_code == 200


def test_the_3d_view_needs_the_token_too(guarded):
    """The view (``/viser``, proxied to viser on loopback) and its WebSocket: 401 without the
    token, before viser is contacted (none listens here: past the check the answer is 502)."""
    from starlette.testclient import WebSocketDenialResponse

    runner, c = guarded
    before = runner.cfg
    for path in ("/viser/", "/viser/index.html"):
        assert c.get(path).status_code == 401
        assert c.get(path, headers={"Authorization": "Bearer wrong-token"}).status_code == 401
        assert c.get(path, headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 502
    for path in ("/viser", "/viser/"):
        with pytest.raises(WebSocketDenialResponse) as e, c.websocket_connect(path):
            pass
        assert e.value.status_code == 401
    assert runner.cfg == before


def test_no_file_outside_static_and_results(tmp_path):
    runner = LiveRunner()
    with TestClient(create_app(runner, viser_port=18083)) as c:
        for path in ("/../pyproject.toml", "/static/../pyproject.toml",
                     "/results/../README.md", "/results/%2e%2e/README.md",
                     "/results/..%2fREADME.md"):  # fmt: skip
            r = c.get(path)
            assert r.status_code == 404, path
            # The server's own 404 body, none of the file asked for (both files exist).
            assert r.json() == {"detail": "Not Found"}, path
            assert (REPO_ROOT / path.rsplit("/", 1)[-1].replace("..%2f", "")).is_file()
    runner.stop()


def test_a_broken_controller_is_set_aside_and_the_server_falls_back(tmp_path):
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(b"\x80\x02")

    @register("test-broken-live", "weights truncated")
    def _broken(ctx):
        load_policy(bad, 3, 1)

    try:
        runner = LiveRunner(LiveCfg(controller="test-broken-live"))
        assert runner.cfg.controller == "extrapolate"
        assert "truncated.pt" in runner.startup_note
        assert "test-broken-live" not in runner.available
        with TestClient(create_app(runner, viser_port=18084)) as c:
            rows = {r["name"]: r for r in c.get("/api/controllers").json()}
            assert rows["test-broken-live"]["available"] is False
            assert "truncated.pt" in rows["test-broken-live"]["error"]
            assert rows["hold"]["available"] is True
            r = c.put("/api/config", json={"controller": "test-broken-live"})
            assert r.status_code == 422 and "truncated.pt" in r.json()["detail"]
            assert c.get("/api/config").json()["controller"] == "extrapolate"
        runner.stop()
    finally:
        del REGISTRY["test-broken-live"]

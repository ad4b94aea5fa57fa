import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import viser
from fastapi.testclient import TestClient

from app.devtools import can_bind, free_port
from app.sim.runner import LiveRunner
from app.web.server import create_app
from drrl_core.controllers import controller_names


@pytest.fixture
def runner():
    r = LiveRunner()
    yield r
    r.stop()


@pytest.fixture
def results_dir(tmp_path):
    d = tmp_path / "results"
    (d / "resample").mkdir(parents=True)
    (d / "resample" / "results.md").write_text("| controller | delay |\n")
    (tmp_path / "secret.txt").write_text("not for the web")
    (d / "resample" / "link.txt").symlink_to(tmp_path / "secret.txt")
    return d


@pytest.fixture
def client(runner, results_dir):
    with TestClient(create_app(runner, viser_port=18080, results_dir=results_dir)) as c:
        yield c


def test_health_index_docs(client):
    assert client.get("/api/health").json() == {
        "status": "ok",
        "viser_port": 18080,
        "sim_running": False,
    }
    page = client.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert "<iframe" in page.text and "/docs" in page.text and "/results/" in page.text
    # The 3D view through this port, not viser's own (the script sets the frame's address:
    # at half the pixel ratio under software WebGL; a spectator's through /viser/watch).
    assert 'view.src = "/viser/" + ' in page.text and 'viewArgs.set("fixedDpr"' in page.text
    assert '"/viser/watch"' in page.text
    docs = client.get("/docs")
    assert docs.status_code == 200
    # Swagger UI from the installed package, not a CDN: every asset the page names is ours.
    import re

    assets = re.findall(r'(?:src|href)="([^"]+)"', docs.text)
    assert assets and all(a.startswith("/docs-static/") for a in assets), assets
    for a in assets:
        assert client.get(a).status_code == 200, a
    assert client.get("/redoc", follow_redirects=False).headers["location"] == "/docs"
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/api/state", "/api/config", "/api/target", "/api/reset", "/api/pause",
              "/api/controllers", "/api/metrics", "/api/health"):  # fmt: skip
        assert p in paths


OPENAPI = Path(__file__).parent / "data" / "openapi.json"
"""The API's schema as served before the playground was split into rooms (issue 22): every
route with its request and answer shapes, and since then two additions of the lecture
issue (a recording's ``uploaded``; the view's ``window_px``, the page's window the charts
are sized for), and the persistent recordings of issue 40 (a recording's ``saved``, ``file``,
``saving``, ``save_error``, ``dropped``; ``GET /api/recordings/storage``) and the weight sets
(``GET /api/weights``, with its ``shipped_twins``), and the view's ``torques`` (issue 39).
A deliberate API change rewrites this file."""


def test_the_api_schema_is_the_recorded_one(client):
    served, recorded = client.get("/openapi.json").json(), json.loads(OPENAPI.read_text())
    assert served == recorded
    assert list(served["paths"]) == list(recorded["paths"])  # the order /docs lists them in


def test_state_has_the_documented_fields(client):
    client.post("/api/step", json={"n": 50})
    s = client.get("/api/state").json()
    assert s["t"] == pytest.approx(0.2) and s["step"] == 50
    for robot in ("leader", "follower"):
        assert len(s[robot]["q"]) == 7 and len(s[robot]["qd"]) == 7 and len(s[robot]["ee_m"]) == 3
    assert s["error_m"] >= 0 and s["sample_age_ms"] > 0 and "realtime_factor" in s
    assert len(s["sample_ee_m"]) == 3 and len(s["target_m"]) == 3
    assert s["divergences"] == 0 and s["last_divergence"] is None


def test_config_get_and_partial_put(client):
    cfg = client.get("/api/config").json()
    assert cfg["controller"] == "extrapolate" and cfg["delay"] == "paper-var"
    new = client.put("/api/config", json={"state_delay_ms": [100, 300], "receiver": "newest"})
    assert new.status_code == 200
    body = new.json()
    assert body["delay"] == "uniform:100:300" and body["state_delay_ms"] == [100.0, 300.0]
    assert body["receiver"] == "newest" and body["controller"] == "extrapolate"
    assert client.put("/api/config", json={"delay": "paper-high"}).json()["delay_preset"] == (
        "paper-high"
    )
    assert client.get("/api/config").json()["delay"] == "paper-high"


def test_config_carries_the_gains_predictor_and_faults(client, runner):
    cfg = client.get("/api/config").json()
    assert cfg["follower_predictor"] == "model" and cfg["natural_freq_rad_s"] == 30.0
    assert cfg["faults"] == []
    loop = runner.loop
    r = client.put("/api/config", json={"follower_predictor": "none", "natural_freq_rad_s": 40})
    assert r.status_code == 200, r.text
    assert r.json()["follower_predictor"] == "none" and r.json()["natural_freq_rad_s"] == 40.0
    assert runner.loop is not loop and runner.loop.cfg.natural_freq_rad_s == 40.0
    assert runner.loop.cfg.follower_predictor == "none"


BAD_CONFIGS = [
    ({"state_delay_ms": [300, 100]}, "must not exceed"),
    ({"state_delay_ms": [-5, 100]}, "negative"),
    ({"state_delay_ms": [0, 5000]}, "at most 1000"),
    ({"state_delay_ms": [1, 2, 3]}, "state_delay_ms"),
    ({"delay": "uniform:300:100"}, "must not exceed"),
    ({"delay": "constant:-4"}, "negative"),
    ({"delay": "banana"}, "unknown delay spec"),
    ({"delay": "paper-var", "state_delay_ms": [0, 10]}, "not both"),
    ({"controller": "nope"}, "unknown controller"),
    ({"obs_delay_ms": -1}, "obs_delay_ms"),
    ({"action_delay_ms": 1e6}, "action_delay_ms"),
    ({"loss": 1.5}, "loss"),
    ({"receiver": "oldest"}, "receiver"),
    ({"leader_mode": "spiral"}, "leader_mode"),
    ({"speed": -1}, "speed"),
    ({"follower_predictor": "crystal-ball"}, "follower_predictor"),
    ({"natural_freq_rad_s": 0}, "natural_freq_rad_s"),
    ({"natural_freq_rad_s": 1e4}, "natural_freq_rad_s"),
    ({"faults": ["outage:1:1"]}, "faults"),
    ({"colour": "red"}, "colour"),
    ({"loss": "0.3"}, "loss: Input should be a valid number"),  # no string for a number
    ({"state_delay_ms": ["40", 240]}, "state_delay_ms.0"),
    ({"controller": 3}, "controller"),
    ({"plant": "payload:9"}, "payload must be in"),
    ({"plant": "wind:3"}, "unknown plant"),
    ({"compare": "nope"}, "compare: unknown controller 'nope'"),
    ({"compare": 3}, "compare"),
]


@pytest.mark.parametrize("patch, message", BAD_CONFIGS)
def test_bad_config_is_422_naming_the_problem_and_changes_nothing(client, runner, patch, message):
    before, loop = client.get("/api/config").json(), runner.loop
    r = client.put("/api/config", json=patch)
    assert r.status_code == 422
    assert message in json.dumps(r.json())
    # The detail names the field, never pydantic's "body: Value error," preamble.
    assert not r.json()["detail"].startswith("body") and "Value error" not in r.json()["detail"]
    assert client.get("/api/config").json() == before and runner.loop is loop


@pytest.mark.parametrize(
    "raw, message",
    [
        ('{"loss": NaN}', "loss"),
        ('{"state_delay_ms": [NaN, 100]}', "state_delay_ms"),
        ('{"obs_delay_ms": Infinity}', "obs_delay_ms"),
        ("not json", "json"),
    ],
)
def test_non_finite_and_malformed_json_are_refused(client, runner, raw, message):
    before = runner.cfg
    r = client.put("/api/config", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and message in json.dumps(r.json()).lower()
    assert runner.cfg == before


def test_trace_files_outside_the_trace_root_are_refused(client, runner, tmp_path):
    r = client.put("/api/config", json={"delay": "trace:/etc/passwd"})
    assert r.status_code == 422 and "trace" in r.json()["detail"]
    assert "root" not in r.json()["detail"]  # no file content is echoed back
    assert runner.cfg.loop.delay.text == "paper-var"


def test_bad_requests_leave_the_running_simulation_stepping(client, runner):
    runner.start()
    time.sleep(0.3)
    cfg, loop, k = runner.cfg, runner.loop, runner.total_steps
    for patch, _ in BAD_CONFIGS:
        assert client.put("/api/config", json=patch).status_code == 422
    assert client.post("/api/target", json={"position": [9, 9, 9]}).status_code == 422
    time.sleep(0.3)
    assert runner.cfg == cfg and runner.loop is loop and runner.total_steps > k
    assert runner.divergences == 0


def test_target_moves_the_leader(client):
    goal = [0.45, -0.2, 0.3]
    r = client.post("/api/target", json={"position": goal})
    assert r.status_code == 200 and r.json()["target_m"] == pytest.approx(goal)
    assert client.get("/api/config").json()["leader_mode"] == "drag"
    client.post("/api/step", json={"n": 400})
    ee = client.get("/api/state").json()["leader"]["ee_m"]
    assert sum((a - b) ** 2 for a, b in zip(ee, goal, strict=True)) ** 0.5 < 0.01


@pytest.mark.parametrize(
    "body, message",
    [
        ({"position": [5.0, 0.0, 0.4]}, "reach"),
        ({"position": [0.4, 0.0, -0.5]}, "workspace"),
        ({"position": [0.0, 0.0, 0.5]}, "base axis"),
        ({"position": [0.4, 0.0]}, "position"),
        ({"position": "up"}, "position"),
        ({}, "position"),
    ],
)
def test_bad_targets_are_refused(client, runner, body, message):
    before = runner.target.goal_m.copy()
    r = client.post("/api/target", json=body)
    assert r.status_code == 422 and message in json.dumps(r.json())
    assert (runner.target.goal_m == before).all() and runner.cfg.leader_mode == "lissajous"
    r = client.post(
        "/api/target",
        content='{"position": [NaN, 0, 0.4]}',
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 422


def test_pause_step_reset(client, runner):
    assert client.post("/api/pause", json={"paused": True}).json()["paused"] is True
    assert client.post("/api/pause").json()["paused"] is False  # no body: toggle
    assert client.post("/api/pause").json()["paused"] is True
    assert client.post("/api/step", json={"n": 7}).json()["step"] == 7
    assert client.post("/api/step", json={"n": 0}).status_code == 422
    loop = runner.loop
    s = client.post("/api/reset").json()
    assert runner.loop is not loop and s["step"] == 7 and s["divergences"] == 0


def test_controllers_lists_the_registry(client):
    got = client.get("/api/controllers").json()
    assert [c["name"] for c in got] == controller_names()
    oracle = next(c for c in got if c["name"] == "oracle-ahead")
    assert oracle["privileged"] is True and oracle["description"]


def test_metrics_cover_the_window(client):
    client.post("/api/step", json={"n": 250})
    m = client.get("/api/metrics").json()
    assert m["samples"] == 250 and m["window_s"] == pytest.approx(1.0)
    assert m["p95_error_m"] >= m["mean_error_m"] >= 0 and m["divergences"] == 0


def test_divergence_is_reported_in_state_and_metrics(client, runner):
    runner.loop.data.qpos[:] = float("nan")
    client.post("/api/step", json={"n": 3})
    s = client.get("/api/state").json()
    assert s["divergences"] == 1 and "non-finite" in s["last_divergence"]["reason"]
    assert client.get("/api/metrics").json()["divergences"] == 1


def test_stream_sends_state(client, runner):
    runner.start()
    with client.websocket_connect("/api/stream") as ws:
        a = json.loads(ws.receive_text())
        b = json.loads(ws.receive_text())
    assert set(a) >= {"t", "leader", "follower", "error_m", "sample_age_ms", "realtime_factor"}
    assert b["t"] >= a["t"]


def test_results_are_served_read_only_inside_the_folder(client):
    r = client.get("/results/resample/results.md")
    assert r.status_code == 200 and "controller" in r.text
    listing = client.get("/api/results").json()
    assert listing[0]["name"] == "resample" and "resample/results.md" in listing[0]["files"]
    assert "resample/link.txt" not in listing[0]["files"]
    for bad in ("/results/%2e%2e/secret.txt", "/results/../secret.txt",
                "/results/resample/link.txt", "/results/resample/nope.md"):  # fmt: skip
        r = client.get(bad)
        assert r.status_code == 404 and "not for the web" not in r.text
    assert client.put("/results/resample/results.md", content="x").status_code == 405


def test_gui_and_api_change_the_same_state(client, runner):
    from app.view.viewer import Viewer

    viewer = Viewer(runner, port=free_port())
    try:
        client.put("/api/config", json={"controller": "hold", "state_delay_ms": [200, 400]})
        assert viewer.controller.value == "hold"
        assert viewer.delay_preset.value == "custom"
        assert (viewer.delay_min.value, viewer.delay_max.value) == (200, 400)
        viewer.obs_delay.value = 80.0  # as a user moving the slider
        viewer.delay_preset.value = "paper-low"
        cfg = client.get("/api/config").json()
        assert cfg["obs_delay_ms"] == 80.0 and cfg["delay"] == "paper-low"
        assert (viewer.delay_min.value, viewer.delay_max.value) == (120, 160)
        viewer.delay_max.value = 300  # as typed: "3" and "30" on the way are below the min
        for typed in (3, 30, 300):
            viewer.delay_max.value = typed
        assert client.get("/api/config").json()["state_delay_ms"] == [120.0, 300.0]
        viewer.delay_min.value = 400  # past the max: not applied, and said
        assert client.get("/api/config").json()["state_delay_ms"] == [120.0, 300.0]
        assert "not applied" in viewer._stats_text()
        viewer.delay_min.value = 100  # the next change taken clears what was said
        assert client.get("/api/config").json()["state_delay_ms"] == [100.0, 300.0]
        assert viewer._error_msg == ""
        # A client's change runs in viser's thread pool while another thread (an API call's
        # sync) shows the config in the controls: the change is the user's, and applied.
        viewer._syncing = True  # this thread, mid-sync
        typed = threading.Thread(target=lambda: setattr(viewer.obs_delay, "value", 40.0))
        typed.start()
        typed.join()
        viewer._syncing = False
        assert client.get("/api/config").json()["obs_delay_ms"] == 40.0
        viewer.paused_box.value = True
        assert client.get("/api/config").json()["paused"] is True
        client.post("/api/step", json={"n": 30})
        for _ in range(4):
            viewer.draw_frame()  # the view's frame: robots, ghosts, trails, charts, stats
        assert viewer._error_msg == "" and viewer.frames == 4
        assert viewer.trail_l is not None and viewer.trail_f is not None
        lb, fb = viewer.base_offsets_m()
        assert lb[1] == pytest.approx(0.5) and fb[1] == pytest.approx(-0.5)
        viewer.overlay_box.value = True  # the overlay toggle: both arms on one base
        viewer.draw_frame()
        assert all((b == 0).all() for b in viewer.base_offsets_m())
        leader_base = viewer.model.body("leader_base").id
        follower_base = viewer.model.body("follower_base").id
        assert viewer.data.xpos[leader_base] == pytest.approx(viewer.data.xpos[follower_base])
        client.post("/api/target", json={"position": [0.5, 0.1, 0.3]})
        assert viewer.leader_mode.value == "drag"
        # The gizmo, as a drag would leave it (world frame; overlaid, the leader's base is 0).
        from types import SimpleNamespace

        from app.view.viewer import GIZMO_OFFSET_M  # the gizmo stands beside the target

        viewer.gizmo.position = tuple(np.array([0.45, -0.1, 0.35]) + GIZMO_OFFSET_M)
        viewer._on_gizmo(SimpleNamespace(phase="end"))
        assert runner.target.goal_m == pytest.approx([0.45, -0.1, 0.35])
        viewer.gizmo.position = (3.0, 0.0, 3.0)  # far outside: clamped, never refused
        viewer._on_gizmo(SimpleNamespace(phase="end"))
        goal = runner.target.goal_m
        from drrl_core.operator import workspace_violation

        assert goal[2] <= 0.8 and workspace_violation(goal) == ""
    finally:
        viewer.stop()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_drrl_serve_stops_cleanly_and_frees_both_ports(sig):
    port, vport = free_port(), free_port()
    exe = os.path.join(os.path.dirname(sys.executable), "drrl")
    proc = subprocess.Popen(
        [exe, "serve", "--port", str(port), "--viser-port", str(vport)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                h = httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).json()
                break
            except httpx.HTTPError:
                assert proc.poll() is None, proc.stderr.read()
                assert time.monotonic() < deadline, "drrl serve did not come up"
                time.sleep(0.2)
        assert h["viser_port"] == vport and h["sim_running"]
        assert httpx.get(f"http://127.0.0.1:{vport}/", timeout=5).status_code == 200
        assert httpx.get(f"http://127.0.0.1:{port}/viser/", timeout=5).status_code == 200
        assert not can_bind(port) and not can_bind(vport)
        # A page still streaming, and a 3D view through the proxy, must not hold the stop up.
        from websockets.sync.client import connect

        view = connect(f"ws://127.0.0.1:{port}/viser", proxy=None, max_size=None,
                       subprotocols=[f"viser-v{viser.__version__}"])  # fmt: skip
        with view, connect(f"ws://127.0.0.1:{port}/api/stream", proxy=None) as ws:
            assert "leader" in json.loads(ws.recv())
            assert isinstance(view.recv(timeout=10), bytes)  # viser's first messages
            t0 = time.monotonic()
            proc.send_signal(sig)
            assert proc.wait(timeout=20) == 0
            assert time.monotonic() - t0 < 8.0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert can_bind(port) and can_bind(vport)


def test_a_controller_that_cannot_be_built_is_422(client, runner, monkeypatch):
    from drrl_core.controllers import registry

    def broken(ctx):
        raise FileNotFoundError("weights.pt")

    monkeypatch.setitem(
        registry.REGISTRY, "broken", registry.ControllerSpec("broken", "test", broken)
    )
    before, loop = runner.cfg, runner.loop
    r = client.put("/api/config", json={"controller": "broken"})
    assert r.status_code == 422 and "could not be built" in r.json()["detail"]
    assert runner.cfg == before and runner.loop is loop


def test_a_plant_change_rebuilds_the_follower_and_shows_in_the_config(client, runner):
    loop = runner.loop
    r = client.put("/api/config", json={"plant": "payload:0.5+torque-lag:2"})
    assert r.status_code == 200 and r.json()["plant"] == "payload:0.5+torque-lag:2"
    assert runner.loop is not loop and runner.loop.plant_params.payload_kg == 0.5
    assert runner.loop.model.body("payload").mass[0] == 0.5
    client.post("/api/step", json={"n": 20})
    assert client.get("/api/state").json()["step"] >= 20


@pytest.mark.parametrize("controller", ["drrl", "pmdc", "extrapolate"])
def test_state_carries_the_torque_parts_and_the_gains(client, controller):
    # A moving leader: at rest the agent's estimate is exact and drrl's plant correction
    # (friction, payload) has nothing to act on.
    patch = {"controller": controller, "leader_mode": "lissajous"}
    assert client.put("/api/config", json=patch).status_code == 200
    client.post("/api/step", json={"n": 300})
    s = client.get("/api/state").json()
    t = s["torque"]
    nominal, residual, total = (np.array(t[k]) for k in ("nominal_nm", "residual_nm", "total_nm"))
    limit = np.array(t["limit_nm"])
    assert len(total) == 7 and np.all(np.abs(total) <= limit + 1e-9)
    np.testing.assert_allclose(total, np.clip(nominal + residual, -limit, limit))
    if controller == "drrl":
        bound = np.array(t["residual_bound_nm"])
        assert bound[6] == 0 and np.all(np.abs(residual) <= bound + 1e-9)
        assert np.any(residual != 0)  # the policy acts
    else:
        assert t["residual_bound_nm"] is None and not np.any(residual)
    if controller == "pmdc":
        kp, kd = np.array(s["gains"]["kp"]), np.array(s["gains"]["kd"])
        assert kp.shape == kd.shape == (7,) and np.all(kp > 0) and np.all(kd > 0)
    else:
        assert s["gains"] is None


def test_a_fault_on_a_button_reaches_the_channel_and_a_bad_one_is_422(client, runner):
    r = client.post("/api/fault", json={"spec": "burst:0:2:0.5"})
    assert r.status_code == 200 and r.json()["kind"] == "burst"
    start, end = r.json()["window_s"]
    assert end - start == pytest.approx(2.0)
    assert len(runner.loop.channel.faults.faults) == 1
    assert client.get("/api/metrics").json()["injected_faults"][0]["spec"] == "burst:0:2:0.5"
    bad = client.post("/api/fault", json={"spec": "outage:-1:2"})
    assert bad.status_code == 422 and "outage" in bad.json()["detail"]
    assert client.delete("/api/fault").status_code == 200
    assert not runner.loop.channel.faults


def test_compare_runs_a_second_follower_on_the_same_stream(client, runner):
    from app.view.viewer import Viewer

    viewer = Viewer(runner, port=free_port())
    try:
        assert client.get("/api/state").json()["compare"] is None
        loop = runner.loop
        r = client.put("/api/config", json={"compare": "hold"})
        assert r.status_code == 200 and r.json()["compare"] == "hold"
        assert runner.loop is loop  # the main follower runs on
        assert viewer.compare.value == "hold"  # the API's change shows in the GUI
        client.post("/api/step", json={"n": 400})  # the autopilot eases in: let it move
        s = client.get("/api/state").json()
        c = s["compare"]
        assert c["controller"] == "hold" and len(c["follower"]["q"]) == 7
        assert len(c["follower"]["ee_m"]) == 3 and c["error_m"] >= 0 and c["divergences"] == 0
        assert c["follower"]["q"] != s["follower"]["q"]  # its own follower
        m = client.get("/api/metrics").json()
        assert m["compare"] == "hold" and m["compare_mean_error_m"] > 0
        viewer.compare_arm_box.value = True
        viewer.draw_frame()  # the compare arm is posed on the follower's base
        assert viewer._ghost_scales.tolist() == [1.0, 0.0, 0.0]
        assert viewer.ghost_links[0].visible
        viewer.compare.value = "off"  # as a user picking it in the GUI
        assert client.get("/api/config").json()["compare"] is None
        assert client.get("/api/state").json()["compare"] is None
        viewer.draw_frame()
        assert not viewer._ghost_scales.any()
        # Absent and null differ: a patch without compare leaves it as it is.
        client.put("/api/config", json={"compare": "oracle"})
        client.put("/api/config", json={"speed": 1.5})
        assert client.get("/api/config").json()["compare"] == "oracle"
    finally:
        viewer.stop()


def test_a_downloaded_recording_uploads_and_replays(client, runner):
    client.put("/api/config", json={"compare": "hold"})
    rid = client.post("/api/record", json={"on": True}).json()["id"]
    client.post("/api/step", json={"n": 60})
    client.post("/api/fault", json={"spec": "outage:0:0.1"})
    client.post("/api/step", json={"n": 60})
    client.post("/api/record", json={"on": False})
    download = client.get(f"/api/recordings/{rid}").json()
    up = client.post("/api/recordings", json=download)
    assert up.status_code == 200, up.text
    new = up.json()
    assert new["id"] not in (rid, download["id"]) and new["steps"] == 120
    assert not new["recording"] and new["compare"] == "hold"
    assert [r["id"] for r in client.get("/api/recordings").json()] == [new["id"], rid]
    assert client.post("/api/replay", json={"id": new["id"]}).status_code == 200
    client.post("/api/step", json={"n": 130})
    rp = client.get("/api/state").json()["replay"]
    assert rp["done"] and rp["step"] == 120 and rp["max_deviation_rad"] == 0.0
    assert rp["desync"] == ""
    client.post("/api/replay", json={"id": None})


@pytest.mark.parametrize(
    "raw, message",
    [
        ("[1, 2, 3]", "recording upload: expected a JSON object (a recording's JSON download), "
         "got list"),
        ('"rec-0001"', "expected a JSON object"),
        ('{"steps": 10}', "recording upload: missing field(s) seed, period_s"),
        ("{not json", "JSON decode error"),
        ("", "Field required"),
    ],
)  # fmt: skip
def test_a_malformed_upload_body_is_422(client, runner, raw, message):
    loop, cfg = runner.loop, runner.cfg
    r = client.post("/api/recordings", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and message in r.json()["detail"], r.text
    assert runner.loop is loop and runner.cfg == cfg and client.get("/api/recordings").json() == []


def test_an_upload_needs_the_token_when_the_server_has_one(runner):
    token = "upload-test-token"
    runner.record(True)
    runner.step(20)
    download = runner.export_recording(runner.record(False)["id"])
    with TestClient(create_app(runner, token=token)) as c:
        assert c.post("/api/recordings", json=download).status_code == 401
        bad = {"Authorization": "Bearer wrong-token"}
        assert c.post("/api/recordings", json=download, headers=bad).status_code == 401
        assert len(c.get("/api/recordings").json()) == 1  # nothing stored
        ok = {"Authorization": f"Bearer {token}"}
        r = c.post("/api/recordings", json=download, headers=ok)
        assert r.status_code == 200 and r.json()["id"] == "rec-0002"


def test_network_shows_the_held_ages_and_the_packets_and_follows_a_config_change(client, runner):
    runner.step(600)
    out = client.get("/api/network").json()
    assert out["delay"] == "paper-var" and out["receiver"] == "resample"
    h, pk = out["histogram"], out["packets"]
    assert len(h["edges_ms"]) == len(h["held"]) + 1 == len(h["configured"]) + 1
    assert sum(h["held"]) == pytest.approx(1.0) and sum(h["configured"]) == pytest.approx(1.0)
    assert 120 < h["held_mean_ms"] < 165  # U(40, 240) rounded up to 4 ms
    assert len(pk["sent_s"]) == 500 and pk["sent_s"] == sorted(pk["sent_s"])
    assert pk["in_flight"] == 0  # resample: every draw is delivered at its step
    assert client.put("/api/config", json={"delay": "constant:100"}).status_code == 200
    runner.step(300)
    out = client.get("/api/network").json()
    assert out["configured"] == "100 ms"
    h = out["histogram"]
    edges = h["edges_ms"]
    at_100 = [i for i in range(len(edges) - 1) if edges[i] < 100 < edges[i + 1]]
    assert h["configured"][at_100[0]] == pytest.approx(1.0)
    # The run goes on (the channel retuned in place): the window holds its 900 steps, the
    # 300 since the change each 100 ms old, the 600 before it from U(40, 240).
    assert 300 / 900 <= h["held"][at_100[0]] < 0.5


def test_the_page_has_an_icon(client):
    r = client.get("/favicon.ico")  # asked for by every browser: no 404 in its console
    assert r.status_code == 200 and r.headers["content-type"] == "image/svg+xml"
    assert r.content.startswith(b"<svg") and len(r.content) < 1000
    assert '<link rel="icon" href="/favicon.ico"' in client.get("/").text

"""Record, replay, export: the runner's recordings, their CSV as a drrl eval reference, and
the API over them."""

import csv
import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.sim.recording import COL, COLUMNS, MAX_RECORDING_S, RECORDINGS_KEPT
from app.sim.recording_export import eval_command
from app.sim.runner import LiveRunner
from app.web.server import create_app
from drrl_core.panda import NUM_JOINTS


@pytest.fixture
def runner():
    r = LiveRunner()
    yield r
    r.stop()


def _follower_q(rows):
    q0 = COL["follower_q1"]
    return rows[:, q0 : q0 + NUM_JOINTS]


def test_a_recording_starts_at_rest_and_keeps_every_step(runner):
    runner.step(200)  # mid-path: the recording restarts the loop at rest where the leader is
    s = runner.record(True)
    assert s["id"] == "rec-0001" and s["recording"] and s["steps"] == 0
    assert runner.loop.step_index == 0 and not runner.loop.data.qvel.any()
    runner.step(300)
    assert runner.snapshot().recording == {"id": "rec-0001", "t_s": pytest.approx(1.2),
                                           "steps": 300}  # fmt: skip
    out = runner.record(False)
    assert not out["recording"] and out["steps"] == 300
    rec = runner.recorder.store.get("rec-0001")
    rows = rec.rows
    assert rows.shape == (300, len(COLUMNS))
    assert rows[:, COL["step"]].tolist() == list(range(300))
    assert rows[:, COL["error_m"]].mean() == pytest.approx(out["mean_error_m"])
    assert np.isnan(rows[:, COL["compare_error_m"]]).all()  # no compare follower
    assert runner.record(False) == {"id": None, "recording": False}  # nothing running
    runner.step(10)
    assert runner.recorder.store.get("rec-0001").n == 300  # stopped means stopped


def test_exported_csv_in_drrl_eval_gives_the_live_mean_error(runner, tmp_path, capsys):
    """The CSV's leader path is a csv: reference: drrl eval with the recording's config and
    seed reruns the same run (here to far below the 0.1 mm asked)."""
    from app.devtools.cli import main

    runner.apply({"delay": "paper-var", "controller": "extrapolate"})
    runner.step(250)  # the autopilot is under way
    rid = runner.record(True)["id"]
    runner.step(1000)  # 4 s
    live_mean = runner.metrics()["mean_error_m"]  # the live readout (the window holds all)
    summary = runner.record(False)
    assert summary["mean_error_m"] == pytest.approx(live_mean, abs=1e-12)
    assert summary["exact_for_eval"]
    text = runner.export_recording(rid, "csv")
    path = tmp_path / f"{rid}.csv"
    path.write_text(text)
    header = next(csv.reader(io.StringIO(text)))
    assert header[:4] == ["t", "x", "y", "z"] and header[4:] == list(COLUMNS)
    args = eval_command(runner.recorder.store.get(rid), str(path))[1:]
    assert args[:2] == ["eval", "--controller"]
    out = tmp_path / "eval"
    assert main([*args, "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    capsys.readouterr()
    (run,) = json.loads((out / "results.json").read_text())["runs"]
    assert run["metrics"]["steps"] == 1000
    assert abs(run["metrics"]["mean_m"] - live_mean) < 1e-4  # 0.1 mm
    assert abs(run["metrics"]["mean_m"] - live_mean) < 1e-9  # in fact the same run


def _record_a_busy_run(runner, steps=(100, 150, 100, 100, 100, 150, 100), reset=True) -> str:
    """A recording with every kind of event: a compare follower, a drag, a fault, a network
    change, a rebuild and (with ``reset``) a reset; ``steps`` are run before the start and
    between events."""
    runner.step(steps[0])
    rid = runner.record(True)["id"]
    runner.step(steps[1])
    runner.apply({"compare": "hold"})
    runner.step(steps[2])
    runner.set_target([0.45, -0.15, 0.3])
    runner.step(steps[3])
    runner.inject_fault("burst:0:0.2:0.5")
    runner.step(steps[4])
    runner.apply({"delay": "paper-high", "speed": 1.5})  # the network, retuned in place
    runner.apply({"natural_freq_rad_s": 25.0})  # a rebuild (new gains)
    runner.step(steps[5])
    if reset:
        runner.reset()
        runner.step(steps[6])
    runner.record(False)
    return rid


def test_a_replay_repeats_the_recording_exactly_and_scrubs(runner):
    rid = _record_a_busy_run(runner)
    rec = runner.recorder.store.get(rid)
    kinds = [e["kind"] for e in rec.events]
    assert {"config", "target", "fault", "reset"} <= set(kinds) and not rec.exact_for_eval
    live_cfg = runner.cfg
    st = runner.replay(rid)
    assert st["step"] == 0 and st["steps"] == rec.n == 700
    assert runner.cfg.controller == rec.cfg.controller and runner.cfg.compare is None
    replayed = []
    for _ in range(rec.n + 20):  # past the end it holds
        runner.step(1)
        replayed.append(runner.snapshot().record.follower_q)
    st = runner.recorder.replay.status(False)
    assert st["done"] and st["step"] == rec.n and st["desync"] == ""
    assert st["max_deviation_rad"] <= 1e-9  # bit for bit, in fact
    np.testing.assert_allclose(replayed[: rec.n], _follower_q(rec.rows), atol=1e-9, rtol=0)
    assert runner.cfg.loop.delay.text == "paper-high"  # the recorded change, replayed
    # Scrub back and forward: the same states again.
    st = runner.seek(1.0)
    assert st["step"] == 250 and not st["done"]
    np.testing.assert_array_equal(runner.snapshot().record.follower_q, _follower_q(rec.rows)[249])
    st = runner.seek(2.4)
    assert st["step"] == 600 and st["max_deviation_rad"] <= 1e-9
    assert runner.snapshot().compare["controller"] == "hold"  # the compare change, replayed
    # In a replay only the slow motion may change; the rest is refused and nothing moves.
    for bad in ({"controller": "hold"}, {"compare": None}):
        with pytest.raises(ValueError, match="replay is running"):
            runner.apply(bad)
    with pytest.raises(ValueError, match="replay is running"):
        runner.set_target([0.4, 0.1, 0.4])
    with pytest.raises(ValueError, match="stop it first"):
        runner.inject_fault("outage:0:1")
    runner.apply({"sim_speed": 0.5})
    assert runner.cfg.sim_speed == 0.5
    assert runner.replay(None) is None
    assert runner.cfg == live_cfg.patched({"sim_speed": 0.5}) and runner.snapshot().replay is None


def test_the_store_keeps_the_last_recordings_and_ids_are_never_reused():
    from app.sim.config import LiveCfg
    from app.sim.recording import Recording, RecordingNotFound, RecordingStore

    store = RecordingStore()
    for _ in range(RECORDINGS_KEPT + 2):
        store.add(Recording(store.new_id(), LiveCfg(), 0, 0.004, 13, 0.0))
    ids = [r.id for r in store.list()]
    assert len(ids) == RECORDINGS_KEPT and ids[0] == "rec-0003" and ids[-1] == "rec-0010"
    with pytest.raises(RecordingNotFound, match="rec-0001"):
        store.get("rec-0001")
    rec = store.get("rec-0010")
    assert rec.max_steps == int(MAX_RECORDING_S / 0.004)


# -- API --------------------------------------------------------------------------------------


@pytest.fixture
def client(runner, tmp_path):
    with TestClient(create_app(runner, results_dir=tmp_path)) as c:
        yield c


def test_record_list_download_and_replay_over_the_api(client, runner):
    r = client.post("/api/record", json={"on": True})
    assert r.status_code == 200 and r.json()["id"] == "rec-0001" and r.json()["recording"]
    client.post("/api/step", json={"n": 100})
    assert client.get("/api/state").json()["recording"]["steps"] == 100
    done = client.post("/api/record", json={"on": False}).json()
    assert done["steps"] == 100 and not done["recording"] and done["exact_for_eval"]
    listing = client.get("/api/recordings").json()
    assert [x["id"] for x in listing] == ["rec-0001"] and listing[0]["mean_error_m"] > 0
    j = client.get("/api/recordings/rec-0001")
    assert j.status_code == 200 and "attachment" in j.headers["content-disposition"]
    body = j.json()
    assert body["columns"] == list(COLUMNS) and len(body["data"]["error_m"]) == 100
    assert body["eval"]["exact"] and "--trajectory csv:rec-0001.csv" in body["eval"]["command"]
    assert body["config"]["controller"] == "extrapolate" and body["seed"] == 0
    c = client.get("/api/recordings/rec-0001", params={"format": "csv"})
    assert c.status_code == 200 and c.headers["content-type"].startswith("text/csv")
    assert c.text.startswith("t,x,y,z,time_s,") and len(c.text.strip().split("\n")) == 101
    rp = client.post("/api/replay", json={"id": "rec-0001"})
    assert rp.status_code == 200 and rp.json()["steps"] == 100
    client.post("/api/step", json={"n": 40})
    s = client.get("/api/state").json()["replay"]
    assert s["step"] == 40 and s["max_deviation_rad"] == 0.0
    sk = client.post("/api/replay/seek", json={"t_s": 0.3})
    assert sk.status_code == 200 and sk.json()["step"] == 75
    refused = client.put("/api/config", json={"controller": "hold"})
    assert refused.status_code == 422 and "replay is running" in refused.json()["detail"]
    assert client.post("/api/record", json={"on": True}).status_code == 422
    assert client.post("/api/replay", json={"id": None}).json() is None
    assert client.get("/api/state").json()["replay"] is None


@pytest.mark.parametrize(
    "method, path, body, status, message",
    [
        ("get", "/api/recordings/rec-0042", None, 404, "rec-0042"),
        ("get", "/api/recordings/..%2F..%2Fetc%2Fpasswd", None, 404, "Not Found"),  # not a path
        ("get", "/api/recordings/passwd", None, 404, "no recording 'passwd'"),
        ("get", "/api/recordings/rec-0001?format=xml", None, 422, "format"),
        ("post", "/api/replay", {"id": "rec-0042"}, 404, "rec-0042"),
        ("post", "/api/replay", {"id": 7}, 422, "id"),
        ("post", "/api/replay", {}, 422, "id"),
        ("post", "/api/replay/seek", {"t_s": 1.0}, 422, "no replay is running"),
        ("post", "/api/replay/seek", {"t_s": -1}, 422, "t_s"),
        ("post", "/api/record", {"on": "yes"}, 422, "on"),
        ("post", "/api/record", {}, 422, "on"),
        ("post", "/api/record", {"on": True, "path": "/tmp/x"}, 422, "path"),
    ],
)
def test_bad_recording_requests_name_the_problem(client, runner, method, path, body, status,
                                                 message):  # fmt: skip
    loop = runner.loop
    r = client.request(method.upper(), path, json=body)
    assert r.status_code == status and message in r.json()["detail"]
    assert runner.loop is loop and runner.recorder.recording is None  # nothing started or rebuilt


# -- upload -----------------------------------------------------------------------------------


def _download(runner, rid: str) -> dict:
    """The JSON export as a browser saves it (through the JSON text)."""
    return json.loads(json.dumps(runner.export_recording(rid)))


def test_an_uploaded_download_replays_exactly_under_a_new_id(runner):
    rid = _record_a_busy_run(runner)
    rec = runner.recorder.store.get(rid)
    body = _download(runner, rid)
    assert body["targets"] == len(body["target_calls"]) == len(rec.targets)  # count kept
    assert body["lookahead_steps"] == 13 and body["events"][0]["cfg"]["compare"] == "hold"
    up = runner.upload_recording(body)
    assert up["id"] not in (rid, body["id"]) and up["id"] == "rec-0002"  # the server's id
    assert not up["recording"] and up["steps"] == rec.n == 700 and up["events"] == 7
    assert up["uploaded"] and not rec.summary()["uploaded"]  # the list tells them apart
    assert up["mean_error_m"] == rec.summary()["mean_error_m"]
    loaded = runner.recorder.store.get(up["id"])
    assert loaded.cfg == rec.cfg and loaded.stopped == "uploaded"
    assert [e.get("cfg") for e in loaded.events] == [e.get("cfg") for e in rec.events]
    # Its export is the download again (bar the id, the time and how it ended).
    again = json.loads(json.dumps(runner.export_recording(up["id"])))
    assert {k for k in body if body[k] != again[k]} == {"id", "created", "stopped", "uploaded",
                                                        "eval"}  # fmt: skip
    runner.replay(up["id"])
    replayed = []
    for _ in range(loaded.n):
        runner.step(1)
        replayed.append(runner.snapshot().record.follower_q)
    st = runner.recorder.replay.status(False)
    assert st["done"] and st["desync"] == "" and st["max_deviation_rad"] == 0.0
    np.testing.assert_allclose(replayed, _follower_q(rec.rows), atol=1e-9, rtol=0)
    assert runner.cfg.loop.delay.text == "paper-high"  # the uploaded change, replayed
    runner.replay(None)


def test_an_older_download_whose_network_change_rebuilt_loads_and_replays_so(runner, download):
    """Before the channel was retuned in place, a delay change rebuilt the loop and its
    event says ``rebuilt: true``; such a file (a download, or one kept in the data folder)
    still loads, and its replay rebuilds there, as that run did."""
    import copy

    body = copy.deepcopy(download)
    assert body["events"][4]["patch"]["delay"] == "paper-high"
    body["events"][4]["rebuilt"] = True
    del body["events"][5]  # (the gains' rebuild at the same step)
    up = runner.upload_recording(body)
    loaded = runner.recorder.store.get(up["id"])
    assert loaded.events[4]["rebuilt"] is True
    runner.replay(up["id"])
    loop = runner.loop
    runner.step(loaded.events[4]["step"] + 1)
    assert runner.loop is not loop  # rebuilt at the network change, as recorded
    assert runner.cfg.loop.delay.text == "paper-high"
    runner.replay(None)


@pytest.fixture(scope="module")
def download() -> dict:
    """A short recording's JSON with a compare follower, a drag, a fault, a network change
    and a rebuild."""
    r = LiveRunner()
    rid = _record_a_busy_run(r, steps=(0, 30, 20, 20, 10, 20), reset=False)
    body = _download(r, rid)
    assert [e["kind"] for e in body["events"]] == ["config", "config", "target", "fault",
                                                   "config", "config"]  # fmt: skip
    assert [e["rebuilt"] for e in body["events"][4:]] == [False, True]
    return body


def _set(path: str, value):
    """A change of ``body`` at a path of keys and indices (``data.follower_q3``...)."""

    def change(body):
        *head, last = path.split(".")
        d = body
        for k in head:
            d = d[int(k)] if isinstance(d, list) else d[k]
        if isinstance(d, list):
            last = int(last)
        if value is _DROP:
            del d[last]
        else:
            d[last] = value(d[last]) if callable(value) else value

    return change


_DROP = object()


@pytest.mark.parametrize(
    "change, message",
    [
        (_set("target_calls", _DROP), "missing field(s) target_calls"),
        (_set("columns", lambda c: c[:-1]), "columns: not this playground's columns"),
        (
            _set("data.follower_q3", lambda c: c[:-1]),
            "data.follower_q3 has 99 values, expected 100 (steps)",
        ),
        (_set("data.error_m", _DROP), "data.error_m: missing"),
        (_set("data.time_s.5", None), "data.time_s[5]: null where a finite number"),
        (_set("data.tau2.7", "1.0"), "data.tau2[7]: expected a number or null, got str"),
        (_set("config.controller", "x"), "config: unknown controller 'x'"),
        (_set("config.loss", 2.0), "config: "),
        (_set("config.speed", "fast"), "config.speed: expected a finite number"),
        (_set("config.receiver", _DROP), "config: missing field(s) receiver"),
        (_set("config.period", 0.002), "config: unknown field(s) period"),
        (_set("events.4.cfg.delay", "bogus"), "events[4].cfg: unknown delay spec 'bogus'"),
        (_set("events.1.kind", "foo"), "events[1].kind 'foo' unknown"),
        (_set("events.3.step", 10), "events[3].step 10 comes before"),
        (_set("events.4.step", 101), "events[4].step 101: expected a step in [0, 100]"),
        (_set("events.3.spec", "outage:x"), "events[3].spec: "),
        (
            _set("events.5.rebuilt", False),
            "events[5].rebuilt is false, but the config change it records gives true",
        ),
        (
            _set("target_calls.12", lambda c: [c[0], float("nan"), *c[2:]]),
            "target_calls[12]: not 4 finite numbers",
        ),
        (_set("target_calls.3", lambda c: c[:3]), "target_calls[3]: not 4 finite numbers"),
        (_set("targets", 5), "targets 5 is not the number of target_calls"),
        (_set("period_s", 0.002), "period_s 0.002 differs from this playground's 0.004 s"),
        (_set("seed", 3), "seed 3 differs from this playground's 0"),
        (_set("steps", 15_001), "steps 15001: expected 1 to 15000 (60 s"),
        (_set("lookahead_steps", 12), "lookahead_steps 12 is not the config's action delay"),
        (_set("events.4.cfg.delay", "trace:/etc/passwd"), "events[4].cfg.delay: trace files"),
        (lambda b: b.clear() or b.update({"x": [1]}), "missing field(s) seed, period_s"),
    ],
)
def test_a_malformed_upload_is_422_naming_the_field_and_changes_nothing(client, runner,
                                                                        download, change,
                                                                        message):  # fmt: skip
    import copy

    rid = runner.record(True)["id"]  # a recording running: it stays, and keeps recording
    client.post("/api/step", json={"n": 10})
    body = copy.deepcopy(download)
    change(body)
    cfg, loop, steps = runner.cfg, runner.loop, runner.total_steps
    r = client.post("/api/recordings", content=json.dumps(body),
                    headers={"content-type": "application/json"})  # fmt: skip
    assert r.status_code == 422, r.text
    assert r.json()["detail"].startswith("recording upload: ")
    assert message in r.json()["detail"]
    assert runner.cfg == cfg and runner.loop is loop and runner.total_steps == steps
    client.post("/api/step", json={"n": 5})
    assert runner.total_steps == steps + 5 and runner.loop.step_index == 15
    assert [x["id"] for x in client.get("/api/recordings").json()] == [rid]
    assert client.post("/api/record", json={"on": False}).json()["steps"] == 15
    # The download itself loads (no id was spent on the refused one).
    ok = client.post("/api/recordings", json=download)
    assert ok.status_code == 200 and ok.json()["id"] == "rec-0002"

"""Your own weights: ``drrl eval --weights DIR`` and ``drrl serve --weights DIR`` load the
learned parts of a training run's folder instead of the shipped ones, say which came from
where, name the file that is missing or from another architecture, and give a run an
identity of its own."""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.devtools import free_port
from app.devtools.cli import main
from app.sim.config import LiveCfg
from app.sim.runner import LiveRunner
from app.web.server import create_app
from drrl_core.controllers import weights
from drrl_core.policy_io import load_policy


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A test-sized ``drrl train-residual --out DIR``: the trainer the command runs, on a tiny
    budget; the folder holds what the command's holds (best_policy.pt and its .json,
    train_config.json, summary.json, the checkpoint)."""
    from drrl_core.controllers.residual import ResidualCfg  # noqa: F401  (registers drrl)
    from drrl_core.training.banks import BankCfg
    from drrl_core.training.env import EpisodeCfg
    from drrl_core.training.residual import ResidualTrainCfg, SACCfg, train

    root = tmp_path_factory.mktemp("own-weights")
    bank = BankCfg(seed=1000, figure8=1, lissajous=1, cache_dir=str(root / "bank"))
    episode = EpisodeCfg(episode_steps=60, warmup_steps=20, bank=bank)
    sac = SACCfg(total_steps=120, net_arch=(8, 8), learning_starts=60, batch_size=16,
                 validate_every=60, checkpoint_every=60, buffer_size=500)  # fmt: skip
    cfg = ResidualTrainCfg(sac=sac, episode=episode, estimator="extrapolate",
                           validation_episodes=1)  # fmt: skip
    out = root / "runs" / "X"
    train(cfg, out, progress=False)
    return out


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_run_folder_replaces_the_parts_it_holds_and_the_rest_stay_shipped(run_dir):
    ws = weights.weight_set(run_dir)
    assert ws.what == "a residual training run" and ws.dir == run_dir.resolve()
    assert ws.files == {
        "residual_policy.pt": run_dir / "best_policy.pt",
        "residual_sac.pt": run_dir / "best_policy.pt",
    }  # as its --ship would
    with weights.use_set(ws):
        assert weights.shipped("residual_policy.pt") == run_dir / "best_policy.pt"
        assert weights.shipped("estimator.pt") == weights.ESTIMATOR_FILE  # not in the run
        sent = weights.file_bytes(["estimator.pt", "residual_policy.pt"])  # a Ray task's files
        assert sent["residual_policy.pt"] == (run_dir / "best_policy.pt").read_bytes()
        assert sent["residual_policy.json"] == (run_dir / "best_policy.json").read_bytes()
        assert sent["estimator.pt"] == weights.ESTIMATOR_FILE.read_bytes()
    assert weights.shipped("residual_policy.pt") == weights.RESIDUAL_POLICY_FILE  # restored
    files = ws.listing()["files"]
    assert files["residual_policy.pt"] == {"from": "yours", "file": str(run_dir / "best_policy.pt")}
    assert files["estimator.pt"]["from"] == "shipped"
    assert weights.users(ws) == ["drrl", "drrl-sac"]


def test_a_folder_of_weights_files_and_a_sweep(run_dir, tmp_path):
    files = tmp_path / "files"
    files.mkdir()
    for suffix in (".pt", ".json"):
        shutil.copy(run_dir / f"best_policy{suffix}", files / f"residual_policy{suffix}")
        shutil.copy(weights.ESTIMATOR_FILE.with_suffix(suffix), files / f"estimator{suffix}")
    ws = weights.weight_set(files)
    assert ws.what == "a folder of weights files"
    assert set(ws.files) == {"estimator.pt", "residual_policy.pt"}
    sweep = tmp_path / "sweep"
    shutil.copytree(run_dir, sweep / "seed3")
    (sweep / "sweep.json").write_text(json.dumps({"best_seed": 3}))
    ws = weights.weight_set(sweep)
    assert ws.dir == (sweep / "seed3").resolve() and "best seed (3)" in ws.what


def _other_architecture(run_dir, dest):
    """The run's policy file beside a config of another observation: it fits no longer."""
    shutil.copytree(run_dir, dest)
    meta = json.loads((dest / "best_policy.json").read_text())
    meta["residual"]["observe_mismatch"] = not meta["residual"].get("observe_mismatch", False)
    (dest / "best_policy.json").write_text(json.dumps(meta))
    return dest


def test_errors_name_the_folder_or_the_file(run_dir, tmp_path):
    with pytest.raises(weights.WeightSetError, match="no such folder"):
        weights.weight_set(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(weights.WeightSetError, match=r"no weights file in .*best_policy\.pt"):
        weights.weight_set(empty)
    half = tmp_path / "half"
    half.mkdir()
    shutil.copy(weights.PMDC_POLICY_FILE, half / "pmdc_policy.pt")
    shutil.copy(weights.PMDC_POLICY_FILE.with_suffix(".json"), half / "pmdc_policy.json")
    with pytest.raises(weights.WeightSetError, match=r"half/pmdc_sbsp\.pt is missing"):
        weights.weight_set(half)
    no_json = tmp_path / "no-json"
    shutil.copytree(run_dir, no_json)
    (no_json / "best_policy.json").unlink()
    with pytest.raises(weights.WeightSetError, match=r"no-json/best_policy\.json is missing"):
        weights.weight_set(no_json)
    other = weights.weight_set(_other_architecture(run_dir, tmp_path / "other"))
    with pytest.raises(weights.WeightSetError, match=r"other/best_policy\.pt fits \(obs, act\)"):
        weights.check_set(other, ["drrl"])


@pytest.mark.parametrize(
    "args, message",
    [
        (["--weights", "{tmp}/nowhere"], "no such folder"),
        (["--weights", "{other}"], "other/best_policy.pt fits (obs, act)"),
        (["--controller", "pd", "--weights", "{run}"], "none of the controllers (pd) loads"),
    ],
)
def test_eval_refuses_weights_it_cannot_use(run_dir, tmp_path, capsys, args, message):
    other = _other_architecture(run_dir, tmp_path / "other")
    args = [a.format(tmp=tmp_path, other=other, run=run_dir) for a in args]
    if "--controller" not in args:
        args = ["--controller", "drrl", *args]
    with pytest.raises(SystemExit) as e:
        main(["eval", "--delay", "none", "--seeds", "0", "--duration", "0.2", "--no-plots",
              "--out", str(tmp_path / "out"), *args])  # fmt: skip
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before any run


def test_eval_with_your_weights_is_a_run_of_its_own(run_dir, tmp_path, capsys):
    out = tmp_path / "out"
    base = ["eval", "--controller", "drrl", "--delay", "paper-var", "--seeds", "0",
            "--duration", "0.5", "--no-plots", "--workers", "1", "--out", str(out)]  # fmt: skip
    assert main(base) == 0
    shipped = json.loads((out / "results.json").read_text())
    assert main([*base, "--weights", str(run_dir)]) == 0
    err = capsys.readouterr().err
    assert "skipped" not in err  # the shipped run's cached result is not reused
    assert "residual_policy.pt <- " + str(run_dir / "best_policy.pt") in err
    yours = json.loads((out / "results.json").read_text())
    p0, p1 = shipped["protocol"], yours["protocol"]
    assert p0["weights"] is None
    assert p0["weights_sha256"]["residual_policy.pt"] == _sha(weights.RESIDUAL_POLICY_FILE)
    assert p1["weights_sha256"]["residual_policy.pt"] == _sha(run_dir / "best_policy.pt")
    assert p1["weights_sha256"]["estimator.pt"] == p0["weights_sha256"]["estimator.pt"]
    assert p1["weights"]["dir"] == str(run_dir.resolve())
    assert p1["weights"]["files"]["residual_policy.pt"]["from"] == "yours"
    assert p1["weights"]["files"]["estimator.pt"]["from"] == "shipped"
    assert len(list((out / ".runs").glob("*.json"))) == 2  # two identities, two cached runs


def _policy_of(runner):
    return runner.loop.controller.policy  # the ResidualAgent's


def test_the_playground_runs_on_your_weights_and_lists_them(run_dir):
    ws = weights.weight_set(run_dir)
    runner = LiveRunner(LiveCfg(controller="drrl"), weight_set=ws)
    try:
        with TestClient(create_app(runner, results_dir=run_dir)) as client:
            w = client.get("/api/weights").json()
            assert w["active"] == "X" and [s["name"] for s in w["sets"]] == ["shipped", "X"]
            assert w["sets"][1]["replaces"] == ["residual_policy.pt", "residual_sac.pt"]
            assert w["files"]["residual_policy.pt"]["from"] == "yours"
            assert w["controllers"]["drrl"] == {"estimator.pt": "shipped",
                                                "residual_policy.pt": "yours"}  # fmt: skip
            assert w["controllers"]["drrl-nominal-lstm"] == {"estimator.pt": "shipped"}
            ran = _policy_of(runner)
            own = load_policy(run_dir / "best_policy.pt", ran.obs_dim, ran.act_dim)[0]
            for a, b in zip(ran.weights, own.weights, strict=True):
                np.testing.assert_array_equal(a, b)  # the run's policy drives the follower
            client.put("/api/config", json={"controller": "drrl-sac"})  # rebuilt: still yours
            for a, b in zip(_policy_of(runner).weights, own.weights, strict=True):
                np.testing.assert_array_equal(a, b)
            # A/B of yours against the shipped policy: the twin on the package's weights.
            assert w["shipped_twins"] == ["drrl@shipped", "drrl-sac@shipped"]
            twin_files = w["controllers"]["drrl@shipped"]
            assert twin_files == {"estimator.pt": "shipped", "residual_policy.pt": "shipped"}
            listed = {c["name"]: c for c in client.get("/api/controllers").json()}
            assert listed["drrl@shipped"]["available"]
            assert "shipped weights" in listed["drrl@shipped"]["description"]
            r = client.put("/api/config", json={"controller": "drrl", "compare": "drrl@shipped"})
            assert r.status_code == 200, r.text
            twin = runner.loop.compare.controller.policy
            shipped = load_policy(weights.RESIDUAL_POLICY_FILE, twin.obs_dim, twin.act_dim)[0]
            for a, b in zip(twin.weights, shipped.weights, strict=True):
                np.testing.assert_array_equal(a, b)  # the compare follower: the shipped one
            for a, b in zip(_policy_of(runner).weights, own.weights, strict=True):
                np.testing.assert_array_equal(a, b)  # the follower: still yours
            r = client.put("/api/config", json={"compare": "hold@shipped"})
            assert r.status_code == 422  # no weights of its own: not a twin
    finally:
        runner.stop()
    plain = LiveRunner(LiveCfg(controller="drrl"))
    try:
        assert plain.weights["active"] == "shipped" and len(plain.weights["sets"]) == 1
        p = _policy_of(plain)
        shipped = load_policy(weights.RESIDUAL_POLICY_FILE, p.obs_dim, p.act_dim)[0]
        for a, b in zip(p.weights, shipped.weights, strict=True):
            np.testing.assert_array_equal(a, b)
        assert [a.shape for a in p.weights] != [a.shape for a in ran.weights]  # not the run's
    finally:
        plain.stop()


def test_serve_refuses_weights_it_cannot_use(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["serve", "--weights", str(tmp_path / "nowhere"), "--no-data-dir"])
    assert e.value.code == 2 and "nowhere: no such folder" in capsys.readouterr().err


@pytest.mark.slow
def test_drrl_serve_weights_shows_the_trained_policy(run_dir, tmp_path):
    port, vport = free_port(), free_port()
    exe = os.path.join(os.path.dirname(sys.executable), "drrl")
    log = (tmp_path / "serve.log").open("w")
    proc = subprocess.Popen([exe, "serve", "--port", str(port), "--viser-port", str(vport),
                             "--no-data-dir", "--weights", str(run_dir)],
                            stdout=log, stderr=subprocess.STDOUT)  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert proc.poll() is None, (tmp_path / "serve.log").read_text()
            assert time.monotonic() < deadline, "drrl serve did not come up"
            time.sleep(0.3)
        assert httpx.get(f"{url}/api/config").json()["controller"] == "drrl"  # yours, at once
        w = httpx.get(f"{url}/api/weights").json()
        assert w["active"] == "X" and w["controllers"]["drrl"]["residual_policy.pt"] == "yours"
        ctrl = {c["name"]: c for c in httpx.get(f"{url}/api/controllers").json()}
        assert ctrl["drrl"]["available"] and ctrl["drrl-sac"]["available"]
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        log.close()
    assert f"weights from {run_dir.resolve()}" in (tmp_path / "serve.log").read_text()

"""Sweeps of ``drrl eval``: parallel = serial, resume, a killed worker, Ray."""

import json
import os
import signal
from pathlib import Path

import pytest

from drrl_core.controllers import REGISTRY, register
from drrl_core.controllers.classical import _hold
from drrl_core.evaluate import EvalCfg, run_eval
from drrl_core.loop import LoopCfg

GRID = EvalCfg(controllers=("hold", "extrapolate"), delays=("paper-var", "paper-low"),
               seeds=(0, 1), duration_s=0.6, loop=LoopCfg())  # fmt: skip


def _metrics(out):
    return [(r["controller"], r["delay"], r["seed"], r["metrics"]) for r in out.results["runs"]]


@pytest.fixture(scope="module")
def serial():
    return run_eval(GRID, workers=1)


def test_two_workers_give_the_serial_results_in_the_serial_order(serial):
    par = run_eval(GRID, workers=2)
    assert _metrics(par) == _metrics(serial)
    assert par.results["summary"] == serial.results["summary"]
    assert [r["controller"] for r in serial.results["runs"][:4]] == ["hold"] * 2 + [
        "extrapolate"
    ] * 2


def test_a_resumed_sweep_skips_finished_runs(tmp_path, serial):
    seen = []
    first = run_eval(GRID, workers=2, out_dir=tmp_path, on_trial=seen.append)
    assert first.skipped == 0 and len(seen) == 8
    assert len(list((tmp_path / ".runs").glob("*.json"))) == 8
    again = run_eval(GRID, workers=2, out_dir=tmp_path)
    assert again.skipped == 8 and _metrics(again) == _metrics(serial)
    # A run is keyed by everything that defines it: another loss is a new run.
    other = run_eval(EvalCfg(controllers=("hold",), delays=("paper-var",), seeds=(0,),
                             duration_s=0.6, loop=LoopCfg(loss=0.1)), out_dir=tmp_path)  # fmt: skip
    assert other.skipped == 0


def test_a_worker_killed_mid_run_is_retried_and_the_sweep_completes(tmp_path, serial):
    marker = tmp_path / "killed-once"

    @register("test-dies-once", "hold, but its first worker is killed mid-build")
    def _dies(ctx):
        if not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return _hold(ctx)

    try:
        cfg = EvalCfg(controllers=("hold", "test-dies-once"), delays=("paper-var",),
                      seeds=(0, 1), duration_s=0.6)  # fmt: skip
        out = run_eval(cfg, workers=2)
    finally:
        del REGISTRY["test-dies-once"]
    assert marker.exists() and not out.failed
    runs = out.results["runs"]
    assert [r["controller"] for r in runs] == ["hold", "hold", "test-dies-once", "test-dies-once"]
    assert runs[2]["metrics"] == runs[0]["metrics"]  # the retried run is the same run


def test_a_run_that_always_dies_is_reported_without_losing_the_others(tmp_path):
    @register("test-always-dies", "a controller whose worker always dies")
    def _dies(ctx):
        os.kill(os.getpid(), signal.SIGKILL)

    try:
        cfg = EvalCfg(controllers=("hold", "test-always-dies"), delays=("paper-var",),
                      seeds=(0,), duration_s=0.6)  # fmt: skip
        out = run_eval(cfg, workers=2)
    finally:
        del REGISTRY["test-always-dies"]
    assert [r["controller"] for r in out.results["runs"]] == ["hold"]
    (f,) = out.results["failed"]
    assert f["controller"] == "test-always-dies" and f["attempts"] == 2
    assert "worker died" in f["error"]
    json.dumps(out.results)  # still a valid results.json


def test_a_repeated_setting_is_run_as_often_as_asked():
    cfg = EvalCfg(controllers=("hold",), delays=("paper-var", "paper-var"), seeds=(0,),
                  duration_s=0.4)  # fmt: skip
    out = run_eval(cfg, workers=2)
    runs = out.results["runs"]
    assert len(runs) == 2 and runs[0]["metrics"] == runs[1]["metrics"], out.failed


def test_the_run_digest_leaves_out_the_trainers_and_no_run_imports_them():
    """The trainers are outside ``code_digest`` (a training change keeps every cached run);
    that is sound only while nothing else in the package imports them."""
    import ast

    import drrl_core
    from drrl_core import runs

    root = Path(drrl_core.__file__).parent
    for p in root.rglob("*.py"):
        if p.relative_to(root).parts[0] == runs.TRAINERS_DIR:
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            assert not any(n.startswith("drrl_core.training") for n in names), (p, names)
    assert (root / runs.TRAINERS_DIR).is_dir()

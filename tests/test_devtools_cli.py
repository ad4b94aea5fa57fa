import json
import subprocess
import sys

import pytest

from app.devtools.cli import main

RUN_KEYS = {
    "controller",
    "delay",
    "trajectory",
    "receiver",
    "seed",
    "metrics",
    "wall_s",
    "ms_per_step",
}
METRIC_KEYS = {"mean_m", "p95_m", "max_m", "std_m", "joint_rmse_rad", "chatter_nm", "diverged"}
SUMMARY_KEYS = {
    "controller",
    "delay",
    "trajectory",
    "receiver",
    "mean_m",
    "p95_m",
    "max_m",
    "std_m",
    "chatter_nm",
    "mean_m_seed_std",
    "diverged_runs",
}


def test_eval_smoke_run_writes_the_contract(tmp_path, capsys):
    out = tmp_path / "res"
    rc = main(
        [
            "eval",
            "--controller",
            "pd",
            "oracle-ahead",
            "extrapolate",
            "--delay",
            "paper-var",
            "constant:20",
            "--seeds",
            "0",
            "1",
            "--duration",
            "1",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    assert set(res) == {"protocol", "runs", "summary"}
    assert res["protocol"]["references"]["lissajous/seed0"]["centre_m"] == [0.4, 0.0, 0.4]
    assert res["protocol"]["physics_dt_s"] == 0.001
    assert len(res["runs"]) == 3 * 2 * 2
    for run in res["runs"]:
        assert RUN_KEYS <= set(run) and METRIC_KEYS <= set(run["metrics"])
    for row in res["summary"]:
        assert SUMMARY_KEYS <= set(row)
    assert (out / "results.md").read_text().startswith("| controller")
    for png in ("error_over_time.png", "delay_pattern.png", "paths_3d.png"):
        assert (out / png).stat().st_size > 1000
    assert "| oracle-ahead | paper-var |" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--delay", "uniform:200:100"], "must not exceed"),
        (["--delay", "trace:/no/such/file"], "not found"),
        (["--controller", "nope"], "unknown controller"),
        (["--trajectory", "csv:/no/such.csv"], "not found"),
        (["--duration", "-1"], "duration"),
        (["--loss", "2"], "loss"),
        (["--plant", "payload:9"], "payload must be in"),
        (["--plant", "nominal", "wind:3"], "unknown plant"),
    ],
)
def test_eval_refuses_bad_flags(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["eval", "--duration", "0.1", "--out", str(tmp_path), *args])
    assert e.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "results.json").exists()


def test_eval_list_names_every_controller(capsys):
    assert main(["eval", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("pd", "oracle", "oracle-ahead", "extrapolate"):
        assert f"\n{name} " in "\n" + out


def test_bench_output_is_well_formed(tmp_path):
    f = tmp_path / "bench.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.devtools.cli",
            "bench",
            "--controller",
            "oracle-ahead",
            "--steps",
            "50",
            "--warmup",
            "10",
            "--json",
            str(f),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    b = json.loads(f.read_text())
    assert json.loads(proc.stdout) == b
    assert b["controller"] == "oracle-ahead" and b["steps"] == 50 and b["threads"] == 1
    assert set(b["parts"]) == {"leader", "channel", "estimator", "controller", "physics", "total"}
    med = {k: v["median_ms"] for k, v in b["parts"].items()}
    assert all(v > 0 for v in med.values())
    # ``total`` is the agent's whole step: each step's total covers its channel, estimator,
    # controller and physics parts, so its median cannot be below any of theirs.
    for part in ("channel", "estimator", "controller", "physics"):
        assert med["total"] >= med[part], part
    assert b["realtime_factor"] == pytest.approx(4.0 / (med["total"] + med["leader"]))


def test_eval_scale_flags_are_checked(tmp_path, capsys, monkeypatch):
    from app.devtools.cli import main

    with pytest.raises(SystemExit) as e:
        main(["eval", "--controller", "hold", "--workers", "0", "--out", str(tmp_path)])
    assert e.value.code == 2 and "--workers must be >= 1" in capsys.readouterr().err
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda n, *a: None if n == "ray" else real(n, *a))  # fmt: skip
    with pytest.raises(SystemExit) as e:
        main(["eval", "--controller", "hold", "--ray", "--out", str(tmp_path)])
    assert e.value.code == 2 and 'pip install -e ".[ray]"' in capsys.readouterr().err


def test_a_training_sweep_cannot_resume_all_seeds_at_once(tmp_path, capsys):
    from app.devtools.cli import main

    with pytest.raises(SystemExit) as e:
        main(["train-pmdc", "--out", str(tmp_path), "--seeds", "1", "2", "--resume"])
    assert e.value.code == 2 and "--resume takes one run" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--init", "/no/such/policy.pt"], "--init: no policy file"),
        (["--stage", "bc", "--init", __file__], "starts the sac stage"),
        (["--rounds", "0"], "rounds must be >= 1"),
        (["--stage", "bc", "--resume"], "no checkpoint"),
        (["--student", "room", "--student-net", "per-joint"], "needs residual.observation in"),
        (["--student", "gate", "--warmup-steps", "-1"], "--warmup-steps must be >= 0"),
    ],
)
def test_train_residual_refuses_bad_flags(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["train-residual", "--out", str(tmp_path / "run"), *args])
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_bench_against_times_both_loops_in_one_run(capsys):
    """Two controllers stepped in turn: both parts reported, and the ratio of their totals."""
    from drrl_core.bench import run_bench

    b = run_bench("oracle-ahead", steps=40, warmup=5, against="pd")
    assert b["controller"] == "oracle-ahead" and b["against"]["controller"] == "pd"
    assert set(b["against"]["parts"]) == set(b["parts"])
    total, other = b["parts"]["total"]["median_ms"], b["against"]["parts"]["total"]["median_ms"]
    assert total > 0 and other > 0 and b["total_ratio"] == pytest.approx(total / other)
    from app.devtools.cli import main

    with pytest.raises(SystemExit) as e:
        main(["bench", "--controller", "pd", "--against", "nope", "--steps", "5"])
    assert e.value.code == 2 and "nope" in capsys.readouterr().err

import json
import math

import pytest

from drrl_core.training import run
from drrl_core.training.residual import PRESETS


def test_pick_preset_applies_overrides_and_names_the_choices():
    cfg = run.pick_preset(PRESETS, "cpu", seed=4)
    assert cfg.seed == 4 and cfg.total_steps == PRESETS["cpu"].total_steps
    assert PRESETS["cpu"].seed == 0  # the preset itself is untouched
    with pytest.raises(ValueError, match="unknown preset 'big'; presets: paper, cpu"):
        run.pick_preset(PRESETS, "big")


def test_best_keeps_the_better_score_either_way():
    low = run.Best(higher=False)
    assert low.value == math.inf
    assert low.offer(0.5, update=1) and not low.offer(0.7, update=2) and low.offer(0.2, update=3)
    assert (low.value, low.info) == (0.2, {"update": 3})
    high = run.Best(higher=True)
    assert high.offer(-3.0, step=1) and not high.offer(-4.0, step=2)
    assert high.info == {"step": 1}


def test_wall_clock_counts_the_time_of_earlier_sessions():
    c = run.WallClock(prior_s=100.0, limit_s=50.0)
    assert c.elapsed_s >= 100.0 and c.expired
    assert not run.WallClock(prior_s=0.0, limit_s=3600.0).expired


def test_log_is_appended_on_resume_and_rewritten_otherwise(tmp_path):
    d = run.RunDir(tmp_path / "r")
    log = d.log("log.csv", ["step", "x"])
    log.row([1, 0.5])
    log.close()
    d2 = run.RunDir(tmp_path / "r", resume=True, checkpoint="log.csv")
    log = d2.log("log.csv", ["step", "x"])
    log.row([2, 0.4])
    log.close()
    assert (tmp_path / "r" / "log.csv").read_text().splitlines() == ["step,x", "1,0.5", "2,0.4"]
    log = run.RunDir(tmp_path / "r").log("log.csv", ["step", "x"])
    log.close()
    assert (tmp_path / "r" / "log.csv").read_text().splitlines() == ["step,x"]


def test_resume_without_checkpoint_fails_before_any_work(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint at .*last.pt"):
        run.RunDir(tmp_path / "none", resume=True, checkpoint="last.pt")
    assert not (tmp_path / "none").exists()


def test_ship_copies_with_metadata_and_refuses_broken_files(tmp_path):
    src = run.RunDir(tmp_path / "run")
    (src / "best.pt").write_bytes(b"weights")
    src.write_json("best.json", {"net": 1})
    src.write_json("summary.json", {"updates": 9})
    dest = tmp_path / "pkg" / "estimator.pt"
    out = run.ship(src.path, {"best.pt": dest}, {"run_summary": "summary.json"})
    assert out == [dest] and dest.read_bytes() == b"weights"
    assert json.loads(dest.with_suffix(".json").read_text()) == {
        "net": 1,
        "run_summary": {"updates": 9},
    }

    def refuse(p):
        raise ValueError(f"{p.name} does not load")

    (src / "best.pt").write_bytes(b"other")
    with pytest.raises(ValueError, match="best.pt does not load"):
        run.ship(src.path, {"best.pt": dest}, check=refuse)
    assert dest.read_bytes() == b"weights"  # nothing shipped
    with pytest.raises(FileNotFoundError, match="missing"):
        run.ship(tmp_path / "empty", {"best.pt": dest})

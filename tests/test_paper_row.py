"""drrl-paper's trainer (drrl_core/training/paper_row.py): SAC posed as the known-answer case,
on a family of plants, with no cancel."""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from drrl_core.controllers.residual import load_policy_file
from drrl_core.training import paper_row
from drrl_core.training.banks import BankCfg


@pytest.mark.parametrize("observe_mismatch", [False, True])
def test_a_test_sized_run_validates_on_its_family_and_writes_a_deployable_policy(
    tmp_path, observe_mismatch
):
    cfg = paper_row.PaperRowCfg(estimator="extrapolate", episode_steps=200,
                                validation_episodes=1, plants="payload:0.5 | tilt:2",
                                bank=BankCfg(figure8=1, lissajous=1))  # fmt: skip
    cfg = replace(cfg, residual=replace(cfg.residual, observe_mismatch=observe_mismatch))
    cfg = replace(cfg, sac=replace(cfg.sac, total_steps=60, net_arch=(16, 16), batch_size=16,
                                   learning_starts=16, buffer_size=1000, validate_every=30,
                                   checkpoint_every=30, actor_burn_in_steps=60))  # fmt: skip
    out = paper_row.train(cfg, tmp_path, progress=False)
    assert np.isfinite(out["zero_mm"]) and len(out["curve"]) == 2
    # The actor burnt in throughout: the best policy is the zero correction, scored as zero.
    assert out["best_error_mm"] == out["zero_mm"]
    policy, rcfg = load_policy_file(tmp_path / "best_policy.pt")
    assert rcfg.decision_steps == 10 and rcfg.observe_in_flight and not rcfg.replay_residual
    # (--observe-mismatch: the policy reads the innovation and the disturbance estimate too)
    assert rcfg.observe_mismatch == observe_mismatch and policy.obs_dim == rcfg.obs_dim
    np.testing.assert_allclose(policy(np.ones(rcfg.obs_dim)), 0.0, atol=1e-9)
    # Shipped into a weights folder, it is what drrl-paper loads.
    shipped = paper_row.ship(tmp_path, tmp_path / "weights" / "residual_paper.pt")
    assert {p.name for p in shipped} >= {"residual_paper.pt"}


def test_the_cli_refuses_what_the_paper_row_fixes():
    r = subprocess.run([sys.executable, "-m", "app.devtools.cli", "train-residual", "--paper-row",
                        "--bound-nm", "3"], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and "--paper-row fixes its own set-up: drop --bound-nm" in r.stderr


@pytest.mark.parametrize(("case", "flag"), [(["--known-answer", "payload"], ["--observe-mismatch"]),
                                          ([], ["--observe-mismatch"]),
                                          ([], ["--action-cost", "1"]),
                                          (["--paper-row"], ["--action-cost", "-1"])])  # fmt: skip
def test_the_paper_rows_and_known_answers_own_flags_are_refused_elsewhere(case, flag):
    r = subprocess.run([sys.executable, "-m", "app.devtools.cli", "train-residual", *case, *flag],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and flag[0] in r.stderr, r.stderr

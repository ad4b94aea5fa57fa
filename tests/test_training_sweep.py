import json

import pytest

from drrl_core.controllers.residual import ResidualCfg
from drrl_core.policy_io import load_policy
from drrl_core.training import residual
from drrl_core.training.banks import BankCfg
from drrl_core.training.env import EpisodeCfg
from drrl_core.training.sac import SACCfg
from drrl_core.training.sweep import train_seeds


def _tiny(tmp_path) -> residual.ResidualTrainCfg:
    bank = BankCfg(seed=1000, figure8=1, lissajous=0, cache_dir=str(tmp_path / "cache"))
    sac = SACCfg(total_steps=120, net_arch=(8, 8), learning_starts=60, batch_size=16,
                 validate_every=60, checkpoint_every=60, buffer_size=500)  # fmt: skip
    return residual.ResidualTrainCfg(
        sac=sac,
        episode=EpisodeCfg(episode_steps=40, warmup_steps=20, bank=bank),
        estimator="extrapolate",
        residual=ResidualCfg(bound_nm=(0.5,) * 6),
        validation_episodes=1,
    )


def _check(report, out, seeds):
    assert set(report["seeds"]) == {str(s) for s in seeds}
    scores = {int(k): v["validation"] for k, v in report["seeds"].items()}
    assert report["best_seed"] == max(scores, key=scores.get)
    for s in seeds:
        assert (out / f"seed{s}" / "best_policy.pt").is_file()
        summary = json.loads((out / f"seed{s}" / "summary.json").read_text())
        assert summary["best_return"] == scores[s]
    assert json.loads((out / "sweep.json").read_text()) == json.loads(json.dumps(report))


def test_seeds_train_in_parallel_and_the_best_is_shipped(tmp_path):
    out = tmp_path / "sweep"
    report = train_seeds(residual.TRAINER, _tiny(tmp_path), [3, 4], out, workers=2)
    _check(report, out, [3, 4])
    dest, _ = residual.ship(
        out / f"seed{report['best_seed']}", tmp_path / "w" / "residual_policy.pt"
    )
    _, meta = load_policy(dest, ResidualCfg().obs_dim, 6)
    assert meta["sweep"]["best_seed"] == report["best_seed"]
    assert set(meta["sweep"]["seeds"]) == {"3", "4"}  # every seed's validation recorded
    assert meta["seed"] == report["best_seed"]


def test_duplicate_seeds_are_refused(tmp_path):
    with pytest.raises(ValueError, match="distinct"):
        train_seeds(residual.TRAINER, _tiny(tmp_path), [1, 1], tmp_path / "x")

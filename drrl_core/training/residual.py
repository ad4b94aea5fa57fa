"""``drrl train-residual``: the residual SAC policy of DR-RL (Appendix A, second stage).

The estimator is frozen (the shipped LSTM) and part of the environment; episodes are drawn by
:class:`~drrl_core.envs.TeleopEnv` from the training references and the paper's three delay
settings under both receivers; warm-up transitions never reach the replay buffer. The best
policy by mean return of deterministic validation rollouts (a separate bank of references,
seeds that the evaluation never uses) is exported as a numpy MLP.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from drrl_core.envs import EpisodeCfg, PathBank, TeleopEnv, mean_return
from drrl_core.policy_io import NumpyPolicy, save_policy
from drrl_core.residual import RESIDUAL_POLICY_FILE, ResidualAgent, ResidualCfg, make_estimator
from drrl_core.sac_training import SACCfg, train_sac

PRESETS = {
    # DR-RL Table 1.
    "paper": SACCfg(
        total_steps=3_000_000,
        net_arch=(512, 256),
        lr=3e-5,
        alpha_lr=3e-4,
        batch_size=128,
        buffer_size=1_000_000,
        validate_every=50_000,
        checkpoint_every=50_000,
        max_wall_s=7 * 86400.0,
    ),
    # What fits a CPU session here (see README): smaller nets, a larger learning rate, and a
    # small initial temperature: the reward is of order -1 a step, and SB3's initial alpha = 1
    # made the entropy bonus swamp it (both first runs got worse than a zero residual).
    "cpu": SACCfg(
        alpha_init=0.01,
        total_steps=120_000,
        net_arch=(128, 128),
        lr=3e-4,
        alpha_lr=3e-4,
        batch_size=128,
        buffer_size=300_000,
        learning_starts=5_000,
        validate_every=10_000,
        checkpoint_every=10_000,
        max_wall_s=5400.0,
    ),
}


@dataclass(frozen=True)
class ResidualTrainCfg:
    """One ``drrl train-residual`` run."""

    preset: str = "cpu"
    sac: SACCfg = field(default_factory=lambda: PRESETS["cpu"])
    episode: EpisodeCfg = field(default_factory=EpisodeCfg)
    residual: ResidualCfg = field(default_factory=ResidualCfg)
    estimator: str = "lstm"
    """``lstm`` (DR-RL) or ``extrapolate`` (smoke tests)."""
    validation_episodes: int = 4
    validation_bank_seed: int = 2000
    """References of the validation rollouts (the training bank uses EpisodeCfg.bank_seed)."""
    validation_seed: int = 500
    """Channel and draw seeds of the validation rollouts (never 0, 1, 2)."""

    def __post_init__(self) -> None:
        if self.validation_episodes < 1:
            raise ValueError("validation_episodes must be >= 1")
        if self.validation_bank_seed == self.episode.bank_seed:
            raise ValueError("validation and training banks must use different seeds")
        if self.validation_seed in (0, 1, 2):
            raise ValueError("validation must not use the evaluation seeds 0, 1, 2")
        if self.estimator not in ("lstm", "extrapolate"):
            raise ValueError(f"estimator must be 'lstm' or 'extrapolate': {self.estimator!r}")

    @classmethod
    def from_preset(cls, name: str, seed: int = 0, **overrides) -> ResidualTrainCfg:
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}")
        return cls(preset=name, sac=replace(PRESETS[name], seed=seed), **overrides)


def _agent_factory(cfg: ResidualTrainCfg, policy: NumpyPolicy | None = None):
    def make(ctx):
        est = make_estimator(cfg.estimator, ctx)
        return ResidualAgent("drrl", est, ctx.nominal, ctx.dyn(), cfg.residual, policy)

    return make


def validation_return(cfg: ResidualTrainCfg, policy: NumpyPolicy, env: TeleopEnv) -> float:
    """Mean return of deterministic episodes of ``policy`` on the validation bank."""
    seeds = range(cfg.validation_seed, cfg.validation_seed + cfg.validation_episodes)
    return mean_return(env, policy, seeds)


def train(cfg: ResidualTrainCfg, out: Path, resume: bool = False, progress: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_config.json").write_text(json.dumps(asdict(cfg), indent=1) + "\n")
    t0 = time.perf_counter()
    bank = PathBank(cfg.episode)
    val_bank = PathBank(replace(cfg.episode, bank_seed=cfg.validation_bank_seed,
                                bank_figure8=2, bank_lissajous=2))  # fmt: skip
    make = _agent_factory(cfg)
    val_env = TeleopEnv(make, cfg.episode, val_bank)
    best_file = out / "best_policy.pt"
    # The nominal law alone (a zero residual) on the same validation rollouts: the bar a
    # learned residual has to clear.
    n_obs, n_act = cfg.residual.obs_dim, cfg.residual.act_dim
    zero = NumpyPolicy([np.zeros((n_act, n_obs))], [np.zeros(n_act)], n_obs, n_act)
    zero_return = validation_return(cfg, zero, val_env)

    def on_best(policy: NumpyPolicy, info: dict) -> None:
        meta = {"what": "DR-RL residual SAC actor (deterministic)", "preset": cfg.preset,
                "seed": cfg.sac.seed, "budget_steps": cfg.sac.total_steps,
                "estimator": cfg.estimator, "residual": asdict(cfg.residual),
                "zero_residual_validation_return": zero_return, **info}  # fmt: skip
        save_policy(policy, best_file, meta)

    summary = train_sac(
        lambda: TeleopEnv(make, cfg.episode, bank),
        cfg.sac,
        out,
        lambda p: validation_return(cfg, p, val_env),
        on_best,
        resume=resume,
        progress=progress,
    )
    summary["total_wall_s"] = time.perf_counter() - t0
    summary["zero_residual_validation_return"] = zero_return
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def ship(out: Path, dest: Path = RESIDUAL_POLICY_FILE) -> Path:
    """Copy the run's best policy (and its .json) into the package's weights."""
    src = out / "best_policy.pt"
    if not src.is_file():
        raise FileNotFoundError(f"no best policy in {out} (did training validate once?)")
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest)
    meta = json.loads(src.with_suffix(".json").read_text())
    for key, name in (("run", "summary.json"), ("train_config", "train_config.json")):
        if (out / name).is_file():
            meta[key] = json.loads((out / name).read_text())
    dest.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    return dest

"""``drrl-paper``: the paper's configuration, SAC alone on the randomised plants.

The estimator, the nominal law of Eq. (3)-(4) and a SAC residual torque (Eq. 5), with no
hand-written cancel: what SAC by itself removes of a plant's excess, the row beside ``drrl``
(whose adaptive cancel does that work by hand). SAC is posed as the known-answer case poses
it (:mod:`drrl_core.training.known_answer`: decisions of 10 control steps, the reward of the
decision its torque acts in, the critic first, a slow actor with fixed exploration, a warm-up
from the policy, observations normalised, the residual not replayed in the follower-side
predictor; the same residual bounds and reward), on the residual student's randomised family
(:data:`~drrl_core.training.residual.ROOM_TRAINING_PLANTS`: payload, link mass, friction,
lag, noise, and half the episodes a tilted base, perturbed links, ripple and per-joint
friction; no evaluation plant among them). Validation: held-out episodes drawn from the same
family (a bank and seeds of their own), mean TCP error, the zero correction as the first
candidate.

``drrl train-residual --paper-row --out DIR`` trains one seed; ``--ship`` copies its best
policy to ``drrl_core/weights/residual_paper.pt``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from drrl_core.controllers.residual import PAPER_FILE
from drrl_core.controllers.residual_cfg import ResidualCfg
from drrl_core.controllers.weights import WEIGHTS_DIR
from drrl_core.policy_io import NumpyPolicy, save_policy
from drrl_core.threads import limit_threads
from drrl_core.training import run
from drrl_core.training.banks import BankCfg
from drrl_core.training.env import EpisodeCfg, TeleopEnv
from drrl_core.training.known_answer import KnownAnswerCfg, validation_error_mm
from drrl_core.training.residual import MISMATCH_BANK, ROOM_TRAINING_PLANTS
from drrl_core.training.residual_task import ResidualTask
from drrl_core.training.reward import RewardCfg
from drrl_core.training.sac import SACCfg, train_sac
from drrl_core.training.sweep import Trainer

PAPER_POLICY_FILE = WEIGHTS_DIR / PAPER_FILE

_KNOWN = KnownAnswerCfg()


@dataclass(frozen=True)
class PaperRowCfg:
    """One ``drrl train-residual --paper-row`` run: the known-answer case's residual, reward
    and SAC, on a family of plants."""

    residual: ResidualCfg = replace(_KNOWN.residual, observe_mismatch=True)
    """The known-answer case's residual, also observing the follower-side predictor's
    innovation and disturbance estimate: with the paper's observation alone SAC learned one
    average correction for every plant (docs/residual.md)."""
    reward: RewardCfg = _KNOWN.reward
    sac: SACCfg = field(default_factory=lambda: replace(_KNOWN.sac, max_wall_s=2400.0))
    plants: str = ROOM_TRAINING_PLANTS
    estimator: str = "lstm"
    bank: BankCfg = MISMATCH_BANK
    """The leader references (the residual student's: the paper's figure-8s, Lissajous
    curves and the operator families); each bank draws them from its own seed."""
    episode_steps: int = 1500
    validation_episodes: int = 6
    validation_seed: int = 500
    validation_bank_seed: int = 2000
    train_bank_seed: int = MISMATCH_BANK.seed

    def __post_init__(self) -> None:
        if self.train_bank_seed == self.validation_bank_seed:
            raise ValueError("the training and validation banks must use different seeds")
        if self.validation_seed in (0, 1, 2):
            raise ValueError("validation must not use the evaluation seeds 0, 1, 2")

    @property
    def task(self) -> ResidualTask:
        return ResidualTask(self.residual, self.reward, self.estimator)

    def episode(self, bank_seed: int) -> EpisodeCfg:
        bank = replace(self.bank, seed=bank_seed)
        return EpisodeCfg(episode_steps=self.episode_steps, plant=self.plants, bank=bank)

    @property
    def validation_seeds(self) -> range:
        return range(self.validation_seed, self.validation_seed + self.validation_episodes)


def train(cfg: PaperRowCfg, out: Path, resume: bool = False, progress: bool = True) -> dict:
    """One seed: the zero correction's validation error, then SAC; writes ``summary.json``
    (the learning curve and the best policy's error) and ``best_policy.pt``."""
    limit_threads()
    rd = run.RunDir(out, resume, checkpoint="checkpoint.zip")
    rd.write_json("train_config.json", asdict(cfg))
    t0 = time.perf_counter()
    val_env = TeleopEnv(cfg.task, cfg.episode(cfg.validation_bank_seed))
    seeds = cfg.validation_seeds
    zero = np.zeros(cfg.residual.act_dim)
    zero_mm = validation_error_mm(val_env, lambda o: zero, seeds)
    curve: list[dict] = rd.read_json("curve.json") if resume and (rd / "curve.json").is_file() \
        else []  # fmt: skip
    t_train = time.perf_counter() - (curve[-1]["train_wall_s"] if curve else 0.0)

    def validate(policy: NumpyPolicy) -> float:
        err = validation_error_mm(val_env, policy, seeds)
        curve.append({"train_wall_s": round(time.perf_counter() - t_train, 1),
                      "error_mm": round(err, 3)})  # fmt: skip
        rd.write_json("curve.json", curve)
        return -err

    def on_best(policy: NumpyPolicy, info: dict) -> None:
        meta = {"what": "drrl-paper: the paper's configuration, a SAC residual with no cancel",
                "seed": cfg.sac.seed, "plants": cfg.plants, "residual": asdict(cfg.residual),
                "reward": asdict(cfg.reward), "estimator": cfg.estimator, **info}  # fmt: skip
        save_policy(policy, rd / "best_policy.pt", meta)

    summary = train_sac(lambda: TeleopEnv(cfg.task, cfg.episode(cfg.train_bank_seed)), cfg.sac,
                        rd.path, validate, on_best, resume=resume, progress=progress,
                        action_obs_columns=cfg.residual.action_obs_columns)  # fmt: skip
    result = {
        "zero_mm": zero_mm,
        "best_error_mm": -summary["best_return"],
        "train_wall_s": round(time.perf_counter() - t_train, 1),
        "total_wall_s": round(time.perf_counter() - t0, 1),
        "curve": curve,
        "steps": summary["steps"],
        "seed": cfg.sac.seed,
    }
    rd.write_json("summary.json", result)
    return result


def train_seed(cfg: PaperRowCfg, seed: int, out: Path) -> dict:
    """One seed of a sweep (:mod:`drrl_core.training.sweep`)."""
    return train(replace(cfg, sac=replace(cfg.sac, seed=seed)), out, progress=False)


TRAINER = Trainer("paper-row", train_seed, lambda s: s["best_error_mm"],
                  higher_is_better=False, needs_weights=("estimator.pt",))  # fmt: skip


def ship(out: Path, dest: Path = PAPER_POLICY_FILE) -> list[Path]:
    """Copy the run's best policy (and its .json, with the run's summary and config) into the
    package's weights as ``drrl-paper``'s."""
    return run.ship(out, {"best_policy.pt": dest},
                    {"run": "summary.json", "train_config": "train_config.json",
                     "sweep": "sweep.json"})  # fmt: skip

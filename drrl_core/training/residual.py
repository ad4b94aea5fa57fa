"""``drrl train-residual``: the residual SAC policy of DR-RL (Appendix A, second stage).

The estimator is frozen (the shipped LSTM) and part of the environment; episodes are drawn by
:class:`~drrl_core.training.env.TeleopEnv` from the training references and the paper's three
delay settings under both receivers; warm-up transitions never reach the replay buffer. The
best policy by mean return of deterministic validation rollouts (a separate bank of
references, seeds that the evaluation never uses) is exported as a numpy MLP.

The reward (Sec. 3.2.3, :mod:`drrl_core.training.reward`) and Sec. 3.2.1's observation are
the ``paper`` design. The default, ``mismatch`` (:meth:`ResidualTrainCfg.from_preset`),
scores the TCP error with normalised terms, shifts each reward to the action whose torque
reached that state (:mod:`drrl_core.training.shifted_buffer`), penalises a divergence over
SAC's horizon, trains on randomised plants and lets a zero correction compete in validation.

Two stages train it (``--stage``): ``bc``, the mismatch design's default, regresses a
privileged teacher in DAgger rounds (:mod:`drrl_core.training.supervised`); ``sac`` is SAC,
from a zero correction or, with ``init_policy``, fine-tuning a student.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from drrl_core.controllers.learned_gate import GATE_FILE
from drrl_core.controllers.nominal import NominalCfg
from drrl_core.controllers.residual import (
    BC_FILE,
    ESTIMATORS,
    GATE_MEMORY_RESIDUAL,
    GATE_OBSERVATIONS,
    GATE_RESIDUAL,
    LEARNED_RESIDUAL,
    MISMATCH_RESIDUAL,
    SAC_FILE,
    STUDENT_RESIDUAL,
    ResidualCfg,
)
from drrl_core.controllers.weights import RESIDUAL_POLICY_FILE
from drrl_core.policy_io import NumpyPolicy, PolicyFileError, save_policy
from drrl_core.training import run
from drrl_core.training.banks import BankCfg
from drrl_core.training.env import EpisodeCfg, TeleopEnv, mean_return
from drrl_core.training.residual_task import ResidualTask
from drrl_core.training.reward import (  # noqa: F401 (the reward, where trainers look)
    MISMATCH_REWARD,
    RewardCfg,
    regulariser,
    residual_reward,
)
from drrl_core.training.sac import SACCfg, train_sac
from drrl_core.training.supervised import SupervisedCfg, zero_policy
from drrl_core.training.sweep import Trainer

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
    # What fits a CPU session here (docs/training.md): smaller nets, a larger learning rate, and a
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


# Domain randomisation of the follower (drawn per episode from its channel seed). Ranges,
# not the evaluation's values: a payload up to 1.2 kg, link masses -10 % to +25 %, friction
# half to 2.5x, an actuator lag up to 6 ms, encoder noise up to 2e-4 rad and actuator noise
# up to 0.1 Nm; each range includes the nominal value, so near-nominal plants are drawn too.
TRAINING_PLANTS = (
    "random:payload:0:1.2+random:mass:0.9:1.25+random:friction:0.5:2.5+random:torque-lag:0:6"
    "+random:sensor-noise:0:0.0002+random:torque-noise:0:0.1+random:damping:0.5:2.5"
)
ROOM_TRAINING_PLANTS = (
    TRAINING_PLANTS
    + " | "
    + TRAINING_PLANTS
    + "+random:tilt:0:4+random:links:0:0.25+random:ripple:0:0.4:32+random:joint-friction:0:0.5"
)
"""The student's family, two alternatives drawn equally often: :data:`TRAINING_PLANTS`
alone (where the cancel is right and the label near zero: trained on the second alone, a
student added 4-5 mm on the nominal plant, seed 0, 30 s), and with the kinds the cancel has
no column for, all of them, each uniform: a base tilted 0-4 degrees toward any azimuth,
links perturbed by up to 0-25 % from a drawn seed, a ripple of 0-0.4 Nm at 32 per rad,
per-joint friction within 1 +- 0-0.5. No evaluation plant is among them (`gaz-friction` and
`pickup` are not drawn at all)."""
# Beside the paper's figure-8s and the Lissajous curves, the operator families the estimator
# trains on, so that the residual learns to leave slow, operator-like paths alone.
MISMATCH_BANK = BankCfg(circle=4, reaches=8, spline=4)
# The reward shift: the first recorded state a torque moves is one step after it acts.
REWARD_SHIFT_STEPS = NominalCfg().action_delay_steps + 1


DESIGNS = ("mismatch", "paper")
STAGES = ("bc", "sac")
STUDENTS = ("scale", "room", "gate", "gate-memory")
"""The supervised student's residual and family: ``scale``, a multiple of the adaptive
cancel's Coulomb reading (:data:`LEARNED_RESIDUAL`) on :data:`TRAINING_PLANTS` (the shipped
file's); ``room``, a torque on that cancel (:data:`STUDENT_RESIDUAL`) on
:data:`ROOM_TRAINING_PLANTS`, for what the cancel's basis cannot represent; ``gate``, the
share of the step from that cancel to the gated one, per joint (:data:`GATE_RESIDUAL`), on
the same family; ``gate-memory``, that gate observing also the step's mean size over 2 s
(:data:`GATE_MEMORY_RESIDUAL`)."""


@dataclass(frozen=True)
class ResidualTrainCfg:
    """One ``drrl train-residual`` run."""

    preset: str = "cpu"
    sac: SACCfg = field(default_factory=lambda: PRESETS["cpu"])
    episode: EpisodeCfg = field(default_factory=EpisodeCfg)
    residual: ResidualCfg = field(default_factory=ResidualCfg)
    reward: RewardCfg = field(default_factory=RewardCfg)
    design: str = "paper"
    """``paper``: Sec. 3.2's observation and reward on the nominal plant (the first shipped
    policy); ``mismatch``: see :meth:`from_preset`."""
    estimator: str = "lstm"
    """``lstm`` (DR-RL) or ``extrapolate`` (smoke tests)."""
    validation_episodes: int = 4
    validation_bank_seed: int = 2000
    """References of the validation rollouts (the training bank uses ``episode.bank.seed``)."""
    validation_seed: int = 500
    """Channel and draw seeds of the validation rollouts (never 0, 1, 2)."""
    zero_is_candidate: bool = False
    """Validation selects among the checkpoints *and* a zero policy: if no checkpoint beats
    a zero correction, the zero policy ships (the residual then never adds error to what
    the rest of the agent does; the mismatch design's rule)."""
    stage: str = "sac"
    """``bc``: the supervised student of the privileged teacher
    (:mod:`drrl_core.training.supervised`, the mismatch design's default); ``sac``: SAC
    from a zero correction (the paper's algorithm)."""
    supervised: SupervisedCfg = field(default_factory=SupervisedCfg)
    init_policy: str | None = None
    """SAC fine-tuning: the policy file (a supervised student) the actor starts at and the
    reward's trust region pulls toward; validation then scores mean TCP error, as the
    student's did, and the student is the first candidate."""

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise ValueError(f"stage must be one of {STAGES}, got {self.stage!r}")
        if self.init_policy is not None and self.stage != "sac":
            raise ValueError("init_policy (--init) starts the sac stage; the bc stage has none")

        gate_inputs = self.residual.observation in GATE_OBSERVATIONS
        if self.supervised.net == "per-joint" and not gate_inputs:
            raise ValueError("supervised.net 'per-joint' reads each joint's own features: it "
                             f"needs residual.observation in {GATE_OBSERVATIONS}")  # fmt: skip
        if self.validation_episodes < 1:
            raise ValueError("validation_episodes must be >= 1")
        if self.validation_bank_seed == self.episode.bank.seed:
            raise ValueError("validation and training banks must use different seeds")
        if self.validation_seed in (0, 1, 2):
            raise ValueError("validation must not use the evaluation seeds 0, 1, 2")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}: {self.estimator!r}")

    @classmethod
    def from_preset(cls, name: str, seed: int = 0, design: str = "mismatch",
                    stage: str | None = None, student: str = "scale",
                    **overrides) -> ResidualTrainCfg:  # fmt: skip
        """The preset's SAC under ``design``: ``mismatch`` (the default) observes the
        predictor's innovation and disturbance estimate, builds on the friction
        feed-forward law, scores each action by the state it reaches (the reward shifted by
        the action delay, normalised terms) and trains under :data:`TRAINING_PLANTS`;
        ``paper`` is Sec. 3.2 as first shipped. ``student``: the supervised stage's residual
        and family (:data:`STUDENTS`)."""
        if design not in DESIGNS:
            raise ValueError(f"design must be one of {DESIGNS}, got {design!r}")
        if student not in STUDENTS:
            raise ValueError(f"student must be one of {STUDENTS}, got {student!r}")
        sac = run.pick_preset(PRESETS, name, seed=seed)
        overrides_given = set(overrides)
        if design == "mismatch":
            # Exploration of std e^-2 = 0.14 of the bound around a zero correction; no
            # uniform random steps at the bound (they wrecked the first episode and filled
            # the buffer at the reward's floor): the zero-started actor explores from the
            # first step, updates start once a batch is in; lr 1e-4: at 3e-4, with the
            # regulariser still shifted to a later action, the actor left the zero
            # correction for one at its bound within 10,000 steps.
            sac = replace(sac, reward_shift_steps=REWARD_SHIFT_STEPS, residual_start_log_std=-2.0,
                          learning_starts=sac.batch_size, lr=1e-4)  # fmt: skip
            kw = {"residual": replace(MISMATCH_RESIDUAL, observe_in_flight=True),
                  "reward": MISMATCH_REWARD,
                  "zero_is_candidate": True,
                  "episode": EpisodeCfg(plant=TRAINING_PLANTS, bank=MISMATCH_BANK)}  # fmt: skip
            overrides = {**kw, **overrides}
        stage = stage or ("bc" if design == "mismatch" else "sac")
        fine_tune = overrides.get("init_policy") is not None
        if (
            design == "mismatch"
            and (stage == "bc" or fine_tune)
            and "residual" not in overrides_given
        ):
            if student == "scale":
                overrides["residual"] = LEARNED_RESIDUAL
            else:
                overrides["residual"] = {"room": STUDENT_RESIDUAL, "gate": GATE_RESIDUAL,
                                         "gate-memory": GATE_MEMORY_RESIDUAL}[student]  # fmt: skip
                if "episode" not in overrides_given:
                    overrides["episode"] = EpisodeCfg(plant=ROOM_TRAINING_PLANTS,
                                                      bank=MISMATCH_BANK)  # fmt: skip
        if fine_tune:
            # From the student: the critic learns alone for 5,000 steps, then the actor
            # moves with a fixed small exploration (std e^-3 = 5 % of the bound) and no
            # entropy bonus, held near the student by the reward's trust-region term.
            sac = replace(sac, residual_start_log_std=-3.0, freeze_log_std=True,
                          actor_burn_in_steps=5_000, fixed_alpha=0.0)  # fmt: skip
        sup = replace(overrides.pop("supervised", SupervisedCfg()), seed=seed)
        return cls(preset=name, sac=sac, design=design, stage=stage, supervised=sup,
                   **overrides)  # fmt: skip

    @property
    def task(self) -> ResidualTask:
        return ResidualTask(self.residual, self.reward, self.estimator)

    @property
    def validation_bank(self) -> BankCfg:
        bank = self.episode.bank
        fewer = {k: min(n, 1) for k, n in bank.counts.items()}  # one of each other family
        return replace(bank, **{**fewer, "figure8": 2, "lissajous": 2},
                       seed=self.validation_bank_seed)  # fmt: skip


def validation_return(cfg: ResidualTrainCfg, policy: NumpyPolicy, env: TeleopEnv) -> float:
    """Mean return of deterministic episodes of ``policy`` on the validation bank."""
    seeds = range(cfg.validation_seed, cfg.validation_seed + cfg.validation_episodes)
    return mean_return(env, policy, seeds)


def train(cfg: ResidualTrainCfg, out: Path, resume: bool = False, progress: bool = True) -> dict:
    """One run of ``cfg.stage``: the supervised student (``bc``) or SAC (``sac``)."""
    if cfg.stage == "bc":
        if resume:
            raise ValueError("--resume: the supervised stage has no checkpoint (a run takes "
                             "minutes; start it again)")  # fmt: skip
        from drrl_core.training.supervised import train_student

        return train_student(cfg, out, progress=print if progress else (lambda _m: None))
    rd = run.RunDir(out, resume, checkpoint="checkpoint.zip")
    rd.write_json("train_config.json", asdict(cfg))
    t0 = time.perf_counter()
    bank = cfg.episode.bank_of(cfg.episode.bank)
    val_env = TeleopEnv(cfg.task, cfg.episode, cfg.episode.bank_of(cfg.validation_bank))
    if cfg.init_policy is not None:
        return _fine_tune(cfg, rd, bank, val_env, resume, progress, t0)
    # The nominal law alone (a zero residual) on the same validation rollouts: the bar a
    # learned residual has to clear.
    zero = zero_policy(cfg.residual.obs_dim, cfg.residual.act_dim)
    zero_return = validation_return(cfg, zero, val_env)

    def on_best(policy: NumpyPolicy, info: dict) -> None:
        meta = {"what": "DR-RL residual SAC actor (deterministic)", "preset": cfg.preset,
                "seed": cfg.sac.seed, "budget_steps": cfg.sac.total_steps,
                "estimator": cfg.estimator, "design": cfg.design,
                "residual": asdict(cfg.residual),
                "reward": asdict(cfg.reward), "zero_residual_validation_return": zero_return,
                **info}  # fmt: skip
        save_policy(policy, rd / "best_policy.pt", meta)

    summary = train_sac(
        lambda: TeleopEnv(cfg.task, cfg.episode, bank),
        cfg.sac,
        rd.path,
        lambda p: validation_return(cfg, p, val_env),
        on_best,
        resume=resume,
        progress=progress,
        baseline=(zero, zero_return) if cfg.zero_is_candidate else None,
        action_obs_columns=cfg.task.residual.action_obs_columns,
    )
    summary["total_wall_s"] = time.perf_counter() - t0
    summary["zero_residual_validation_return"] = zero_return
    rd.write_json("summary.json", summary)
    return summary


def _fine_tune(cfg: ResidualTrainCfg, rd: run.RunDir, bank, val_env: TeleopEnv, resume: bool,
               progress: bool, t0: float) -> dict:  # fmt: skip
    """SAC from a student (``cfg.init_policy``), selected by mean validation TCP error."""
    from drrl_core.controllers.residual import load_policy_file
    from drrl_core.training.supervised import _Teachers, validation_error_m

    try:
        student, rcfg = load_policy_file(Path(cfg.init_policy))
    except PolicyFileError as e:
        raise ValueError(f"--init: {e}") from None
    if rcfg != cfg.residual:
        raise ValueError(f"--init {cfg.init_policy}: its residual config differs from the run's "
                         f"({rcfg} against {cfg.residual})")  # fmt: skip
    task = replace(cfg.task, anchor=student)
    seeds = range(cfg.validation_seed, cfg.validation_seed + cfg.supervised.validation_episodes)
    teachers = _Teachers()

    def score(policy: NumpyPolicy) -> float:  # higher is better: minus the mean error in mm
        return -1e3 * validation_error_m(val_env, policy, seeds, teachers)

    student_score = score(student)

    def on_best(policy: NumpyPolicy, info: dict) -> None:
        meta = {"what": "DR-RL residual: SAC fine-tuned from the supervised student",
                "stage": "sac", "init_policy": cfg.init_policy, "seed": cfg.sac.seed,
                "budget_steps": cfg.sac.total_steps, "design": cfg.design,
                "estimator": cfg.estimator, "residual": asdict(cfg.residual),
                "reward": asdict(cfg.reward), "bc_lambda": task.bc_lambda,
                "validation": "minus the mean TCP error (mm) of the validation episodes",
                "student_validation_score": student_score, **info}  # fmt: skip
        save_policy(policy, rd / "best_policy.pt", meta)

    summary = train_sac(lambda: TeleopEnv(task, cfg.episode, bank), cfg.sac, rd.path, score,
                        on_best, resume=resume, progress=progress,
                        baseline=None if resume else (student, student_score),
                        init_policy=student,
                        action_obs_columns=task.residual.action_obs_columns)  # fmt: skip
    summary["total_wall_s"] = time.perf_counter() - t0
    summary["student_validation_score"] = student_score
    rd.write_json("summary.json", summary)
    return summary


def train_seed(cfg: ResidualTrainCfg, seed: int, out: Path) -> dict:
    """One seed of a sweep (:mod:`drrl_core.training.sweep`)."""
    cfg = replace(cfg, sac=replace(cfg.sac, seed=seed),
                  supervised=replace(cfg.supervised, seed=seed))  # fmt: skip
    return train(cfg, out, progress=False)


def _score(summary: dict) -> float:
    # Higher is better: a SAC run's validation return, a student's negated validation error.
    return summary["best_return"] if "best_return" in summary else -summary["best_error_m"]


TRAINER = Trainer("residual", train_seed, _score, higher_is_better=True,
                  needs_weights=("estimator.pt",))  # fmt: skip


def ship(out: Path, dest: Path = RESIDUAL_POLICY_FILE) -> list[Path]:
    """Copy the run's best policy (and its .json, with the run's summary and config, and the
    sweep's scores when it was one seed of a sweep) into the package's weights: as ``drrl``'s
    policy and as its stage's own (``drrl-bc``, ``drrl-sac``); a learned gate as
    ``drrl-gate``'s alone."""
    attach = {"run": "summary.json", "train_config": "train_config.json", "sweep": "sweep.json"}
    train_cfg = json.loads((Path(out) / "train_config.json").read_text())
    if train_cfg.get("residual", {}).get("action") == "gate":
        # A learned gate is drrl-gate's, not drrl's (drrl_core/controllers/learned_gate.py).
        return run.ship(out, {"best_policy.pt": dest.with_name(GATE_FILE)}, attach)
    stage = train_cfg.get("stage", "sac")
    stage_file = dest.with_name(BC_FILE if stage == "bc" else SAC_FILE)
    shipped = run.ship(out, {"best_policy.pt": dest}, attach)
    return shipped + run.ship(out, {"best_policy.pt": stage_file}, attach)

"""The residual's known-answer case: can SAC learn a correction whose answer is known?

A 1 kg payload at the tool centre point (``payload:1.0``) on the paper's design without a
cancel: the law of Eq. (3)-(4) on the agent's estimator, a residual bounded at 8 Nm on joints
1-4 and 2 Nm on 5-6, Sec. 3.2.1's observation plus the mean of the actions still in flight.
The answer is close to the payload's gravity torque J^T m g at the arm's configuration (the
inertial part is small at these speeds): a policy of the follower's joint positions alone.
Before SAC is trusted with plants whose answer is unknown, it must find this one.

How SAC is posed here, and why (each a :class:`~drrl_core.training.sac.SACCfg` or
:class:`~drrl_core.controllers.residual_cfg.ResidualCfg` option):

- one decision holds for 10 control steps (``decision_steps``): a torque shows in the error
  only after the 50 ms action delay, and a critic scoring one 4 ms action at a time sees its
  effect drown in the actions around it;
- gamma 0.95 over those decisions: a horizon of 0.8 s, twice the delay's round trip;
- each decision is stored with the state's reward of the decision 4 later
  (``reward_shift_steps``, :mod:`~drrl_core.training.shifted_buffer`): a torque acts after the
  50 ms action delay, and :func:`pulse_response` measures what it buys: nothing in its own
  decision and the next, the most 4-5 decisions on. Scored by its own decision's reward, the
  critic had to carry every bit of the action's effect back through its bootstrap (its
  gradient's cosine with the answer at the first probe, seeds 0-2: +0.87, +0.68 and +0.48
  with the shift, -0.26, -0.14 and +0.04 without);
- a divergence costs the reward's floor over the decisions' horizon, 20 decisions
  (:data:`DECISION_REWARD`), and the transitions the shift holds before it end there
  (:mod:`~drrl_core.training.shifted_buffer`): counted over 100 and bootstrapped from states
  that held it again, one seed's few divergences set the critic's targets (-2,100 a
  transition against a tracking decision's -22 at worst) and its actor followed the wrecked
  gradient to the wrong sign;
- the critic learns first with the actor still (``actor_burn_in_steps``), then the actor
  moves 100x slower than the critic (``actor_lr`` 3e-6 against 3e-4), around a zero start
  with a fixed exploration of std 0.2 of the bound (``residual_start_log_std``,
  ``freeze_log_std``) and no entropy bonus: an actor as fast as the critic follows the
  critic's early errors to a bound;
- the critic's first data come from that exploration (``warmup_from_policy``), not from
  SB3's uniform actions over the whole bound, and it starts with no opinion on any action
  (``critic_action_zero_init``: zero weights on the action and on the actions in flight).
  Measured with :func:`critic_alignment` (the cosine of the critic's action gradient with
  the answer) and :func:`pulse_gain` (the true slope, by finite differences: positive at
  every state tried): with the uniform warm-up the critic's gradient pointed away from the
  answer for thousands of updates (-0.2 on one seed at the end of the burn-in, whose actor
  then climbed the wrong way);
- observations normalised by their running statistics (``normalize_obs``), folded into the
  exported policy;
- the follower-side predictor does not replay the residual (``replay_residual=False``): a
  residual that cancels what the model lacks must not also move the model, or the law fights
  it (``references`` with ``replay_residual`` on measures it: docs/residual.md).

``drrl train-residual --known-answer payload`` trains one seed and scores it on held-out
validation episodes (seeds 500-503 of a bank of its own) against its references: the zero
correction, the exact J^T m g, the privileged teacher and the wrong sign. ``gap_closed``
is (zero - SAC) / (zero - exact) of the mean TCP error.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from drrl_core.controllers.residual_cfg import ResidualCfg
from drrl_core.controllers.teacher import MismatchTeacher
from drrl_core.plants import parse_plant
from drrl_core.policy_io import NumpyPolicy, save_policy
from drrl_core.threads import limit_threads
from drrl_core.training import run
from drrl_core.training.banks import BankCfg
from drrl_core.training.env import EpisodeCfg, TeleopEnv
from drrl_core.training.residual_task import ResidualTask
from drrl_core.training.reward import MISMATCH_REWARD, RewardCfg
from drrl_core.training.sac import SACCfg, train_sac
from drrl_core.training.supervised import DIVERGED_ERROR_M
from drrl_core.training.sweep import Trainer

CASES = {"payload": "payload:1.0"}
"""Each known-answer case and its plant."""
TARGET_GAP_CLOSED = 0.8
"""What the issue asks of SAC: 80 % of the gap between zero and the exact answer."""
DECISION_REWARD = replace(MISMATCH_REWARD, divergence_steps=20)
"""The mismatch reward with a divergence costing the floor over the decisions' horizon,
1 / (1 - 0.95) = 20 decisions (``MISMATCH_REWARD`` counts 100: its horizon in control steps at
gamma 0.99). At 100, a divergence's -2,000 set the scale of the critic's targets, where no
tracking decision's reward in the known answer's buffers was below -22."""


@dataclass(frozen=True)
class KnownAnswerCfg:
    """One known-answer SAC run."""

    case: str = "payload"
    residual: ResidualCfg = field(
        default_factory=lambda: ResidualCfg(
            bound_nm=(8.0, 8.0, 8.0, 8.0, 2.0, 2.0),
            observe_in_flight=True,
            replay_residual=False,
            decision_steps=10,
        )
    )
    reward: RewardCfg = DECISION_REWARD
    sac: SACCfg = field(
        default_factory=lambda: SACCfg(
            total_steps=200_000,  # decisions; the wall clock ends it first
            net_arch=(256, 256),
            lr=3e-4,
            actor_lr=3e-6,
            gamma=0.95,
            batch_size=256,
            buffer_size=200_000,
            learning_starts=256,
            residual_start_log_std=math.log(0.2),
            freeze_log_std=True,
            fixed_alpha=0.0,
            actor_burn_in_steps=3_000,
            warmup_from_policy=True,
            critic_action_zero_init=True,
            normalize_obs=True,
            reward_shift_steps=4,
            validate_every=3_000,
            checkpoint_every=3_000,
            max_wall_s=1200.0,
        )
    )
    estimator: str = "lstm"
    """The agent's estimator (``extrapolate``: the Kalman filter alone, for the test-sized
    run)."""
    episode_steps: int = 1500
    validation_episodes: int = 4
    probe_every: int = 500
    """Decisions between two readings of the critic's action gradient against the answer
    (:func:`critic_alignment`)."""
    validation_seed: int = 500
    validation_bank_seed: int = 2000
    train_bank_seed: int = BankCfg().seed

    def __post_init__(self) -> None:
        if self.train_bank_seed == self.validation_bank_seed:
            raise ValueError("the training and validation banks must use different seeds")
        if self.case not in CASES:
            raise ValueError(f"known-answer case must be one of {sorted(CASES)}: {self.case!r}")
        if self.validation_seed in (0, 1, 2):
            raise ValueError("validation must not use the evaluation seeds 0, 1, 2")

    @property
    def plant(self) -> str:
        return CASES[self.case]

    @property
    def task(self) -> ResidualTask:
        return ResidualTask(self.residual, self.reward, self.estimator)

    @property
    def validation_seeds(self) -> range:
        return range(self.validation_seed, self.validation_seed + self.validation_episodes)

    def validation_env(self) -> TeleopEnv:
        """The held-out episodes' environment (a bank of their own)."""
        return TeleopEnv(self.task, self.episode(self.validation_bank_seed))

    def episode(self, bank_seed: int) -> EpisodeCfg:
        bank = BankCfg(seed=bank_seed)
        return EpisodeCfg(episode_steps=self.episode_steps, plant=self.plant, bank=bank)


class ExactAnswer:
    """The reference corrections, read from the agent at its prepared step: ``exact``, the
    payload's static gravity torque J^T m g (the teacher at rest); ``teacher``, the whole
    privileged teacher; ``wrong-sign``, minus J^T m g. As actions: fractions of the bound."""

    def __init__(self, env: TeleopEnv, cfg: KnownAnswerCfg, kind: str):
        self.env, self.kind = env, kind
        self.bound = np.asarray(cfg.residual.bound_nm)
        self._teacher: MismatchTeacher | None = None
        self._plant = parse_plant(cfg.plant).draw()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        agent = self.env.agent
        if self._teacher is None or self._teacher.agent_dyn is not agent.dyn:
            self._teacher = MismatchTeacher(self._plant, agent.dyn)
        q, qd, qdd = agent.law_state()
        if self.kind == "teacher":
            tau = self._teacher.torque_nm(q, qd, qdd)
        else:
            z = np.zeros_like(q)
            tau = self._teacher.torque_nm(q, z, z) * (-1.0 if self.kind == "wrong-sign" else 1.0)
        return np.clip(tau[:6] / self.bound, -1.0, 1.0)


def validation_error_mm(env: TeleopEnv, policy, seeds) -> float:
    """Mean TCP error (mm) of deterministic episodes of ``policy``, one decision at a time;
    a diverged episode counts as 1 m."""
    scores = []
    for s in seeds:
        obs, _ = env.reset(seed=int(s))
        total, steps, done, diverged = 0.0, 0, False, False
        while not done:
            obs, _, term, trunc, info = env.step(policy(obs))
            total += info["decision_error_m"] * info["control_steps"]
            steps += info["control_steps"]
            done, diverged = term or trunc, term
        scores.append(DIVERGED_ERROR_M if diverged else total / max(steps, 1))
    return 1e3 * float(np.mean(scores))


REFERENCES = ("exact", "teacher", "wrong-sign")


def references(cfg: KnownAnswerCfg, env: TeleopEnv, seeds,
               kinds: tuple[str, ...] = REFERENCES) -> dict[str, float]:  # fmt: skip
    """The validation error (mm) of the zero correction and of the known answers ``kinds``."""
    act_dim = cfg.residual.act_dim
    out = {"zero": validation_error_mm(env, lambda o: np.zeros(act_dim), seeds)}
    for kind in kinds:
        out[kind] = validation_error_mm(env, ExactAnswer(env, cfg, kind), seeds)
    return out


def probe_states(cfg: KnownAnswerCfg, env: TeleopEnv, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The observations of one held-out episode under the zero correction, one a decision,
    and the exact answer J^T m g at each (fractions of the bound): where the critic's action
    gradient is compared with the answer (:func:`critic_alignment`)."""
    exact = ExactAnswer(env, cfg, "exact")
    obs, _ = env.reset(seed=int(seed))
    states, answers, done = [], [], False
    while not done:
        states.append(obs)
        answers.append(exact(obs))
        obs, _, term, trunc, _ = env.step(np.zeros(cfg.residual.act_dim))
        done = term or trunc
    return np.asarray(states, np.float32), np.asarray(answers, np.float32)


def critic_alignment(model, obs: np.ndarray, answers: np.ndarray) -> dict[str, float]:
    """How SAC's parts point at a known answer, over states ``obs`` (the critic's own,
    normalised, observations): ``critic_cos``, the mean cosine between the critic's action
    gradient dQ1/da at the actor's action and the answer (what the actor climbs: above 0,
    toward the answer); ``actor_cos``, the mean cosine between the actor's action and the
    answer (1: the answer's direction at every state); ``actor_ratio``, the mean of
    |a . u| / |u|^2, how far along the answer u the actor has gone (1: all the way)."""
    import torch

    o = torch.as_tensor(obs)
    u = torch.as_tensor(answers)
    with torch.no_grad():
        a = model.actor(o, deterministic=True)
    a = a.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(model.critic(o, a)[0].sum(), a)
    a = a.detach()

    def cos(x, y):
        return torch.nn.functional.cosine_similarity(x, y, dim=1, eps=1e-12)

    return {
        "critic_cos": round(float(cos(grad, u).mean()), 4),
        "actor_cos": round(float(cos(a, u).mean()), 4),
        "actor_ratio": round(float(((a * u).sum(1) / (u * u).sum(1).clamp_min(1e-12)).mean()), 4),
    }


def pulse_response(cfg: KnownAnswerCfg, env: TeleopEnv, seed: int, at: int, eps: float = 0.2,
                   horizon: int = 20) -> np.ndarray:  # fmt: skip
    """The state's reward of each decision after a one-decision pulse along the known answer
    u, by finite differences in the simulation itself: an episode (seed ``seed``) under the
    zero correction with +eps u and -eps u played at decision ``at``, the difference of the
    state's reward (the reward less its regulariser, ``info["own_reward"]``) at decisions
    ``at`` .. ``at + horizon``, over 2 eps. Element j is what the pulse bought j decisions
    later: 0 at j = 0 and 1 (a torque acts after the 50 ms action delay), its peak 4-5
    decisions on (docs/residual.md, "SAC on a known answer")."""
    rewards = []
    for sign in (1.0, -1.0):
        exact = ExactAnswer(env, cfg, "exact")
        obs, _ = env.reset(seed=int(seed))
        zero = np.zeros(cfg.residual.act_dim)
        got = []
        for k in range(at + horizon + 1):
            action = sign * eps * exact(obs) if k == at else zero
            obs, r, term, trunc, info = env.step(action)
            if k >= at:
                got.append(r - info["own_reward"])
            if term or trunc:
                break
        rewards.append(np.asarray(got))
    n = min(len(r) for r in rewards)
    return (rewards[0][:n] - rewards[1][:n]) / (2 * eps)


def pulse_gain(cfg: KnownAnswerCfg, env: TeleopEnv, seed: int, at: int, eps: float = 0.2,
               horizon: int = 20) -> float:  # fmt: skip
    """The true slope of the critic's target along the known answer u: the discounted sum
    of :func:`pulse_response` over ``horizon`` decisions (the regulariser of a +-eps pulse
    is the same both ways). What dQ/da . u of a critic of the zero policy should read there
    (positive: a pulse toward the answer pays)."""
    response = pulse_response(cfg, env, seed, at, eps, horizon)
    return float(np.sum(cfg.sac.gamma ** np.arange(len(response)) * response))


def replayed_answer_mm(cfg: KnownAnswerCfg) -> dict[str, float]:
    """The zero correction and the exact answer with the follower-side predictor replaying
    the residual (``replay_residual`` on): what the predictor's treatment costs."""
    replayed = replace(cfg, residual=replace(cfg.residual, replay_residual=True))
    return references(replayed, replayed.validation_env(), replayed.validation_seeds, ("exact",))


def gap_closed(error_mm: float, refs: dict[str, float]) -> float:
    """How much of the zero-to-exact gap an error closes (1: the exact answer's error)."""
    return (refs["zero"] - error_mm) / (refs["zero"] - refs["exact"])


def train(cfg: KnownAnswerCfg, out: Path, resume: bool = False, progress: bool = True) -> dict:
    """One seed: the references, then SAC; writes ``known_answer.json`` (the references,
    the learning curve on the validation episodes and the best policy's gap closed)."""
    limit_threads()  # (BLAS threads only spin on the loop's small matrices)
    rd = run.RunDir(out, resume, checkpoint="checkpoint.zip")
    rd.write_json("known_answer_config.json", asdict(cfg))
    t0 = time.perf_counter()
    val_env, seeds = cfg.validation_env(), cfg.validation_seeds
    refs = rd.read_json("references.json") if resume and (rd / "references.json").is_file() \
        else references(cfg, val_env, seeds)  # fmt: skip
    rd.write_json("references.json", refs)
    curve: list[dict] = rd.read_json("curve.json") if resume and (rd / "curve.json").is_file() \
        else []  # fmt: skip
    # (a resumed run's clock goes on from its curve's last point)
    t_train = time.perf_counter() - (curve[-1]["train_wall_s"] if curve else 0.0)

    def validate(policy: NumpyPolicy) -> float:
        err = validation_error_mm(val_env, policy, seeds)
        curve.append(
            {
                "train_wall_s": round(time.perf_counter() - t_train, 1),
                "error_mm": round(err, 3),
                "gap_closed": round(gap_closed(err, refs), 4),
            }
        )
        rd.write_json("curve.json", curve)
        return -err  # higher is better

    # The critic's action gradient against the known answer, every probe_every decisions
    # (what the actor will climb; docs/residual.md "SAC on a known answer").
    probe_obs, probe_answers = probe_states(cfg, val_env, cfg.validation_seed)
    probes: list[dict] = rd.read_json("probes.json") if resume and (rd / "probes.json").is_file() \
        else []  # fmt: skip

    def probe(model, normalise) -> None:
        point = critic_alignment(model, normalise(probe_obs), probe_answers)
        wall_s = round(time.perf_counter() - t_train, 1)
        probes.append({"step": int(model.num_timesteps), "train_wall_s": wall_s, **point})
        rd.write_json("probes.json", probes)

    def on_best(policy: NumpyPolicy, info: dict) -> None:
        meta = {"what": "known-answer SAC residual", "case": cfg.case, "seed": cfg.sac.seed,
                "residual": asdict(cfg.residual), "reward": asdict(cfg.reward),
                "estimator": cfg.estimator, **info}  # fmt: skip
        save_policy(policy, rd / "best_policy.pt", meta)

    episodes = cfg.episode(cfg.train_bank_seed)
    summary = train_sac(lambda: TeleopEnv(cfg.task, episodes), cfg.sac, rd.path, validate,
                        on_best, resume=resume, progress=progress, probe=probe,
                        probe_every=cfg.probe_every,
                        action_obs_columns=cfg.residual.action_obs_columns)  # fmt: skip
    best_mm = -summary["best_return"]
    result = {
        "case": cfg.case,
        "plant": cfg.plant,
        "seed": cfg.sac.seed,
        "references_mm": refs,
        "best_error_mm": best_mm,
        "best_gap_closed": gap_closed(best_mm, refs),
        "target_gap_closed": TARGET_GAP_CLOSED,
        "train_wall_s": round(time.perf_counter() - t_train, 1),
        "total_wall_s": round(time.perf_counter() - t0, 1),
        "curve": curve,
        "probes": probes,
        "steps": summary["steps"],
    }
    rd.write_json("known_answer.json", result)
    return result


def train_seed(cfg: KnownAnswerCfg, seed: int, out: Path) -> dict:
    """One seed of a sweep (:mod:`drrl_core.training.sweep`)."""
    return train(replace(cfg, sac=replace(cfg.sac, seed=seed)), out, progress=False)


TRAINER = Trainer("known-answer", train_seed, lambda s: s["best_gap_closed"],
                  higher_is_better=True, needs_weights=("estimator.pt",))  # fmt: skip

"""DR-RL's residual policy (Sec. 3.2): the nominal computed torque plus a learned, bounded
residual torque, tau_cmd = tau_nom + tau_rl (Eq. 5).

Observation (Sec. 3.2.1), all at the time the torque acts: the follower state the
follower-side predictor gives, the estimator's leader state, the tracking errors between the
two, and the follower history of the last ``history_steps`` control steps (the agent's own
earlier predictions). Scaled so every block is of order one
(:mod:`drrl_core.controllers.observation`).

Action: a residual in [-1, 1]^6 scaled by ``bound_nm`` on joints 1-6 (the authors' code
bounded it to about +-1 Nm; joint 7 turns the tool about its own axis and does not move the
TCP, so it gets none). The mismatch design (:data:`MISMATCH_RESIDUAL`) also observes what
the nominal model gets wrong (:mod:`drrl_core.controllers.innovation`) and adds a
hand-written cancel of it under the policy's correction. The shipped policy's design and
bounds are read from its ``.json``.

This module is what runs beside the follower; the reward and the gym spaces are training's
(:mod:`drrl_core.training.residual`).
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from drrl_core import panda
from drrl_core.controllers import weights
from drrl_core.controllers.innovation import InnovationTracker
from drrl_core.controllers.learned import lstm_estimator
from drrl_core.controllers.nominal import NominalAgent, NominalCfg
from drrl_core.controllers.observation import (
    AGE_SCALE_PER_STEP,
    D_HAT_SCALE_PER_NM,
    GAP_SCALE,
    INNOV_Q_SCALE,
    INNOV_QD_SCALE,
    QD_SCALE,
    observation,
    tracking_features,
)
from drrl_core.controllers.registry import AgentContext, register
from drrl_core.dynamics import ArmDynamics, DynamicsCfg
from drrl_core.estimators import KalmanExtrapolator
from drrl_core.estimators.base import Estimator
from drrl_core.policy_io import NumpyPolicy, PolicyFileError, load_policy

N = panda.NUM_JOINTS
ESTIMATORS = ("lstm", "extrapolate")

DRRL_WEIGHTS = ("estimator.pt", "residual_policy.pt")


@dataclass(frozen=True)
class ResidualCfg:
    """Observation and action of the residual policy."""

    bound_nm: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    """Residual torque bound on joints 1-6 (Nm); joint 7 gets none."""
    history_steps: int = 3
    """Follower history length N of Sec. 3.2.1 (control steps)."""
    observe_mismatch: bool = False
    """Also observe what the nominal model gets wrong: the follower-side predictor's
    innovation and its disturbance estimate (:mod:`drrl_core.controllers.innovation`), the
    sample's age, the estimator's re-anchor gap and the previous action. Off: Sec. 3.2.1's
    observation alone (the first shipped policy)."""
    replay_residual: bool = True
    """Let the follower-side predictor replay the residual as if the nominal model moved the
    arm with it. A residual that cancels an unmodelled torque must not be replayed."""
    law_friction: bool = False
    """Build on the law with the identified Coulomb friction fed forward (``drrl-nominal-ff``,
    the strongest hand-written law) instead of Eq. (3)'s."""
    d_hat_filter_steps: float = 10.0
    """Time constant (control periods) of the disturbance estimate's low-pass filter."""
    cancel_bound_nm: tuple[float, ...] | None = None
    """Add minus the disturbance estimate, within this bound on joints 1-6 (Nm), before the
    policy's correction: the policy then learns what that hand-written cancel misses, and a
    zero action is ``drrl-nominal-dob``. None: the policy's output alone."""

    def __post_init__(self) -> None:
        if len(self.bound_nm) != 6 or min(self.bound_nm) <= 0:
            raise ValueError(f"bound_nm needs 6 positive values, got {self.bound_nm}")
        lim = panda.TORQUE_LIMIT_NM[:6]
        if np.any(np.asarray(self.bound_nm) > lim):
            raise ValueError(f"bound_nm {self.bound_nm} exceeds the torque limits {lim}")
        if self.history_steps < 0:
            raise ValueError("history_steps must be >= 0")
        if self.cancel_bound_nm is not None:
            if not self.observe_mismatch:
                raise ValueError("cancel_bound_nm needs observe_mismatch (the estimate it cancels)")
            if len(self.cancel_bound_nm) != 6 or min(self.cancel_bound_nm) <= 0:
                raise ValueError(f"cancel_bound_nm needs 6 positive values: {self.cancel_bound_nm}")
            total = np.asarray(self.cancel_bound_nm) + np.asarray(self.bound_nm)
            if np.any(total > lim):
                raise ValueError(
                    f"cancel_bound_nm + bound_nm {tuple(total)} exceed the limits {lim}"
                )

    @property
    def obs_dim(self) -> int:
        mismatch = 4 * N + 1 + self.act_dim if self.observe_mismatch else 0
        return 6 * N + 2 * N * self.history_steps + mismatch

    @property
    def act_dim(self) -> int:
        return len(self.bound_nm)

    def residual_nm(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        out = np.zeros(N)
        out[: self.act_dim] = a * np.asarray(self.bound_nm)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> ResidualCfg:
        """The fields of this config in ``d`` (a policy file's ``residual`` block, which may
        also hold the reward's weights it was trained with)."""
        names = {f.name for f in fields(cls)}
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
        # (tuples, not lists: a frozen config compares and hashes by value)
        return cls(**kw)


MISMATCH_RESIDUAL = ResidualCfg(
    # The learned correction: friction (0.15-0.36 Nm identified on joints 1-6, x2.5 at most
    # in training) and the inertia the cancel's 100 ms old estimate misses.
    bound_nm=(4.0, 4.0, 3.0, 3.0, 1.0, 1.0),
    observe_mismatch=True,
    replay_residual=False,
    law_friction=True,
    # A 1 kg payload needs about 5 Nm on joint 2 against gravity, 20 % more link mass about
    # 8 Nm; joints 5-6 carry the wrist (limit 12 Nm).
    cancel_bound_nm=(12.0, 12.0, 8.0, 8.0, 2.0, 2.0),
)
"""The residual of the mismatch design (``drrl train-residual --design mismatch``)."""


class ResidualAgent(NominalAgent):
    """A nominal agent whose command adds the residual of ``policy`` (None while training:
    the environment supplies the action)."""

    def __init__(
        self,
        name: str,
        estimator: Estimator,
        cfg: NominalCfg,
        dyn: ArmDynamics,
        rcfg: ResidualCfg = ResidualCfg(),
        policy: NumpyPolicy | None = None,
    ):
        super().__init__(name, estimator, cfg, dyn)
        self.rcfg = rcfg
        self.policy = policy
        self.replay_residual = rcfg.replay_residual
        bound = np.asarray(rcfg.bound_nm) + np.asarray(rcfg.cancel_bound_nm or 0.0)
        self._bound_nm = np.append(bound, 0.0)  # per joint; joint 7 gets none
        self.innovation = (
            InnovationTracker(dyn, self.horizon_steps, dyn.cfg.timestep_s, rcfg.d_hat_filter_steps)
            if rcfg.observe_mismatch
            else None
        )

    def reset(self, q0: np.ndarray) -> np.ndarray:
        tau0 = super().reset(q0)
        h = self.rcfg.history_steps
        self._hist_q = np.tile(np.asarray(q0, float), (h, 1))
        self._hist_qd = np.zeros((h, N))
        self.last_residual_nm = np.zeros(N)
        self.last_learned_nm = np.zeros(N)  # the policy's part (what the reward regularises)
        self._last_action = np.zeros(self.rcfg.act_dim)
        # The residuals in flight, as the predictor's window holds the torques.
        self._sent_residual = deque([np.zeros(N)] * self.horizon_steps,
                                    maxlen=max(self.horizon_steps, 1))  # fmt: skip
        if self.innovation is not None:
            self.innovation.reset(q0)
        return tau0

    def prepare(self, obs) -> None:
        super().prepare(obs)
        if self.innovation is not None:
            tr, info = self.innovation, self.info
            tr.observe(obs.follower_q, obs.follower_qd)
            unreplayed = (
                np.zeros(N) if self.replay_residual else np.mean(self._sent_residual, axis=0)
            )
            tr.predicted(info.follower_q, info.follower_qd, unreplayed)
            self._age_steps = obs.sample.age_steps

    def policy_observation(self) -> np.ndarray:
        hist = [self._hist_q.ravel(), QD_SCALE * self._hist_qd.ravel()]
        parts = tracking_features(self.info) + hist
        if self.innovation is not None:
            tr = self.innovation
            gap = getattr(self.estimator, "reanchor_gap_q", None)
            parts += [
                INNOV_Q_SCALE * tr.innovation_q,
                INNOV_QD_SCALE * tr.innovation_qd,
                D_HAT_SCALE_PER_NM * tr.d_hat_nm,
                [AGE_SCALE_PER_STEP * self._age_steps],
                np.zeros(N) if gap is None else GAP_SCALE * gap,
                self._last_action,
            ]
        return observation(parts)

    def command_from_action(self, action: np.ndarray) -> np.ndarray:
        info = self.info
        learned = self.rcfg.residual_nm(action)
        res = learned
        if self.rcfg.cancel_bound_nm is not None:
            cb = np.asarray(self.rcfg.cancel_bound_nm)
            res = learned.copy()
            res[:6] += np.clip(-self.innovation.d_hat_nm[:6], -cb, cb)
        if not np.all(np.isfinite(res)):
            # A non-finite policy output or estimate: the nominal torque alone.
            learned = res = np.zeros(N)
            action = np.zeros(self.rcfg.act_dim)
        tau = self.command(residual=res)
        info.torque_nm["bound"] = self._bound_nm
        self.last_residual_nm = res
        self.last_learned_nm = learned
        self._sent_residual.append(res)
        self._last_action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        if self.rcfg.history_steps:
            # Shift the follower history: the newest (this step's prediction) first.
            self._hist_q = np.roll(self._hist_q, 1, axis=0)
            self._hist_qd = np.roll(self._hist_qd, 1, axis=0)
            self._hist_q[0], self._hist_qd[0] = info.follower_q, info.follower_qd
        return tau

    def act(self, obs) -> np.ndarray:
        self.prepare(obs)
        if self.policy is None:
            return self.command_from_action(np.zeros(self.rcfg.act_dim))
        return self.command_from_action(self.policy(self.policy_observation()))


def make_estimator(kind: str, ctx: AgentContext) -> Estimator:
    """The estimator the residual is trained and deployed with: the shipped LSTM (DR-RL) or,
    for quick smoke runs, the Kalman ``extrapolate``."""
    if kind == "extrapolate":
        return KalmanExtrapolator(period_s=ctx.period_s)
    if kind != "lstm":
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {kind!r}")
    return lstm_estimator(ctx, "lstm")


def agent_dynamics(ctx: AgentContext, rcfg: ResidualCfg) -> ArmDynamics:
    """The agent's nominal model, with the friction feed-forward when ``rcfg`` asks for it."""
    return ArmDynamics(DynamicsCfg(law_friction=True)) if rcfg.law_friction else ctx.dyn()


def _load_policy(path: Path) -> tuple[NumpyPolicy, ResidualCfg]:
    meta_path = path.with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        rcfg = ResidualCfg.from_dict(dict(meta.get("residual", {})))
    except (ValueError, TypeError) as e:
        raise PolicyFileError(f"policy config {meta_path} is unusable: {e}") from None
    return load_policy(path, rcfg.obs_dim, rcfg.act_dim)[0], rcfg


def shipped_policy(path: Path | None = None) -> tuple[NumpyPolicy, ResidualCfg]:
    """The shipped residual policy (or ``path``) and the config it was trained with, loaded
    once per process; the file's sizes are checked against that config."""
    path = Path(path or weights.shipped("residual_policy.pt")).resolve()
    return weights.cached("residual", path, lambda: _load_policy(path))


@register("drrl", "DR-RL: the LSTM estimator, the nominal law with the follower-side "
          "predictor, and the learned SAC residual torque (Eq. 5)",
          weights=DRRL_WEIGHTS)  # fmt: skip
def _drrl(ctx: AgentContext) -> ResidualAgent:
    policy, rcfg = shipped_policy()
    est = make_estimator("lstm", ctx)
    return ResidualAgent("drrl", est, ctx.nominal, agent_dynamics(ctx, rcfg), rcfg, policy)


@register("drrl-nominal-dob", "drrl-nominal-ff plus minus the follower-side predictor's "
          "disturbance estimate as the residual (hand-written: drrl's cancel with a zero "
          "policy)", weights=("estimator.pt",))  # fmt: skip
def _drrl_nominal_dob(ctx: AgentContext) -> ResidualAgent:
    rcfg = MISMATCH_RESIDUAL
    est = make_estimator("lstm", ctx)
    return ResidualAgent("drrl-nominal-dob", est, ctx.nominal, agent_dynamics(ctx, rcfg), rcfg)

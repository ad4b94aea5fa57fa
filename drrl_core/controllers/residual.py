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
hand-written cancel of it under the policy's correction
(:mod:`drrl_core.controllers.adaptive_cancel`; its configuration:
:mod:`drrl_core.controllers.residual_cfg`). The shipped policy's design and bounds are read
from its ``.json``. This module is the learned part: the agent that adds the policy's
torque, the policy files, and the learned controllers.

This module is what runs beside the follower; the reward and the gym spaces are training's
(:mod:`drrl_core.training.residual`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from drrl_core.controllers import weights
from drrl_core.controllers.adaptive_cancel import AdaptiveCancel
from drrl_core.controllers.innovation import InnovationTracker
from drrl_core.controllers.lag_replay import LaggedReplay
from drrl_core.controllers.learned import agent_estimator
from drrl_core.controllers.mismatch_basis import MismatchBasis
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
from drrl_core.controllers.prediction_gate import PredictionGate
from drrl_core.controllers.registry import AgentContext, register
from drrl_core.controllers.residual_cfg import (  # noqa: F401 (the residual's names, one import)
    ACTIONS,
    BASIS_CANCELS,
    BASIS_SCALE_PER_NM,
    CANCELS,
    ESTIMATORS,
    GATE_MEMORY_RESIDUAL,
    GATE_OBSERVATIONS,
    GATE_RESIDUAL,
    LEARNED_RESIDUAL,
    MISMATCH_RESIDUAL,
    PLANT_ACTION_SPAN,
    PLANT_ACTIONS,
    PLANT_SCALE_SPAN,
    STUDENT_RESIDUAL,
    N,
    ResidualCfg,
)
from drrl_core.dynamics import ArmDynamics, DynamicsCfg
from drrl_core.estimators import KalmanExtrapolator
from drrl_core.estimators.base import Estimator
from drrl_core.policy_io import NumpyPolicy, PolicyFileError, load_policy

DRRL_WEIGHTS = ("estimator.pt", "residual_policy.pt")
BC_FILE, SAC_FILE = "residual_bc.pt", "residual_sac.pt"
"""Each stage's own shipped policy (``drrl`` runs the one that won validation)."""
BC_SIZE_FILE = "residual_bc_size.pt"
"""An earlier supervised student, whose action was the friction's size (``plant``)."""
BC_SCALE_FILE = "residual_bc_scale.pt"
"""The previous shipped student: a multiple of the cancel's friction reading, on the cancel
of one friction column read on all seven joints."""
PAPER_FILE = "residual_paper.pt"
"""``drrl-paper``'s policy (:mod:`drrl_core.training.paper_row`)."""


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
        self._constant_action = (
            policy.constant_action() if isinstance(policy, NumpyPolicy) else None
        )
        self.anchor: NumpyPolicy | None = None
        """Training only: a policy whose action this step's is compared with
        (``anchor_gap``, the SAC fine-tuning's trust region)."""
        self.anchor_gap = 0.0
        self.replay_residual = rcfg.replay_residual
        bound = np.asarray(rcfg.bound_nm) + np.asarray(rcfg.cancel_bound_nm or 0.0)
        self._bound_nm = np.append(bound, 0.0)  # per joint; joint 7 gets none
        self._learned_bound_nm = np.append(np.asarray(rcfg.bound_nm), 0.0)
        self.innovation = (
            InnovationTracker(dyn, self.horizon_steps, dyn.cfg.timestep_s, rcfg.d_hat_filter_steps)
            if rcfg.observe_mismatch
            else None
        )
        uses_basis = rcfg.observe_basis or rcfg.cancel in BASIS_CANCELS
        self.adaptive = None
        if uses_basis:
            basis = MismatchBasis(dyn, self.horizon_steps, rcfg.d_hat_filter_steps,
                                  rcfg.viscous_basis)  # fmt: skip
            ridge = None if rcfg.viscous_prior else AdaptiveCancel.RIDGE
            self.adaptive = AdaptiveCancel(basis, dyn.cfg.timestep_s, rcfg.cancel_joints, ridge)
        gated = (rcfg.cancel == "gated" or rcfg.action == "gate"
                 or rcfg.observation in GATE_OBSERVATIONS)  # fmt: skip
        self.gate = PredictionGate(self.horizon_steps) if gated else None
        self.lag_replay = None
        if (self.adaptive is not None and rcfg.replay_lag and cfg.follower_predictor
                and self.horizon_steps >= 1):  # fmt: skip
            self.lag_replay = LaggedReplay(self.horizon_steps, dyn.cfg.timestep_s)

    def reset(self, q0: np.ndarray) -> np.ndarray:
        tau0 = super().reset(q0)
        h = self.rcfg.history_steps
        self._hist_q = np.tile(np.asarray(q0, float), (h, 1))
        self._hist_qd = np.zeros((h, N))
        self.last_residual_nm = np.zeros(N)
        self.last_learned_nm = np.zeros(N)  # the policy's part (what the reward regularises)
        self._last_action = np.zeros(self.rcfg.act_dim)
        self._action_f = np.zeros(self.rcfg.act_dim)
        tc = self.rcfg.action_filter_steps
        self._action_decay = 1.0 - math.exp(-1.0 / tc) if tc > 0 else 1.0
        # The policy's actions in the action delay line and the residuals in the predictor's
        # window, a row a step, the newest last (arrays shifted in place: a deque's mean
        # copies it into one every step).
        self._held, self._held_for = np.zeros(self.rcfg.act_dim), 0
        self._in_flight = np.zeros((max(self.cfg.action_delay_steps, 1), self.rcfg.act_dim))
        self._sent_residual = np.zeros((max(self.horizon_steps, 1), N))
        self._law_torque_nm = None
        if self.innovation is not None:
            self.innovation.reset(q0)
        if self.adaptive is not None:
            self.adaptive.reset(len(q0))
        if self.gate is not None:
            self.gate.reset(len(q0))
        if self.lag_replay is not None:
            self.lag_replay.reset(tau0)
        self._uncancelled_nm = np.asarray(tau0, dtype=np.float64)
        return tau0

    def predict_follower(self, obs) -> tuple[np.ndarray, np.ndarray]:
        """The follower state at the step the new torque acts, over the torques the
        actuators apply under the lag the adaptive cancel reads (``replay_lag``)."""
        if self.lag_replay is None:
            return super().predict_follower(obs)
        return self.dyn.rollout(obs.follower_q, obs.follower_qd, self.lag_replay.torques_nm)

    def prepare(self, obs) -> None:
        self._law_torque_nm = None
        super().prepare(obs)
        if self.innovation is not None:
            tr, info = self.innovation, self.info
            tr.observe(obs.follower_q, obs.follower_qd)
            unreplayed = (
                np.zeros(N) if self.replay_residual else np.mean(self._sent_residual, axis=0)
            )
            tr.predicted(info.follower_q, info.follower_qd, unreplayed)
            self._age_steps = obs.sample.age_steps
            if self.adaptive is not None:
                # (the lag the predictor replayed over d_hat's window: the last reading)
                replayed = self.adaptive.lag if self.lag_replay is not None else 0.0
                self.adaptive.update(self.law_state(), tr.d_hat_nm, self._uncancelled_nm,
                                     replayed)  # fmt: skip
                self._law_torque_nm = self.adaptive.basis.base_nm
                if self.gate is not None:
                    a = self.adaptive
                    self.gate.update(-tr.d_hat_nm, a.basis.filtered, a.theta)
                    if self.rcfg.observation == "gate-memory":
                        self.gate.remember(self.gate_step_nm())

    def nominal_torque(self, lq, lqd, lqdd, fq, fqd, kp=None, kd=None) -> np.ndarray:
        # The basis computed Eq. (3) at the law's state (law_state is command's own clip and
        # Eq. 4): one inverse dynamics a step fewer.
        if self._law_torque_nm is not None and kp is None and kd is None:
            return self._law_torque_nm
        return super().nominal_torque(lq, lqd, lqdd, fq, fqd, kp, kd)

    def policy_observation(self) -> np.ndarray:
        if self.rcfg.observation in GATE_OBSERVATIONS:
            memory = self.gate.step_memory_nm[:6] if self.rcfg.observation == "gate-memory" else []
            return observation([self.gate.weight[:6],
                                D_HAT_SCALE_PER_NM * self.gate_step_nm(),
                                D_HAT_SCALE_PER_NM * self.innovation.d_hat_nm[:6],
                                D_HAT_SCALE_PER_NM * np.asarray(memory)])  # fmt: skip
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
        if self.rcfg.observe_in_flight:
            parts.append(np.mean(self._in_flight, axis=0))
        if self.rcfg.observe_basis:
            b = self.adaptive.basis
            parts += [
                BASIS_SCALE_PER_NM * b.now[:, :6].ravel(),
                BASIS_SCALE_PER_NM * b.filtered[:, :6].ravel(),
                self.adaptive.theta,
            ]
        if self.rcfg.observe_cancel:
            parts.append(D_HAT_SCALE_PER_NM * self.cancel_nm()[:6])
        return observation(parts)

    def cancel_nm(self) -> np.ndarray:
        """The hand-written cancel of the prepared step: minus the disturbance estimate,
        within ``cancel_bound_nm`` on joints 1-6 (zeros without a cancel)."""
        out = np.zeros(N)
        if self.rcfg.cancel_bound_nm is not None:
            cb = np.asarray(self.rcfg.cancel_bound_nm)
            if self.rcfg.cancel == "adaptive":
                want = self.adaptive.torque_nm()
            elif self.rcfg.cancel == "gated":
                want = self._gated_nm()
            else:
                want = -self.innovation.d_hat_nm
            out[:6] = np.clip(want[:6], -cb, cb)
        return out

    def _gated_nm(self) -> np.ndarray:
        """-d_hat plus the reading's predicted change of it by the gate's weight, per joint."""
        a = self.adaptive
        change = a.torque_nm() - a.basis.filtered.T @ a.theta  # (Y_now - Y_filt) theta
        return -self.innovation.d_hat_nm + self.gate.weight * change

    def gate_step_nm(self) -> np.ndarray:
        """The gated cancel minus the adaptive one, each within the bound (joints 1-6)."""
        cb = np.asarray(self.rcfg.cancel_bound_nm)
        gated = np.clip(self._gated_nm()[:6], -cb, cb)
        return gated - np.clip(self.adaptive.torque_nm()[:6], -cb, cb)

    def command_from_action(self, action: np.ndarray) -> np.ndarray:
        info = self.info
        if self.anchor is not None:
            gap = np.clip(action, -1.0, 1.0) - self.anchor(self.policy_observation())
            self.anchor_gap = float(np.mean(gap * gap))
        basis = self.adaptive.basis.now if self.adaptive is not None else None
        theta = self.adaptive.theta if self.adaptive is not None else None
        if self.rcfg.action_filter_steps > 0:
            a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
            if np.all(np.isfinite(a)):  # (a non-finite action must not stick in the filter)
                self._action_f += self._action_decay * (a - self._action_f)
                action = self._action_f.copy()
        step = self.gate_step_nm() if self.rcfg.action == "gate" else None
        learned = self.rcfg.residual_nm(action, basis, theta, step)
        res = learned + self.cancel_nm()
        if not np.all(np.isfinite(res)):
            # A non-finite policy output or estimate: the nominal torque alone.
            learned = res = np.zeros(N)
            action = np.zeros(self.rcfg.act_dim)
        tau = self.command(residual=res)
        if self.lag_replay is not None:
            self.lag_replay.push(self._sent[-1], self.adaptive.lag_s)
        self._uncancelled_nm = tau - (res - learned)
        info.torque_nm["bound"] = self._bound_nm
        # The residual's two parts apart (the playground's torque bars and charts).
        info.torque_nm["learned"] = learned
        info.torque_nm["cancel"] = res - learned
        info.torque_nm["learned_bound"] = self._learned_bound_nm
        self.last_residual_nm = res
        self.last_learned_nm = learned
        _shift_in(self._sent_residual, res)
        self._last_action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        _shift_in(self._in_flight, self._last_action)
        if self.rcfg.history_steps:
            # Shift the follower history: the newest (this step's prediction) first.
            self._hist_q[1:] = self._hist_q[:-1]  # (numpy copies overlapping slices safely)
            self._hist_qd[1:] = self._hist_qd[:-1]
            self._hist_q[0], self._hist_qd[0] = info.follower_q, info.follower_qd
        return tau

    def act(self, obs) -> np.ndarray:
        self.prepare(obs)
        if self.policy is None:
            return self.command_from_action(np.zeros(self.rcfg.act_dim))
        if self._constant_action is not None:
            # (a policy that reads nothing: its observation need not be built)
            return self.command_from_action(self._constant_action.copy())
        if self._held_for > 0:  # (within a decision: the policy's last action holds)
            self._held_for -= 1
            return self.command_from_action(self._held.copy())
        self._held = np.asarray(self.policy(self.policy_observation()), dtype=np.float64)
        self._held_for = self.rcfg.decision_steps - 1
        return self.command_from_action(self._held.copy())


def _shift_in(rows: np.ndarray, new: np.ndarray) -> None:
    """Drop the oldest row (the first), append ``new`` last."""
    rows[:-1] = rows[1:]  # (numpy copies overlapping slices safely)
    rows[-1] = new


def make_estimator(kind: str, ctx: AgentContext) -> Estimator:
    """The estimator the residual is trained and deployed with: ``lstm``, the agent's (the
    shipped LSTM fused with the Kalman filter, :func:`learned.agent_estimator`) or, for quick
    smoke runs, the Kalman ``extrapolate`` alone."""
    if kind == "extrapolate":
        return KalmanExtrapolator(period_s=ctx.period_s)
    if kind != "lstm":
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {kind!r}")
    return agent_estimator(ctx, "lstm")


def agent_dynamics(ctx: AgentContext, rcfg: ResidualCfg) -> ArmDynamics:
    """The agent's nominal model, with the friction feed-forward when ``rcfg`` asks for it."""
    return ArmDynamics(DynamicsCfg(law_friction=True)) if rcfg.law_friction else ctx.dyn()


def load_policy_file(path: Path) -> tuple[NumpyPolicy, ResidualCfg]:
    """A residual policy file and the config its ``.json`` names (not cached)."""
    return _load_policy(Path(path))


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


def policy_agent(name: str, file: str, ctx: AgentContext) -> ResidualAgent:
    policy, rcfg = shipped_policy(weights.shipped(file))
    est = make_estimator("lstm", ctx)
    return ResidualAgent(name, est, ctx.nominal, agent_dynamics(ctx, rcfg), rcfg, policy)

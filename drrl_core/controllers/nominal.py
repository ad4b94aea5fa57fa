"""The nominal computed-torque agent of the paper's Eq. (3)-(4), with any estimator and the
follower-side predictor.

The agent sees the follower ``obs_delay_steps`` late, and its torque acts ``action_delay_steps``
later: a 26-step (104 ms) local loop at 50 ms + 50 ms. The follower-side predictor closes that
gap the way a Smith predictor does: it rolls the agent's nominal model forward from the delayed
observation over the torques already sent but not yet felt by the follower, to the step at which
the new torque acts. Without it, gravity and Coriolis terms evaluated on a 104 ms old state
destabilise the arm (docs/benchmark.md, "Reference figures from an independent implementation").
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from drrl_core import panda
from drrl_core.controllers.base import AgentInfo, AgentObservation
from drrl_core.dynamics import ArmDynamics
from drrl_core.estimators.base import Estimator, EstimatorInput


@dataclass(frozen=True)
class NominalCfg:
    """Gains and timing of the computed-torque law."""

    natural_freq_rad_s: float = 30.0
    """Closed-loop natural frequency w of every joint: Kp = w^2, Kd = 2 w (critical damping).
    30 rad/s is the value the independent check of docs/benchmark.md used with the predictor on."""
    obs_delay_steps: int = 13
    """Age of the follower observation (control periods): 50 ms rounded up."""
    action_delay_steps: int = 13
    """Control periods before the torque acts on the follower: 50 ms rounded up."""
    follower_predictor: bool = True
    """Roll the nominal model forward over the in-flight torques (``model``) or use the
    delayed observation as it is (``none``)."""
    lead_steps: int | None = None
    """Target time of the leader estimate, past now; None means the action delay (the time
    the torque acts)."""
    acceleration_feedforward: bool = True
    """Feed the estimate's acceleration forward (Eq. 4's first term)."""

    def __post_init__(self) -> None:
        if not self.natural_freq_rad_s > 0:
            raise ValueError(f"natural_freq_rad_s must be > 0, got {self.natural_freq_rad_s}")
        if self.obs_delay_steps < 0 or self.action_delay_steps < 0:
            raise ValueError("delays must be >= 0 steps")

    @property
    def kp(self) -> float:
        return self.natural_freq_rad_s**2

    @property
    def kd(self) -> float:
        return 2.0 * self.natural_freq_rad_s


class NominalAgent:
    """tau = M(q_f) qdd_ref + C(q_f, qd_f) qd_f + D qd_f + g(q_f) (Eq. 3), with
    qdd_ref = qdd_l + Kd (qd_l - qd_f) + Kp (q_l - q_f) (Eq. 4) on the estimated leader."""

    replay_residual = True
    """Whether the follower-side predictor replays the residual part of the sent torques."""

    def __init__(self, name: str, estimator: Estimator, cfg: NominalCfg, dyn: ArmDynamics):
        self.name = name
        self.estimator = estimator
        self.cfg = cfg
        self.dyn = dyn
        self._info = AgentInfo()
        self.lead_steps = cfg.action_delay_steps if cfg.lead_steps is None else cfg.lead_steps

    @property
    def info(self) -> AgentInfo:
        return self._info

    @property
    def horizon_steps(self) -> int:
        """Steps from the observed follower state to the step the new torque acts."""
        return self.cfg.obs_delay_steps + self.cfg.action_delay_steps

    def reset(self, q0: np.ndarray) -> np.ndarray:
        q0 = np.asarray(q0, float)
        self.estimator.reset(q0)
        tau0 = self.dyn.gravity(q0)
        # The torques sent in the last obs + action delay steps: the predictor replays them.
        self._sent = deque([tau0] * self.horizon_steps, maxlen=max(self.horizon_steps, 1))
        self._prev_tau = tau0
        return tau0

    def predict_follower(self, obs: AgentObservation) -> tuple[np.ndarray, np.ndarray]:
        """The follower state at the step the new torque acts."""
        if not self.cfg.follower_predictor or self.horizon_steps == 0:
            return obs.follower_q, obs.follower_qd
        return self.dyn.rollout(obs.follower_q, obs.follower_qd, np.asarray(self._sent))

    def reference_acceleration(self, lq, lqd, lqdd, fq, fqd, kp=None, kd=None) -> np.ndarray:
        """Eq. (4); ``kp``/``kd`` (scalars or per joint) override the configured gains."""
        c = self.cfg
        kp = c.kp if kp is None else kp
        kd = c.kd if kd is None else kd
        qdd_ref = kp * (lq - fq) + kd * (lqd - fqd)
        if c.acceleration_feedforward:
            qdd_ref = qdd_ref + lqdd
        return qdd_ref

    def nominal_torque(self, lq, lqd, lqdd, fq, fqd, kp=None, kd=None) -> np.ndarray:
        """Eq. (3)-(4)."""
        qdd_ref = self.reference_acceleration(lq, lqd, lqdd, fq, fqd, kp, kd)
        return self.dyn.computed_torque(fq, fqd, qdd_ref)

    def law_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The prepared step's (q_f, qd_f, qdd_ref): the state and acceleration the law asks
        of the follower when its torque acts (the leader target clipped to the joint range,
        as :meth:`command` clips it)."""
        info = self._info
        est = info.leader
        lq = np.clip(est.q, panda.JOINT_RANGE_RAD[:, 0], panda.JOINT_RANGE_RAD[:, 1])
        fq, fqd = info.follower_q, info.follower_qd
        return fq, fqd, self.reference_acceleration(lq, est.qd, est.qdd, fq, fqd)

    def prepare(self, obs: AgentObservation) -> None:
        """The agent's view of this step: the leader estimate for the time the torque acts
        and the follower state predicted for then (``info`` holds both)."""
        t0 = time.perf_counter()
        est = self.estimator.estimate(
            EstimatorInput(obs.step, obs.sample, self.lead_steps, obs.truth)
        )
        t1 = time.perf_counter()
        fq, fqd = self.predict_follower(obs)
        self._obs = obs
        self._info = AgentInfo(
            leader=est,
            target_step=obs.step + self.lead_steps,
            follower_q=fq,
            follower_qd=fqd,
            timing_s={"estimator": t1 - t0},
        )
        self._t_prepared = time.perf_counter()
        self._t_predict = self._t_prepared - t1

    def command(self, kp=None, kd=None, residual: np.ndarray | None = None) -> np.ndarray:
        """The torque of this step from the prepared view: Eq. (3)-(4), plus a learned
        residual (Eq. 5) when given, clipped to the torque limits."""
        info = self._info
        est = info.leader
        # A safety layer for every estimator: never pull the follower past its joint range
        # (an extrapolation during an outage can point there).
        lq = np.clip(est.q, panda.JOINT_RANGE_RAD[:, 0], panda.JOINT_RANGE_RAD[:, 1])
        fq, fqd = info.follower_q, info.follower_qd
        tau = self.nominal_torque(lq, est.qd, est.qdd, fq, fqd, kp, kd)
        if np.any(np.abs(tau) > panda.TORQUE_LIMIT_NM):
            tau = self._scale_to_limits(tau, fq, fqd)
        nominal = tau
        if residual is not None:
            tau = tau + residual
        tau = np.clip(tau, -panda.TORQUE_LIMIT_NM, panda.TORQUE_LIMIT_NM)
        if not np.all(np.isfinite(tau)):
            # A non-finite command must never reach the arm: hold the last one.
            tau = self._prev_tau
        # A residual that cancels an unmodelled torque does not move the arm: replayed, the
        # predictor would see it do so (ResidualCfg.replay_residual).
        replay = tau if residual is None or self.replay_residual else tau - residual
        self._sent.append(replay)
        self._prev_tau = tau
        res = np.zeros_like(tau) if residual is None else residual
        info.torque_nm = {"nominal": nominal, "residual": res, "total": tau}
        if kp is not None or kd is not None:
            shape = tau.shape
            kp = np.broadcast_to(self.cfg.kp if kp is None else kp, shape)
            info.gains = {"kp": kp, "kd": np.broadcast_to(self.cfg.kd if kd is None else kd, shape)}
        # The predictor and the law (and any policy run between them) count as "controller".
        info.timing_s["controller"] = self._t_predict + (time.perf_counter() - self._t_prepared)
        return tau

    def _scale_to_limits(self, tau: np.ndarray, fq: np.ndarray, fqd: np.ndarray) -> np.ndarray:
        """Shrink the law's commanded acceleration, all joints by one factor, until its torque
        fits the limits. Clipping each joint's torque instead turns M(q) qdd_ref into an
        acceleration of another direction: on a coupled arm, a large error (a fast jump, an
        estimate that overshoots) then flings the follower against its stops."""
        h = self.dyn.computed_torque(fq, fqd, np.zeros_like(fq))  # C qd + D qd + g
        a = tau - h  # M qdd_ref (Eq. 3 is linear in qdd_ref)
        lim = panda.TORQUE_LIMIT_NM
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(a > 0, (lim - h) / a, np.where(a < 0, (-lim - h) / a, np.inf))
        s = float(np.clip(np.min(room), 0.0, 1.0))
        return h + s * a

    def act(self, obs: AgentObservation) -> np.ndarray:
        self.prepare(obs)
        return self.command()

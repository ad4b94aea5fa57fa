"""DR-RL's residual policy (Sec. 3.2): the nominal computed torque plus a learned, bounded
residual torque, tau_cmd = tau_nom + tau_rl (Eq. 5).

Observation (Sec. 3.2.1), all at the time the torque acts: the follower state the
follower-side predictor gives, the estimator's leader state, the tracking errors between the
two, and the follower history of the last ``history_steps`` control steps (the agent's own
earlier predictions). Scaled so every block is of order one.

Action: a residual in [-1, 1]^6 scaled by ``bound_nm`` on joints 1-6 (the authors' code
bounded it to about +-1 Nm; joint 7 turns the tool about its own axis and does not move the
TCP, so it gets none). 1 Nm covers every joint's identified Coulomb friction (0.15 to 0.36 Nm
on joints 1-6), the largest unmodelled term of the nominal law.

Reward (Sec. 3.2.3): r = r_track + r_reg + r_safe, clipped to [-20, 5], with
lambda_p, lambda_v, lambda_a = 10, 5, 0.01 and rho = -5 per violated condition (joint limits,
||q_l - q_f|| > 0.5 rad, ||q_hat_l - q_l|| > 0.3 rad). One deliberate difference: the paper's
r_track compares the follower with the *estimated* leader; in simulation the true leader is
known (the paper uses it for its safety terms), and rewarding true tracking lets the residual
correct the estimator's bias instead of learning to follow it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from drrl_core import panda
from drrl_core.controllers.nominal import NominalAgent, NominalCfg
from drrl_core.dynamics import ArmDynamics
from drrl_core.estimators.base import Estimator
from drrl_core.leader import LeaderSource
from drrl_core.loop import StepRecord
from drrl_core.observation import OBS_LIMIT, QD_SCALE, observation, tracking_features
from drrl_core.policy_io import WEIGHTS_DIR, NumpyPolicy

N = panda.NUM_JOINTS
RESIDUAL_POLICY_FILE = WEIGHTS_DIR / "residual_policy.pt"


@dataclass(frozen=True)
class ResidualCfg:
    """Observation, action and reward of the residual policy."""

    bound_nm: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    """Residual torque bound on joints 1-6 (Nm); joint 7 gets none."""
    history_steps: int = 3
    """Follower history length N of Sec. 3.2.1 (control steps)."""
    lambda_p: float = 10.0
    lambda_v: float = 5.0
    lambda_a: float = 0.01
    rho: float = -5.0
    """Per-step safety penalty."""
    eps_track_rad: float = 0.5
    eps_est_rad: float = 0.3
    reward_clip: tuple[float, float] = (-20.0, 5.0)

    def __post_init__(self) -> None:
        if len(self.bound_nm) != 6 or min(self.bound_nm) <= 0:
            raise ValueError(f"bound_nm needs 6 positive values, got {self.bound_nm}")
        lim = panda.TORQUE_LIMIT_NM[:6]
        if np.any(np.asarray(self.bound_nm) > lim):
            raise ValueError(f"bound_nm {self.bound_nm} exceeds the torque limits {lim}")
        if self.history_steps < 0:
            raise ValueError("history_steps must be >= 0")
        if self.reward_clip[0] >= self.reward_clip[1]:
            raise ValueError(f"reward_clip must be (low, high), got {self.reward_clip}")

    @property
    def obs_dim(self) -> int:
        return 6 * N + 2 * N * self.history_steps

    @property
    def act_dim(self) -> int:
        return len(self.bound_nm)

    def residual_nm(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        out = np.zeros(N)
        out[: self.act_dim] = a * np.asarray(self.bound_nm)
        return out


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
        lim = OBS_LIMIT
        self.observation_space = gym.spaces.Box(-lim, lim, (rcfg.obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (rcfg.act_dim,), np.float32)

    def reset(self, q0: np.ndarray) -> np.ndarray:
        tau0 = super().reset(q0)
        h = self.rcfg.history_steps
        self._hist_q = np.tile(np.asarray(q0, float), (h, 1))
        self._hist_qd = np.zeros((h, N))
        self.last_residual_nm = np.zeros(N)
        return tau0

    def policy_observation(self) -> np.ndarray:
        hist = [self._hist_q.ravel(), QD_SCALE * self._hist_qd.ravel()]
        return observation(tracking_features(self.info) + hist)

    def command_from_action(self, action: np.ndarray) -> np.ndarray:
        info = self.info
        res = self.rcfg.residual_nm(action)
        tau = self.command(residual=res)
        self.last_residual_nm = res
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

    def reward(self, record: StepRecord, action: np.ndarray, leader: LeaderSource) -> float:
        return residual_reward(self.rcfg, record, self.last_residual_nm, self.info, leader)[0]


def residual_reward(
    rcfg: ResidualCfg, record: StepRecord, residual_nm: np.ndarray, info, leader: LeaderSource
) -> tuple[float, dict]:
    """Sec. 3.2.3's reward for the step ``record`` describes (see the module docstring)."""
    e_q = record.leader_q - record.follower_q
    e_qd = record.leader_qd - record.follower_qd
    r_track = -rcfg.lambda_p * float(e_q @ e_q) - rcfg.lambda_v * float(e_qd @ e_qd)
    a = residual_nm[: rcfg.act_dim]
    r_reg = -rcfg.lambda_a * float(np.mean(a * a))
    lo, hi = panda.JOINT_RANGE_RAD[:, 0], panda.JOINT_RANGE_RAD[:, 1]
    q_f = record.follower_q
    p_joint = rcfg.rho if np.any((q_f < lo) | (q_f > hi)) else 0.0
    p_track = rcfg.rho if np.linalg.norm(e_q) > rcfg.eps_track_rad else 0.0
    q_true_at_target = leader.state(info.target_step)[0]
    e_est = float(np.linalg.norm(info.leader.q - q_true_at_target))
    p_est = rcfg.rho if e_est > rcfg.eps_est_rad else 0.0
    total = r_track + r_reg + p_joint + p_track + p_est
    terms = {"track": r_track, "reg": r_reg, "joint": p_joint, "track_pen": p_track,
             "est_pen": p_est}  # fmt: skip
    return float(np.clip(total, *rcfg.reward_clip)), terms


def make_estimator(kind: str, ctx) -> Estimator:
    """The estimator the residual is trained and deployed with: the shipped LSTM (DR-RL) or,
    for quick smoke runs, the Kalman ``extrapolate``."""
    if kind == "extrapolate":
        from drrl_core.estimators import KalmanExtrapolator

        return KalmanExtrapolator(period_s=ctx.period_s)
    if kind != "lstm":
        raise ValueError(f"estimator must be 'lstm' or 'extrapolate', got {kind!r}")
    from drrl_core.controllers.learned import shipped_net
    from drrl_core.estimators.lstm import LSTMEstimator, LSTMEstimatorCfg

    lead = ctx.nominal.action_delay_steps
    # The rollout cap: the largest paper delay (60 steps) plus the lead, as drrl-nominal.
    return LSTMEstimator(shipped_net(), LSTMEstimatorCfg(max_horizon_steps=60 + lead), "lstm")


_POLICIES: dict = {}


def residual_cfg_from_meta(meta: dict) -> ResidualCfg:
    """The observation/action/reward config a policy was trained with (saved beside it)."""
    d = dict(meta.get("residual", {}))
    for k in ("bound_nm", "reward_clip"):
        if k in d:
            d[k] = tuple(d[k])
    return ResidualCfg(**d)


def shipped_policy(path=RESIDUAL_POLICY_FILE) -> tuple[NumpyPolicy, ResidualCfg]:
    """The shipped residual policy and the config it was trained with, loaded once per
    process; the file's sizes are checked against that config."""
    import json

    from drrl_core.policy_io import PolicyFileError, load_policy

    key = str(path)
    if key not in _POLICIES:
        meta_path = Path(path).with_suffix(".json")
        try:
            meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
            rcfg = residual_cfg_from_meta(meta)
        except (ValueError, TypeError) as e:
            raise PolicyFileError(f"policy config {meta_path} is unusable: {e}") from None
        _POLICIES[key] = (load_policy(path, rcfg.obs_dim, rcfg.act_dim)[0], rcfg)
    return _POLICIES[key]


def _register() -> None:
    from drrl_core.controllers.registry import register

    @register("drrl", "DR-RL: the LSTM estimator, the nominal law with the follower-side "
              "predictor, and the learned SAC residual torque (Eq. 5)")  # fmt: skip
    def _drrl(ctx):
        policy, rcfg = shipped_policy()
        return ResidualAgent("drrl", make_estimator("lstm", ctx), ctx.nominal, ctx.dyn(), rcfg,
                             policy)  # fmt: skip


_register()

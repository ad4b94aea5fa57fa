"""The residual's reward (Sec. 3.2.3): r = r_track + r_reg + r_safe, clipped to [-20, 5], with
lambda_p, lambda_v, lambda_a = 10, 5, 0.01 and rho = -5 per violated condition (joint limits,
||q_l - q_f|| > 0.5 rad, ||q_hat_l - q_l|| > 0.3 rad). One deliberate difference: the paper's
r_track compares the follower with the *estimated* leader; in simulation the true leader is
known (the paper uses it for its safety terms), and rewarding true tracking lets the residual
correct the estimator's bias instead of learning to follow it. :data:`MISMATCH_REWARD` is the
mismatch design's normalised version (:mod:`drrl_core.training.residual`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drrl_core import panda
from drrl_core.controllers.base import AgentInfo
from drrl_core.leader import LeaderSource
from drrl_core.loop import StepRecord


@dataclass(frozen=True)
class RewardCfg:
    """The residual's reward (see the module docstring). The defaults are the paper's
    weights on raw errors (rad, rad/s) and a residual in Nm; :data:`MISMATCH_REWARD`
    normalises them."""

    lambda_p: float = 10.0
    lambda_v: float = 5.0
    lambda_a: float = 0.01
    q_scale_rad: float = 1.0
    """Joint position error that costs lambda_p a step."""
    tcp_scale_m: float | None = None
    """Score the position by the tool centre point's error (the table's metric) instead:
    this error costs lambda_p a step. The joint error also holds what the TCP does not show
    (0.17 rad RMS under `drrl-nominal` for a 6 mm TCP error: the redundant arm's null space),
    which no residual on joints 1-6 can remove."""
    qd_scale_rad_s: float = 1.0
    """Joint velocity error that costs lambda_v a step."""
    action_normalised: bool = False
    """Regularise the residual as a fraction of its bound instead of in Nm."""
    rho: float = -5.0
    """Per-step safety penalty."""
    eps_track_rad: float = 0.5
    eps_est_rad: float = 0.3
    reward_clip: tuple[float, float] = (-20.0, 5.0)
    divergence_steps: int = 0
    """A divergence ends the episode; it also costs the clip's floor for this many steps.
    Without it an episode of negative rewards pays the policy to diverge early (0: the
    paper design, whose small rewards hid that)."""
    soft_floor: bool = False
    """Saturate the state's terms softly below zero, -|low| log(1 + r / low), instead of
    clipping them at ``reward_clip[0]``: a clip is flat past about 89 mm of error, so an
    actor at its bounds there sees no slope back. The regulariser stays outside either,
    so a shifted buffer can take it off exactly. False: the paper design's clip of the
    whole sum."""

    def __post_init__(self) -> None:
        if self.reward_clip[0] >= self.reward_clip[1]:
            raise ValueError(f"reward_clip must be (low, high), got {self.reward_clip}")
        if not (self.q_scale_rad > 0 and self.qd_scale_rad_s > 0):
            raise ValueError("q_scale_rad and qd_scale_rad_s must be > 0")
        if self.tcp_scale_m is not None and not self.tcp_scale_m > 0:
            raise ValueError(f"tcp_scale_m must be > 0, got {self.tcp_scale_m}")
        if self.divergence_steps < 0:
            raise ValueError(f"divergence_steps must be >= 0, got {self.divergence_steps}")


# The mismatch design (the residual issue): at the paper's weights the velocity term (-3.4 a
# step at a zero residual, mostly the estimator's noise) drowned the position term (-0.3).
# Here the position term is the TCP error, 20 mm of which costs 1 a step (the randomised
# plants leave 5-60 mm under the nominal law, under the clip's floor at 89 mm, where the
# reward has no slope), a joint velocity error of norm 1 rad/s 0.1, and a correction at its
# bound on every joint 0.5 (as much as 14 mm of error: a correction must pay for itself). A
# divergence costs the floor over SAC's horizon, 1 / (1 - gamma) = 100 steps.
MISMATCH_REWARD = RewardCfg(lambda_p=1.0, lambda_v=0.1, lambda_a=0.5, tcp_scale_m=0.02,
                            qd_scale_rad_s=1.0, action_normalised=True,
                            divergence_steps=100, soft_floor=True)  # fmt: skip


def regulariser(rcfg: RewardCfg, residual_nm: np.ndarray, act_dim: int, bound_nm) -> float:
    """The reward's term for the residual itself, -lambda_a mean(a^2)."""
    a = residual_nm[:act_dim]
    if rcfg.action_normalised:
        a = a / np.asarray(bound_nm)
    return -rcfg.lambda_a * float(np.mean(a * a))


def residual_reward(
    rcfg: RewardCfg, record: StepRecord, residual_nm: np.ndarray, info: AgentInfo,
    leader: LeaderSource, act_dim: int = 6, bound_nm=(1.0,) * 6,
) -> tuple[float, dict]:  # fmt: skip
    """Sec. 3.2.3's reward for the step ``record`` describes (see the module docstring)."""
    e_q_rad = record.leader_q - record.follower_q
    if rcfg.tcp_scale_m is None:
        e_p = e_q_rad / rcfg.q_scale_rad
    else:
        e_p = (record.leader_x_m - record.follower_x_m) / rcfg.tcp_scale_m
    e_qd = (record.leader_qd - record.follower_qd) / rcfg.qd_scale_rad_s
    r_track = -rcfg.lambda_p * float(e_p @ e_p) - rcfg.lambda_v * float(e_qd @ e_qd)
    r_reg = regulariser(rcfg, residual_nm, act_dim, bound_nm)
    lo, hi = panda.JOINT_RANGE_RAD[:, 0], panda.JOINT_RANGE_RAD[:, 1]
    q_f = record.follower_q
    p_joint = rcfg.rho if np.any((q_f < lo) | (q_f > hi)) else 0.0
    p_track = rcfg.rho if np.linalg.norm(e_q_rad) > rcfg.eps_track_rad else 0.0
    q_true_at_target = leader.state(info.target_step)[0]
    e_est = float(np.linalg.norm(info.leader.q - q_true_at_target))
    p_est = rcfg.rho if e_est > rcfg.eps_est_rad else 0.0
    terms = {"track": r_track, "reg": r_reg, "joint": p_joint, "track_pen": p_track,
             "est_pen": p_est}  # fmt: skip
    state = r_track + p_joint + p_track + p_est
    if rcfg.soft_floor:
        low = abs(rcfg.reward_clip[0])
        state = -low * math.log1p(-state / low) if state < 0 else min(state, rcfg.reward_clip[1])
        total = float(state + r_reg)
    else:
        total = float(np.clip(state + r_reg, *rcfg.reward_clip))
    if record.diverged:
        total += rcfg.reward_clip[0] * rcfg.divergence_steps
    return total, terms

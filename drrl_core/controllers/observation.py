"""What a learned policy beside the follower observes of the agent's view.

Both learned parts (DR-RL's residual and PMDC's gains) see the follower state predicted for
the time the torque acts, the estimated leader state for then, and the errors between the
two (Sec. 3.2.1 of DR-RL), each scaled to order one: velocities are of order 1-2 rad/s,
errors of order 0.01-0.1 rad.
"""

from __future__ import annotations

import numpy as np

from drrl_core.controllers.base import AgentInfo

QD_SCALE, EQ_SCALE, EQD_SCALE = 0.5, 10.0, 1.0
OBS_LIMIT = 50.0
"""Observations are clipped here (only a diverging arm reaches it)."""


def tracking_features(info: AgentInfo) -> list[np.ndarray]:
    """[q_f, qd_f, q_l, qd_l, e_q, e_qd], scaled."""
    fq, fqd = info.follower_q, info.follower_qd
    lq, lqd = info.leader.q, info.leader.qd
    return [fq, QD_SCALE * fqd, lq, QD_SCALE * lqd, EQ_SCALE * (lq - fq), EQD_SCALE * (lqd - fqd)]


def observation(parts: list) -> np.ndarray:
    """Concatenate, clip to ``OBS_LIMIT`` and cast to float32 (what SB3 and the env expect)."""
    return np.clip(np.concatenate(parts), -OBS_LIMIT, OBS_LIMIT).astype(np.float32)

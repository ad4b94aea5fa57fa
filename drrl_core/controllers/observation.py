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
# The mismatch block of the residual (drrl_core.controllers.innovation), each of order one
# where it matters: position innovations of 0.01 rad, velocity innovations of 0.2 rad/s, an
# unmodelled torque of 5 Nm (a 1 kg payload on joint 2), a 200 ms old sample, a 0.05 rad
# re-anchor gap.
INNOV_Q_SCALE, INNOV_QD_SCALE, D_HAT_SCALE_PER_NM = 100.0, 5.0, 0.2
AGE_SCALE_PER_STEP, GAP_SCALE = 1.0 / 50.0, 20.0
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

"""What the follower-side predictor got wrong: the residual's view of plant mismatch.

At step j the predictor rolls the nominal model from the delayed follower observation (the
state of step j - obs_delay) over the torques in flight to the step the new torque acts,
j + action_delay. That state is observed ``horizon = obs_delay + action_delay`` steps later.
The innovation is the observation minus that prediction: zero on a plant the model knows,
and over the horizon's window T the velocity innovation integrates what the model missed,

    dqd ~= T M(q)^-1 (d + r_bar)     (d: the unmodelled torque, r_bar: the mean residual
                                      the predictor did not replay in that window),

so ``d_hat = M(q) dqd / T - r_bar`` estimates the unmodelled torque whatever the residual
did (a disturbance observer on the Smith predictor's error). A residual that cancels d must
not be replayed by the predictor as if it moved the arm (``ResidualCfg.replay_residual``).
Position innovations carry the sensor noise; velocities do not (the plant's
``sensor-noise`` is on positions only), so ``d_hat`` is built from the velocity.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from drrl_core.dynamics import ArmDynamics


class InnovationTracker:
    """Predictions kept until their time is observed; the innovation and ``d_hat``."""

    def __init__(self, dyn: ArmDynamics, horizon_steps: int, period_s: float,
                 filter_steps: float = 10.0):  # fmt: skip
        if horizon_steps < 1:
            raise ValueError("the innovation needs a predictor horizon of at least one step")
        self.dyn = dyn
        self.horizon_steps = horizon_steps
        self.window_s = horizon_steps * period_s
        # d_hat is filtered: a step of d (a payload picked up) shows in full after about
        # filter_steps; single-step noise (the torque-noise plant) is averaged out.
        self._decay = math.exp(-1.0 / filter_steps) if filter_steps > 0 else 0.0

    def reset(self, q0: np.ndarray) -> None:
        n = len(q0)
        self._pending: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(
            maxlen=self.horizon_steps
        )
        self.innovation_q = np.zeros(n)
        self.innovation_qd = np.zeros(n)
        self.d_hat_nm = np.zeros(n)

    def observe(self, obs_q: np.ndarray, obs_qd: np.ndarray) -> None:
        """The delayed observation of this step; the prediction made ``horizon`` steps ago
        was for exactly its time."""
        if len(self._pending) < self.horizon_steps:
            return  # the first horizon of a run: nothing predicted for these instants yet
        pq, pqd, r_bar = self._pending[0]
        self.innovation_q = obs_q - pq
        self.innovation_qd = obs_qd - pqd
        raw = self.dyn.mass_matrix(obs_q) @ (self.innovation_qd / self.window_s) - r_bar
        self.d_hat_nm = self._decay * self.d_hat_nm + (1.0 - self._decay) * raw

    def predicted(self, q: np.ndarray, qd: np.ndarray, unreplayed_nm: np.ndarray) -> None:
        """This step's prediction, and the mean torque in its window the predictor left
        out (the residual, when it is not replayed)."""
        self._pending.append((np.asarray(q, float), np.asarray(qd, float), unreplayed_nm))

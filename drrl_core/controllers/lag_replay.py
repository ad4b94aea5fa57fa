"""The follower-side predictor's torques through an actuator lag.

The predictor (:class:`~drrl_core.controllers.nominal.NominalAgent`) rolls the model over the
torques sent in its window as if each acted the instant it arrived. A first-order actuator
lag of time constant T applies instead u, with du/dt = (tau - u) / T, so under a lag the
predicted state is ahead of the arm's, and the law's feedback, closed through that
prediction, loses the phase the lag takes: on `torque-lag:12` (twice the training range) the
law alone holds 3x its nominal error and the adaptive cancel tipped it into divergence.
This keeps the torques the arm applies, u, by the lag's exact discretisation over each
control period, for the predictor to replay; T is what the adaptive cancel reads
(:class:`~drrl_core.controllers.adaptive_cancel.AdaptiveCancel`), so the arm's state stays
predicted on the plant the agent has measured.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class LaggedReplay:
    """The last ``horizon_steps`` torques the actuators apply, under a lag that may change."""

    def __init__(self, horizon_steps: int, period_s: float):
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be >= 1, got {horizon_steps}")
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a finite number > 0, got {period_s}")
        self.horizon_steps = horizon_steps
        self.period_s = period_s

    def reset(self, tau0_nm: np.ndarray) -> None:
        tau0 = np.asarray(tau0_nm, dtype=np.float64)
        self._applied = tau0.copy()
        self._window: deque[np.ndarray] = deque([tau0] * self.horizon_steps,
                                                 maxlen=self.horizon_steps)  # fmt: skip

    def push(self, tau_nm: np.ndarray, lag_s: float) -> None:
        """One control period of the command ``tau_nm`` through a lag of ``lag_s`` (0: the
        command itself, as the predictor without a lag replays it)."""
        tau = np.asarray(tau_nm, dtype=np.float64)
        if lag_s > 0:
            alpha = 1.0 - math.exp(-self.period_s / lag_s)
            self._applied = self._applied + alpha * (tau - self._applied)
        else:
            self._applied = tau.copy()
        self._window.append(self._applied)

    @property
    def torques_nm(self) -> np.ndarray:
        """(horizon_steps, joints), oldest first: what the predictor replays."""
        return np.asarray(self._window)

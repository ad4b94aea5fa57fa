"""The gated cancel's trust in the adaptive cancel's reading: how much of the change of the
disturbance that the reading predicts the disturbance estimate bears out.

Minus the disturbance estimate, -d_hat (``drrl-nominal-dob``), is the torque the plant
asked for a horizon and a filter ago (:mod:`drrl_core.controllers.innovation`); the adaptive
cancel's reading theta also says how that torque changes on the way to where the arm will
be, (Y_now - Y_filt)^T theta (:mod:`drrl_core.controllers.mismatch_basis`). On a plant its
basis spans (a payload) that change is right and worth having: the payload's torque turns
with the arm faster than -d_hat follows. On a plant it does not span (a tilted base,
per-link errors) theta is a misreading, and its change is wrong: there -d_hat alone is
better. The gated cancel adds each joint's change weighted by w, the least-squares
coefficient of the observed change of -d_hat over one horizon on the change the reading
predicts over the same steps,

    w_i = clip(sum f^k dm_i dp_i / sum f^k dp_i^2, 0, 1),
    dm = -d_hat(t) + d_hat(t - h),   dp = (Y_filt(t) - Y_filt(t - h))^T theta(t),

with exponential forgetting f over ``MEMORY_STEPS``: 1 where the reading's changes come
true, 0 where they do not (or the arm does not move).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class PredictionGate:
    """Per joint, the weight of the adaptive cancel's predicted change of the disturbance."""

    MEMORY_STEPS = 250.0
    """The forgetting's time constant (1 s): the adaptive cancel's own memory."""
    FLOOR_NM2 = 1e-3
    """Added to the predicted changes' power: a joint whose reading predicts no change (at
    rest, or a basis column the motion does not excite) keeps w near zero."""

    STEP_MEMORY_STEPS = 500.0
    """The time constant (2 s) of :attr:`step_memory_nm`, the mean size of the step from the
    adaptive cancel to the gated one: 0.01-0.09 Nm per joint on the plants the cancel's
    basis spans, up to 0.3-1 Nm on those it misreads (results/residual-gate/diagnosis)."""

    def __init__(self, horizon_steps: int):
        self.horizon_steps = max(int(horizon_steps), 1)
        self._forget = math.exp(-1.0 / self.MEMORY_STEPS)
        self._step_keep = math.exp(-1.0 / self.STEP_MEMORY_STEPS)

    def reset(self, n: int) -> None:
        self._past: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.horizon_steps + 1)
        self._cross = np.zeros(n)
        self._power = np.zeros(n)
        self.weight = np.zeros(n)
        self.step_memory_nm = np.zeros(n)

    def remember(self, step_nm: np.ndarray) -> None:
        """This step's step to the gated cancel, into the slow mean of its size."""
        size = np.abs(np.asarray(step_nm, dtype=np.float64))
        if np.all(np.isfinite(size)):
            k = len(size)
            self.step_memory_nm[:k] += (1.0 - self._step_keep) * (size - self.step_memory_nm[:k])

    def update(self, minus_d_hat_nm: np.ndarray, filtered_basis: np.ndarray,
               theta: np.ndarray) -> None:  # fmt: skip
        """This step's -d_hat, the basis filtered as d_hat is (columns x joints) and the
        reading theta."""
        m = np.array(minus_d_hat_nm, dtype=np.float64)
        yf = np.array(filtered_basis, dtype=np.float64)
        self._past.append((m, yf))
        if len(self._past) <= self.horizon_steps:
            return
        m0, yf0 = self._past[0]
        dm = m - m0
        dp = (yf - yf0).T @ theta
        cross = self._forget * self._cross + dm * dp
        power = self._forget * self._power + dp * dp
        if not math.isfinite(cross.sum() + power.sum()):
            return  # a diverging arm's estimate must not stick in the memory
        self._cross, self._power = cross, power
        self.weight = np.clip(cross / (power + self.FLOOR_NM2), 0.0, 1.0)

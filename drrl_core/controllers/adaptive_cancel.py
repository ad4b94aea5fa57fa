"""The hand-written adaptive cancel: the plant's payload, link mass, friction and actuator
lag read from the follower-side predictor's disturbance estimate by least squares on the
mismatch basis (:mod:`drrl_core.controllers.mismatch_basis`), and the torque that plant asks
for fed forward. Hand-written, not learned: ``drrl-nominal-adapt`` is it alone
(:mod:`drrl_core.controllers.cancels`), and the learned residual acts on top of it
(:mod:`drrl_core.controllers.residual`). It has a column for each of those effects and for
nothing else: a tilted base or per-link errors (:mod:`drrl_core.plants`) it can only misread.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from drrl_core import panda
from drrl_core.controllers.mismatch_basis import VISCOUS_COLUMN, MismatchBasis

N = panda.NUM_JOINTS
THETA_RANGE = np.array([[0.0, 3.0], [-0.5, 1.0], [-1.0, 4.0], [-1.0, 9.0]])
"""The adaptive cancel's plant estimate is kept to the sizes :mod:`drrl_core.plants` allows
(payload kg, mass scale - 1, friction (or Coulomb) scale - 1; viscous scale - 1, which
friction x damping sets, kept to x10)."""


class AdaptiveCancel:
    """A hand-written adaptive cancel: the plant's size theta read from the disturbance
    estimate by least squares with exponential forgetting on the filtered basis
    (d_hat ~= -Y_filt theta, one equation a joint a step, the last ``MEMORY_STEPS``
    weighted; ``ResidualCfg.cancel_joints`` says which joints),
    then Y_now theta, the torque that plant asks for where the arm will be when the torque
    acts. One step's equations alone confuse friction with a payload (both can look like a
    steady torque: `friction:2` read as 0.44 kg); a second of motion tells them apart.

    The least squares also reads an actuator lag, so that it is not read as friction: a
    first-order lag of time constant T applies tau - T dtau/dt, so its column is the rate
    of the commanded torque (per ``LAG_UNIT_S`` of T), filtered as the basis is. Without it
    a 5 ms lag read as -0.09 of the model's friction, and a student that scales the reading
    scaled that too. The lag is read, not cancelled: a lead of T dtau/dt on a torque that
    steps at every re-anchor would amplify the steps."""

    RIDGE = 1e-2
    """Keeps theta at zero along a basis the motion does not excite (a friction term at
    rest)."""
    MEMORY_STEPS = 250.0
    """The forgetting's time constant (1 s): long enough to span a velocity reversal,
    short enough to follow a payload picked up."""
    LAG_UNIT_S = 0.01
    """The lag's unit: 10 ms (the plants allow up to 50)."""
    LAG_RANGE = (0.0, 5.0)
    """The lag reading is kept physical: none to 50 ms."""
    LAG_RIDGE = 20.0
    """A prior toward no lag, worth about 0.15 s of `lissajous`'s torque rates (whose lag
    equations weigh about 150 over the memory): the start's transient (the law's feedback
    against the sag, whose rate correlates with the disturbance it answers) must not read
    as a lag; it weighs about 20 at rest (`mass:1.2` read 0.23 of link mass without it)."""

    VISCOUS_RIDGE = 2.0
    """A prior toward the model's viscous friction, worth about 0.1 s of a 0.5 Hz circle's
    viscous equations and 1 s of a 0.2 Hz one's: on the nominal plant a slow path's small,
    poorly excited velocities read as -0.17 of the model's viscous friction without it
    (-0.05 with it), which the cancel then took away. With it `drrl-nominal-adapt` fell on
    every cell of a one-seed check but the nominal plant on `lissajous` (+0.006 mm): slow
    circle 0.31 -> 0.22 mm under `paper-var`, `damping:3` 4.68 -> 4.62 on `lissajous`,
    although it shrinks a real viscous term (tripled damping reads 1.5 of its 2 on the
    fast circle)."""

    def __init__(self, basis: MismatchBasis, period_s: float, joints: int = N,
                 viscous_ridge: float | None = None):  # fmt: skip
        """``viscous_ridge``: the viscous column's ridge (None: :attr:`VISCOUS_RIDGE`)."""
        self.basis = basis
        self.period_s = period_s
        self.joints = joints
        """The least squares reads the equations of the first ``joints`` joints."""
        self._forget = math.exp(-1.0 / self.MEMORY_STEPS)
        ridge = [self.RIDGE] * basis.n
        if basis.viscous:
            ridge[VISCOUS_COLUMN] = self.VISCOUS_RIDGE if viscous_ridge is None else viscous_ridge
        self._ridge = np.diag(ridge + [self.LAG_RIDGE])
        self._theta_range = THETA_RANGE[: basis.n]

    def reset(self, n: int) -> None:
        self.basis.reset(n)
        self.theta = np.zeros(self.basis.n)
        self.lag = 0.0
        """The actuator lag read (units of ``LAG_UNIT_S``)."""
        k = self.basis.n + 1
        self._gram = np.zeros((k, k))
        self._rhs = np.zeros(k)
        h = self.basis.horizon_steps
        # The torques commanded, newest last: d_hat of step j sees those of j-2h+1 .. j-h
        # (the basis's window), whose mean rate is (tau[j-h] - tau[j-2h]) / h.
        self._sent: deque[np.ndarray] = deque(maxlen=2 * h + 1)
        self._lag_filtered = np.zeros(n)

    def _lag_column(self, tau_prev_nm: np.ndarray) -> np.ndarray:
        self._sent.append(np.asarray(tau_prev_nm, dtype=np.float64))
        h = self.basis.horizon_steps
        if len(self._sent) == 2 * h + 1:
            # (the deque holds tau[j-2h-1] .. tau[j-1] at step j)
            rate = (self._sent[h + 1] - self._sent[1]) / (h * self.period_s)
            self._lag_filtered = self.basis.low_pass(self._lag_filtered, rate)
        return self.LAG_UNIT_S * self._lag_filtered

    def update(self, law_state, d_hat_nm: np.ndarray, tau_prev_nm: np.ndarray,
               replayed_lag: float = 0.0) -> None:  # fmt: skip
        """This step's acting state, its disturbance estimate and the previous step's
        commanded torque less this cancel's own part: the cancel's ramp toward a payload
        would otherwise correlate with the disturbance it chases and read as a lag (a
        closed-loop bias; at rest, `mass:1.2` read as 0.24 of link mass). ``replayed_lag``
        (units of ``LAG_UNIT_S``): the lag the follower-side predictor replayed, whose part
        the disturbance estimate therefore lacks; it is added back, so the reading stays the
        plant's lag instead of what the predictor still misses of it."""
        self.basis.step(*law_state)
        lag_col = self._lag_column(tau_prev_nm)
        if replayed_lag:
            d_hat_nm = d_hat_nm - replayed_lag * lag_col
        a = np.column_stack([self.basis.filtered.T, lag_col])[: self.joints]
        gram = self._forget * self._gram + a.T @ a
        rhs = self._forget * self._rhs - a.T @ d_hat_nm[: self.joints]
        if not math.isfinite(gram.sum() + rhs.sum()):
            return  # a non-finite estimate (a diverging arm) must not stick in the memory
        self._gram, self._rhs = gram, rhs
        sol = np.linalg.solve(gram + self._ridge, rhs)
        nb = self.basis.n
        lag = min(max(float(sol[nb]), self.LAG_RANGE[0]), self.LAG_RANGE[1])
        theta = sol[:nb]
        if lag != sol[nb]:
            # The plant's sizes given the lag held in its range: a lag that would read
            # negative must not pull friction with it.
            b = slice(0, nb)
            theta = np.linalg.solve(gram[b, b] + self._ridge[b, b],
                                    rhs[b] - gram[b, nb] * lag)  # fmt: skip
        if math.isfinite(theta.sum() + lag):
            self.theta = np.clip(theta, self._theta_range[:, 0], self._theta_range[:, 1])
            self.lag = lag

    @property
    def lag_s(self) -> float:
        """The actuator lag read (s)."""
        return self.lag * self.LAG_UNIT_S

    def torque_nm(self) -> np.ndarray:
        return self.basis.now.T @ self.theta

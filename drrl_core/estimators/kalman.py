"""``extrapolate``: a classical predictor, a constant-acceleration Kalman filter per joint.

State per joint x = (q, qd, qdd), driven by white jerk of spectral density ``jerk_psd``
(the "white-noise jerk" model, Bar-Shalom et al., Estimation with Applications to Tracking
and Navigation, 2001, Sec. 6.3.3). Each new sample measures (q, qd) at its send time. Samples
are fused in send-time order; one older than the newest already fused carries no news and
is skipped, so under ``resample`` the filter extrapolates from the newest sample it ever
received. The estimate is the filter state rolled forward, without noise, from the newest
sample's send time to the target time (its age plus the requested lead).

Every joint shares the same noise model, so the 3x3 covariance and gain are common and the
filter costs a few small matrix products per step whatever the number of joints.

Tuning: the leader's samples are exact, so the measurement noise only regularises the
differentiation (``meas_std_rad`` 1e-4 rad, ``meas_std_rad_s`` 1e-3 rad/s); ``jerk_psd`` sets
how fast the acceleration estimate follows: 50 rad^2/s^5 was chosen on ``figure8`` training
references and the ``circle`` family (not on the evaluation ``lissajous``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drrl_core.estimators.base import EstimatorInput, LeaderEstimate
from drrl_core.timing import CONTROL_PERIOD_S


@dataclass(frozen=True)
class KalmanCfg:
    """Constant-acceleration Kalman filter."""

    jerk_psd: float = 50.0
    """Spectral density of the white jerk driving the model (rad^2 / s^5)."""
    meas_std_rad: float = 1e-4
    """Standard deviation of a position measurement."""
    meas_std_rad_s: float = 1e-3
    """Standard deviation of a velocity measurement."""
    max_horizon_s: float = 0.3
    """Cap of the extrapolation horizon (the largest paper delay, 240 ms, plus the 52 ms
    lead); past it the estimate holds at rest (an outage stays safe)."""

    def __post_init__(self) -> None:
        for k in ("jerk_psd", "meas_std_rad", "meas_std_rad_s", "max_horizon_s"):
            if not getattr(self, k) > 0:
                raise ValueError(f"KalmanCfg.{k} must be > 0, got {getattr(self, k)}")


def _transition(dt: float) -> np.ndarray:
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def _process_noise(dt: float, psd: float) -> np.ndarray:
    d2, d3, d4, d5 = dt**2, dt**3, dt**4, dt**5
    return psd * np.array(
        [[d5 / 20, d4 / 8, d3 / 6], [d4 / 8, d3 / 3, d2 / 2], [d3 / 6, d2 / 2, dt]]
    )


class KalmanExtrapolator:
    name = "extrapolate"
    privileged = False

    def __init__(self, cfg: KalmanCfg = KalmanCfg(), period_s: float = CONTROL_PERIOD_S):
        self.cfg = cfg
        self.period_s = period_s
        self._H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        self._R = np.diag([cfg.meas_std_rad**2, cfg.meas_std_rad_s**2])
        self._F = {}
        self._Q = {}
        self._max_h = int(round(cfg.max_horizon_s / period_s))

    def _FQ(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        if steps not in self._F:
            dt = steps * self.period_s
            self._F[steps] = _transition(dt)
            self._Q[steps] = _process_noise(dt, self.cfg.jerk_psd)
        return self._F[steps], self._Q[steps]

    def reset(self, q0: np.ndarray) -> None:
        q0 = np.asarray(q0, float)
        self.x = np.zeros((len(q0), 3))  # rows: joints; columns: q, qd, qdd
        self.x[:, 0] = q0
        self.P = np.diag([1e-8, 1e-8, 1e-4])  # at rest, and known to be
        self.t_step = -1  # send step of the newest fused sample

    def _fuse(self, j: int, q: np.ndarray, qd: np.ndarray) -> None:
        F, Q = self._FQ(j - self.t_step)
        self.x = self.x @ F.T
        P = F @ self.P @ F.T + Q
        S = self._H @ P @ self._H.T + self._R
        K = P @ self._H.T @ np.linalg.inv(S)
        z = np.stack([q, qd], axis=1)  # (joints, 2)
        self.x = self.x + (z - self.x @ self._H.T) @ K.T
        self.P = (np.eye(3) - K @ self._H) @ P
        self.t_step = j

    def observe(self, s) -> None:
        """Fuse the sample ``s`` (a channel sample: ``sent_step``, ``q``, ``qd``) if it is
        newer than every one fused so far; ``x`` is then the filtered state at its send time."""
        if s.sent_step > self.t_step:
            self._fuse(s.sent_step, s.q, s.qd)

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate:
        self.observe(inp.sample)
        h = inp.step + inp.lead_steps - self.t_step
        if h <= 0:
            return LeaderEstimate(self.x[:, 0].copy(), self.x[:, 1].copy(), self.x[:, 2].copy())
        if h > self._max_h:
            # Past the cap (an outage): hold the capped position at rest, so the follower
            # settles instead of chasing an extrapolation.
            x = self.x @ self._FQ(self._max_h)[0].T
            return LeaderEstimate(x[:, 0], np.zeros(len(x)), np.zeros(len(x)))
        x = self.x @ self._FQ(h)[0].T
        return LeaderEstimate(x[:, 0], x[:, 1], x[:, 2])

import numpy as np
import pytest

from drrl_core.channel import Received
from drrl_core.estimators import (
    EstimatorInput,
    HoldEstimator,
    KalmanCfg,
    KalmanExtrapolator,
    OracleEstimator,
)


class Truth:
    def state(self, step):
        return np.full(7, float(step)), np.ones(7), np.zeros(7)


def sample(q, qd, sent, step):
    return Received(np.asarray(q, float), np.asarray(qd, float), sent, step - sent, True)


def test_hold_returns_the_sample():
    est = HoldEstimator()
    est.reset(np.zeros(7))
    e = est.estimate(EstimatorInput(10, sample(np.ones(7), 2 * np.ones(7), 5, 10), 13))
    np.testing.assert_array_equal(e.q, np.ones(7))
    np.testing.assert_array_equal(e.qd, 2 * np.ones(7))
    np.testing.assert_array_equal(e.qdd, np.zeros(7))


def test_oracles_read_now_or_when_the_torque_acts():
    s = sample(np.zeros(7), np.zeros(7), 0, 10)
    now = OracleEstimator(ahead=False).estimate(EstimatorInput(10, s, 13, Truth()))
    ahead = OracleEstimator(ahead=True).estimate(EstimatorInput(10, s, 13, Truth()))
    assert now.q[0] == 10 and ahead.q[0] == 23
    with pytest.raises(RuntimeError, match="true leader"):
        OracleEstimator(ahead=True).estimate(EstimatorInput(10, s, 13, None))


def test_kalman_extrapolates_constant_acceleration_exactly():
    dt = 0.004
    a = np.linspace(-2, 2, 7)
    kf = KalmanExtrapolator(KalmanCfg(), dt)
    kf.reset(np.zeros(7))
    delay = 30
    for k in range(delay, 600):
        j = k - delay
        t = j * dt
        e = kf.estimate(EstimatorInput(k, sample(0.5 * a * t**2, a * t, j, k), 13))
    t_target = (599 + 13) * dt
    np.testing.assert_allclose(e.q, 0.5 * a * t_target**2, atol=1e-3)
    np.testing.assert_allclose(e.qdd, a, atol=0.05)


def test_kalman_skips_stale_samples_and_caps_its_horizon():
    kf = KalmanExtrapolator(KalmanCfg(max_horizon_s=0.1), 0.004)
    kf.reset(np.zeros(7))
    kf.estimate(EstimatorInput(20, sample(np.ones(7), np.zeros(7), 10, 20), 0))
    x_before = kf.x.copy()
    kf.estimate(EstimatorInput(21, sample(5 * np.ones(7), np.zeros(7), 5, 21), 0))
    np.testing.assert_array_equal(kf.x, x_before)  # an older sample carries no news
    # An outage: the horizon is capped, so the estimate stops moving.
    far1 = kf.estimate(EstimatorInput(5000, sample(np.ones(7), np.zeros(7), 10, 5000), 0))
    far2 = kf.estimate(EstimatorInput(9000, sample(np.ones(7), np.zeros(7), 10, 9000), 0))
    np.testing.assert_array_equal(far1.q, far2.q)
    with pytest.raises(ValueError, match="jerk_psd"):
        KalmanCfg(jerk_psd=0)

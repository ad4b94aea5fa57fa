"""The training families of leader references (:mod:`drrl_core.training.families`)."""

import numpy as np
import pytest

from drrl_core import references
from drrl_core.training import families


def test_random_lissajous_is_reproducible_and_bounded():
    a = families.random_lissajous(np.random.default_rng(5)).position_m(np.linspace(0, 20, 200))
    b = families.random_lissajous(np.random.default_rng(5)).position_m(np.linspace(0, 20, 200))
    np.testing.assert_array_equal(a, b)
    assert np.all(np.abs(a[:, 1]) < 0.31) and np.all(a[:, 2] > 0.3)


@pytest.mark.parametrize(
    "family", [families.random_circle, families.random_reaches, families.random_spline]
)
def test_the_operator_training_families_stay_in_the_workspace_and_within_the_limits(family):
    from drrl_core.operator import check_target

    lim = references.MotionLimits()
    peaks, speeds = [], []
    for k in range(12):
        x = family(np.random.default_rng([k, 5])).position_m(np.arange(0.0, 30.0, 0.004))
        for p in x[::25]:
            check_target(p)
        v = np.diff(x, axis=0) / 0.004
        a = np.linalg.norm(np.diff(v, axis=0), axis=1) / 0.004
        speeds.append(np.linalg.norm(v, axis=1))
        peaks.append(speeds[-1].max())
        assert a.max() <= lim.accel_m_s2 * 1.05  # within the operator's acceleration
    # From a slow drift to a fast move: the family spans speeds, not one.
    v = np.concatenate(speeds)
    assert np.mean((v > 0.005) & (v < 0.15)) > 0.05 and max(peaks) > 0.3

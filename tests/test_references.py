import numpy as np
import pytest

from drrl_core import references
from drrl_core.references import ReferenceError, parse_trajectory, ramped_time


def test_ramp_starts_at_rest_and_is_smooth():
    dt = 1e-4
    t = np.arange(-0.5, 4.0, dt)
    s = ramped_time(t)
    v = np.gradient(s, dt)
    a = np.gradient(v, dt)
    assert s[t <= 0].max() == 0.0
    assert abs(v[np.searchsorted(t, 0.0)]) < 1e-3
    assert v[t > 2.01].min() == pytest.approx(1.0, abs=1e-6)
    # ds/dt is continuously differentiable: no jump in its derivative at either end.
    assert np.abs(np.diff(a[(t > 0.01) & (t < 3.9)])).max() < 1e-2
    assert ramped_time(np.array([2.0]))[0] == pytest.approx(1.0)


def test_lissajous_formula_after_the_ramp():
    ref = references.lissajous()
    t = 5.0
    s = ramped_time(np.array(t))
    x = ref.position_m(t)
    expect = np.array(
        [0.4 + 0.2 * np.sin(3 * s), 0.2 * np.sin(4 * s + np.pi / 2), 0.4 + 0.02 * np.sin(s)]
    )
    np.testing.assert_allclose(x, expect)


def test_figure8_is_drawn_from_the_paper_ranges_and_the_seed():
    a, b, c = (parse_trajectory("figure8", s) for s in (3, 3, 4))
    t = np.linspace(0, 20, 50)
    np.testing.assert_array_equal(a.position_m(t), b.position_m(t))
    assert not np.allclose(a.position_m(t), c.position_m(t))
    for seed in range(20):
        p = parse_trajectory("figure8", seed).params
        assert 0.3 <= p["centre_m"][0] <= 0.4 and -0.1 <= p["centre_m"][1] <= 0.1
        assert 0.1 <= p["amplitude_m"][0] <= 0.3 and 0.1 <= p["amplitude_m"][1] <= 0.3
        assert 0.01 <= p["amplitude_m"][2] <= 0.03 and 0.05 <= p["hz"] <= 0.15


def test_circle_spec():
    ref = parse_trajectory("circle:0.1:0.5")
    x = ref.position_m(np.linspace(3, 10, 200))
    r = np.linalg.norm(x[:, :2] - np.array([0.4, 0.0]), axis=1)
    np.testing.assert_allclose(r, 0.1)
    with pytest.raises(ReferenceError, match="radius"):
        parse_trajectory("circle:-1:0.5")
    with pytest.raises(ReferenceError, match="numbers"):
        parse_trajectory("circle:a:b")


def test_csv_is_interpolated(tmp_path):
    f = tmp_path / "ref.csv"
    f.write_text("t,x,y,z\n0,0.4,0,0.4\n1,0.5,0,0.4\n")
    ref = parse_trajectory(f"csv:{f}")
    ref.ramp_s = 0.0
    np.testing.assert_allclose(ref.position_m(0.5), [0.45, 0, 0.4])
    np.testing.assert_allclose(ref.position_m(5.0), [0.5, 0, 0.4])  # held after the end


@pytest.mark.parametrize(
    "text, message",
    [
        ("t,x,y,z\n0,0.4,0,0.4\n", "at least two rows"),
        ("t,x,y,z\n0,0.4,0,0.4\n1,0.4,0,0.4\n0.5,0.4,0,0.4\n", "increase strictly"),
        ("x,y,z\n0,0,0\n", "header"),
        ("t,x,y,z\n0,0.4,0,0.4\n1,abc,0,0.4\n", "not a number"),
        ("t,x,y,z\n0,0.4,0,0.4\n1,nan,0,0.4\n", "non-finite"),
    ],
)
def test_bad_csv_is_refused(tmp_path, text, message):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ReferenceError, match=message):
        parse_trajectory(f"csv:{f}")


def test_missing_csv_and_unknown_spec():
    with pytest.raises(ReferenceError, match="not found"):
        parse_trajectory("csv:/no/such/file.csv")
    with pytest.raises(ReferenceError, match="unknown trajectory"):
        parse_trajectory("spiral")


def test_jumps_is_seeded_starts_at_rest_and_respects_its_limits():
    a, b, c = (parse_trajectory("jumps", s) for s in (5, 5, 6))
    t = np.arange(0.0, 20.0, 0.004)
    xa = a.position_m(t)
    np.testing.assert_array_equal(xa, b.position_m(t))
    assert not np.allclose(xa, c.position_m(t))
    # A later query (asking past what was simulated) agrees with the first.
    np.testing.assert_array_equal(a.position_m(t[::7]), xa[::7])
    lim = references.MotionLimits()
    v = np.diff(xa, axis=0) / 0.004
    acc = np.linalg.norm(np.diff(v, axis=0), axis=1) / 0.004
    assert np.linalg.norm(v, axis=1).max() <= lim.speed_m_s * (1 + 1e-6)
    assert acc.max() <= lim.accel_m_s2 * (1 + 1e-6)
    # It rests at the start for one dwell, then reaches each drawn goal and dwells there.
    dwell = references.JUMPS_DWELL_S
    np.testing.assert_allclose(
        xa[t < dwell], np.broadcast_to(references.LISSAJOUS_CENTRE_M, (int(dwell / 0.004), 3))
    )
    for i, goal in enumerate(a.params["first_goals_m"][:3]):
        end = np.searchsorted(t, (i + 2) * dwell) - 1
        assert np.linalg.norm(xa[end] - goal) < 1e-3


def test_the_jumps_box_lies_inside_the_live_workspace():
    from itertools import product

    from drrl_core.operator import check_target

    for corner in product(*references.JUMPS_BOX_M):
        check_target(corner)


def test_hand_is_seeded_pauses_and_stays_in_the_drag_box():
    """``--trajectory hand``: a hand-like drag drawn from the seed, with rests between moves
    (the family the fused estimator is validated on beside the fast draws)."""
    from drrl_core.hand import BOX_M

    a, b, c = (parse_trajectory("hand", s) for s in (300, 300, 301))
    t = np.arange(0.0, 30.0, 0.004)
    xa = a.position_m(t)
    np.testing.assert_array_equal(xa, b.position_m(t))
    assert not np.allclose(xa, c.position_m(t))
    speed = np.linalg.norm(np.diff(xa, axis=0), axis=1) / 0.004
    assert 0.05 < speed.max() < 1.0  # a hand's moves, under the operator's 1 m/s limit
    moved = np.linalg.norm(xa[125:] - xa[:-125], axis=1)  # over each 0.5 s
    assert np.mean(moved < 0.005) > 0.2 and np.mean(moved > 0.05) > 0.1  # rests and moves
    box = np.asarray(BOX_M)
    assert np.all(xa >= box[:, 0] - 0.05) and np.all(xa <= box[:, 1] + 0.05)

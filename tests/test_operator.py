"""The operator's side: the workspace (the IK's reach and the live target's box) and the
live target generator."""

import math

import numpy as np
import pytest

from drrl_core import ik, references
from drrl_core.ik import LeaderIK
from drrl_core.operator import (
    LEADER_MODES,
    SHOULDER_M,
    START_TARGET_M,
    TARGET_LIMITS,
    WORKSPACE_WRIST_M,
    WRIST_ABOVE_TCP_M,
    WRIST_REACH_M,
    TargetGenerator,
    WorkspaceError,
    autopilot_paths,
    check_reachable,
    check_target,
    clamp_target,
)
from drrl_core.references import ReferenceError
from drrl_core.timing import CONTROL_PERIOD_S

DT = CONTROL_PERIOD_S


def test_workspace_check_and_clamp():
    check_target(START_TARGET_M)
    for bad, message in [
        ((0.4, 0.0, 2.0), "outside the workspace"),
        ((0.0, 0.05, 0.4), "base axis"),
        ((0.9, 0.0, 0.4), "reach"),
        ((math.nan, 0.0, 0.4), "finite"),
        ((0.4, 0.0), "shape"),
    ]:
        with pytest.raises(WorkspaceError, match=message):
            check_target(bad)
    for p in [(0.0, 0.0, 0.0), (3.0, 0.0, 3.0), (0.9, 0.5, -1.0), (math.inf, 0.0, 0.3)]:
        check_target(clamp_target(p))  # a clamped point is always accepted
    assert clamp_target((0.5, 0.1, 0.3)) == pytest.approx((0.5, 0.1, 0.3))  # inside: as is


@pytest.mark.parametrize(
    "p", [(0.2, 0.0, 0.3), (0.7, 0.0, 0.35), (0.0, 0.6, 0.3), (0.35, 0.35, 0.1), (0.3, 0.0, 0.8)]
)
def test_workspace_points_are_reachable_by_the_leader_ik(p):
    ik_ = LeaderIK()
    ik_.solve(np.array(p), iterations=300)
    assert np.linalg.norm(ik_.tcp_position() - np.array(p)) < 0.01


def test_the_live_box_lies_inside_the_ik_reach():
    # Every point the playground accepts passes the IK's own reachability check.
    rng = np.random.default_rng(0)
    pts = np.array([clamp_target(p) for p in rng.uniform([-1, -1, -0.5], [1, 1, 1.5], (500, 3))])
    check_reachable(np.zeros(len(pts)), pts)
    wrist = pts + np.array([0.0, 0.0, WRIST_ABOVE_TCP_M])
    assert np.linalg.norm(wrist - SHOULDER_M, axis=1).max() <= WORKSPACE_WRIST_M


def test_check_reachable_names_the_first_bad_point():
    t = np.array([0.0, 0.5, 1.0, 1.5])
    far_z = SHOULDER_M[2] - WRIST_ABOVE_TCP_M
    x = np.array([[0.4, 0.0, 0.4], [WRIST_REACH_M + 0.01, 0.0, far_z], [0.4, 0.0, -0.1],
                  [0.4, 0.0, 0.4]])  # fmt: skip
    with pytest.raises(ReferenceError) as e:
        check_reachable(t, x)
    assert str(e.value) == (
        "reference unreachable at t=0.500 s: point [0.87 , 0.   , 0.123] m is beyond the "
        "arm's reach"
    )
    with pytest.raises(ReferenceError, match=r"t=1.000 s: .* is below the base plane"):
        check_reachable(t[2:], x[2:])
    check_reachable(t[:1], x[:1])
    # Just inside the wrist reach passes.
    check_reachable(t[:1], np.array([[WRIST_REACH_M - 0.01, 0.0, far_z]]))


def test_the_ik_refuses_an_unreachable_reference_with_the_same_check():
    ref = references.Reference("far", lambda s: np.zeros(np.shape(s) + (3,)) + [1.2, 0.0, 0.4])
    with pytest.raises(ReferenceError, match="beyond the arm's reach"):
        ik.solve_path(ref, 10, DT)


def _motion(xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.diff(xs, axis=0) / DT
    return np.linalg.norm(v, axis=1), np.linalg.norm(np.diff(v, axis=0), axis=1) / DT


def test_a_dragged_jump_is_a_bounded_acceleration_reach_that_stops_at_the_goal():
    gen = TargetGenerator(START_TARGET_M, mode="drag")
    # (a reach at the start's azimuth: a turn about the base axis is capped below the speed
    # limit, DRAG_TURN_RAD_S, and tests/test_workspace.py checks that cap)
    gen.goal_m = np.array([0.62, 0.31, 0.15])
    xs = np.array([START_TARGET_M] + [gen(DT * k) for k in range(1, 1000)])
    speed, accel = _motion(xs)
    assert speed.max() == pytest.approx(TARGET_LIMITS.speed_m_s, rel=1e-6)  # it really cruises
    assert accel.max() <= TARGET_LIMITS.accel_m_s2 * (1 + 1e-6)  # never a velocity step
    assert speed[0] <= TARGET_LIMITS.accel_m_s2 * DT * (1 + 1e-6)
    # No overshoot past the goal, and it rests there.
    gap = np.linalg.norm(xs - gen.goal_m, axis=1)
    assert np.all(np.diff(gap) <= 1e-12) and gap[-1] < 1e-9
    assert np.allclose(gen(0.0), xs[-1])  # loop time going back: same place, at rest
    assert np.linalg.norm(gen(DT) - xs[-1]) < 1e-9


def test_switching_to_drag_keeps_the_target_where_it_is():
    gen = TargetGenerator(START_TARGET_M, mode="lissajous")
    for k in range(1, 600):
        x = gen(DT * k)
    gen.mode = "drag"
    assert np.allclose(gen.goal_m, x)
    assert np.linalg.norm(gen(DT * 600) - x) < 1e-9 + TARGET_LIMITS.speed_m_s * DT


def test_an_autopilot_path_within_the_limits_is_followed_exactly_once_eased_in():
    gen = TargetGenerator(START_TARGET_M, mode="circle")
    path = autopilot_paths()["circle"]
    xs = np.array([gen(DT * k) for k in range(1, 2000)])
    # After the 1 s ease-in the path parameter runs at unit rate: the target is on the path.
    s = gen._phase_s  # noqa: SLF001 - the generator's own clock
    assert np.linalg.norm(xs[-1] - path(s)) < 1e-3


def test_autopilot_eases_in_from_rest():
    gen = TargetGenerator(START_TARGET_M, mode="lissajous")
    xs = np.array([gen(DT * k) for k in range(1, 1000)])
    v = np.linalg.norm(np.diff(xs, axis=0), axis=1) / DT
    assert v[0] < 0.01 and v.max() > 0.3  # starts at rest, then really moves


def test_every_autopilot_path_stays_in_the_live_workspace():
    assert set(autopilot_paths()) == set(LEADER_MODES) - {"drag"}
    for path in autopilot_paths().values():
        for s in np.linspace(0.0, 20.0, 401):
            check_target(path(s))

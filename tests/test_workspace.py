"""The playground's live workspace (drrl_core.operator): a clamp that never refuses its own
output, a boundary the leader's IK reaches within its joint limits from any other point of
it (around the base, not through it), and drags out of it that reset no follower."""

import numpy as np
import pytest

from app.sim.runner import LiveRunner
from drrl_core import panda
from drrl_core.ik import LeaderIK
from drrl_core.operator import (
    CLAMP_MARGIN_M,
    DRAG_TURN_RAD_S,
    FRONT_X_M,
    START_TARGET_M,
    TargetGenerator,
    around_the_base,
    check_target,
    clamp_target,
    min_radius_m,
    workspace_violation,
)
from drrl_core.timing import CONTROL_PERIOD_S as DT

LO, HI = panda.JOINT_RANGE_RAD[:, 0], panda.JOINT_RANGE_RAD[:, 1]


def test_the_clamp_never_refuses_its_own_output():
    # Today's clamp put this one at 0.7000000000000001 m from the shoulder, and the range
    # check refused it ("beyond the workspace's reach of 0.7 m").
    check_target(clamp_target([1.5, 0.1, 0.4]))
    rng = np.random.default_rng(0)
    far = rng.uniform([-2, -2, -1], [2, 2, 2], (3000, 3))
    scale = rng.choice([1e-3, 1.0, 1e3], size=(3000, 1))
    for p in far * scale:
        c = clamp_target(p)
        check_target(c)
        assert workspace_violation(c, CLAMP_MARGIN_M / 4) == "", (p, c)


def test_the_clamp_keeps_inside_points_and_lands_near_the_boundary():
    for p in [(0.4, 0.2, 0.4), (0.5, -0.3, 0.2), (0.25, 0.1, 0.6)]:
        assert clamp_target(p).tolist() == list(p)
    rng = np.random.default_rng(1)
    for p in rng.uniform([-1.5, -1.5, -0.5], [1.5, 1.5, 1.5], (400, 3)):
        if workspace_violation(p):
            c = clamp_target(p)
            assert workspace_violation(c, 5e-3) != "", (p, c)  # on the boundary, not deep in
    assert clamp_target([np.nan, 0, 0]).tolist() == list(START_TARGET_M)


@pytest.mark.parametrize(
    "p, why",
    [
        ((-0.4, 0.0, 0.4), "behind the workspace's front"),
        ((-0.69, 0.0, 0.4), "behind"),  # where the old reach clamp put a long pull
        ((0.05, 0.3, 0.4), "behind"),
        ((0.25, 0.0, 0.1), "from the base axis"),  # folded over the base
        ((0.8, 0.0, 0.6), "beyond the workspace's reach"),
        ((0.4, 0.0, 0.9), "outside the workspace"),
    ],
)
def test_points_the_leader_cannot_hold_are_refused_by_name(p, why):
    with pytest.raises(ValueError, match=why):
        check_target(p)


def _boundary_points(n: int, seed: int) -> np.ndarray:
    """Points on the workspace's boundary: far points clamped (every face of it), and the
    corners a long pull reaches (behind the base, under it, above it)."""
    rng = np.random.default_rng(seed)
    pts = [clamp_target(p) for p in rng.uniform([-1.5, -1.5, -0.5], [1.5, 1.5, 1.5], (n, 3))]
    pts += [clamp_target(p) for p in [(-1, 0, 0.4), (0, 0, 0), (1.5, 0.1, 0.4), (0.2, 0, 2),
                                      (0, 1, 0.05), (0, -1, 0.05), (0.3, 0, 0.05)]]  # fmt: skip
    return np.array(pts)


def test_the_leader_reaches_the_boundary_within_its_joint_limits():
    """From one boundary point to the next, as a drag would go (the drag-mode generator and
    the leader's IK, two iterations a step): every point is reached within millimetres and
    no joint comes within 0.05 rad of its limit on the way (a jump across the front of the
    base goes around the base; through it, joint 2 and 4 met their stops)."""
    pts = _boundary_points(26, seed=1)
    for p in pts:
        assert workspace_violation(p, -1e-6) == "" and workspace_violation(p, 1e-2) != ""
    ik = LeaderIK()
    ik.reset()
    ik.solve(np.array(START_TARGET_M), iterations=200)
    gen = TargetGenerator(START_TARGET_M, mode="drag")
    k, worst, track = 0, np.inf, 0.0
    for p in pts:
        gen.goal_m = p
        settle = int(0.3 / DT)  # steps on, once the target is there
        for _ in range(int(6.0 / DT)):
            k += 1
            x = gen(k * DT)
            q = ik.solve(x)
            worst = min(worst, float(np.min(np.minimum(q - LO, HI - q))))
            track = max(track, float(np.linalg.norm(ik.tcp_position() - x)))
            settle -= np.linalg.norm(x - p) < 1e-6
            if settle <= 0:
                break
        miss = np.linalg.norm(ik.tcp_position() - p)
        assert miss < 8e-3, (p, miss)
    assert worst > 0.05, worst
    assert track < 10e-3, track


def test_a_reach_across_the_base_goes_around_it():
    a, b = np.array([0.12, 0.5, 0.15]), np.array([0.12, -0.5, 0.15])
    check_target(a)
    check_target(b)
    via = around_the_base(a, b)
    assert not np.allclose(via, b) and np.hypot(via[0], via[1]) > min_radius_m(via[2])
    assert via[0] >= FRONT_X_M
    gen = TargetGenerator(a, mode="drag")
    gen.goal_m = b
    xs = np.array([gen(DT * k) for k in range(1, 1000)])
    r = np.hypot(xs[:, 0], xs[:, 1])
    r_min = np.array([min_radius_m(z) for z in xs[:, 2]])
    assert np.all(r >= r_min - 0.02) and np.linalg.norm(xs[-1] - b) < 1e-6
    v = np.diff(xs, axis=0) / DT
    p = xs[:-1]
    turn = (p[:, 0] * v[:, 1] - p[:, 1] * v[:, 0]) / (p[:, 0] ** 2 + p[:, 1] ** 2)
    assert np.abs(turn).max() <= DRAG_TURN_RAD_S * 1.1  # joint 1 keeps within its speed
    # A reach that passes clear of the base is straight (the hand's drags are these).
    c = np.array([0.45, -0.2, 0.3])
    assert np.array_equal(around_the_base(np.array(START_TARGET_M), c), c)


def test_pulls_out_of_the_workspace_reset_no_follower():
    """The gizmo's long pulls, as the view clamps them (behind the base, under it, beyond
    the reach, across the base), with the default controller and delays: no follower
    diverges. A pull behind the base put the target at the old reach clamp, where the
    follower reset about twice a second."""
    runner = LiveRunner()
    try:
        for p in [(-1.2, 0.1, 0.4), (0.4, -2.0, 0.3), (0.0, 0.0, -1.0), (1.5, 0.1, 0.4),
                  (0.0, 1.5, 0.05), (0.3, 0.0, 2.0)]:  # fmt: skip
            runner.set_target(clamp_target(p))
            runner.step(int(2.0 / DT))
        assert runner.divergences == 0, runner.resets.last
        goal = clamp_target((0.3, 0.0, 2.0))
        assert np.linalg.norm(runner.snapshot().record.leader_x_m - goal) < 0.01
    finally:
        runner.stop()

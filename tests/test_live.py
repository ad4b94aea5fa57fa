import math

import numpy as np
import pytest

from app.live import (
    START_TARGET_M,
    LiveCfg,
    LiveRunner,
    TargetGenerator,
    WorkspaceError,
    check_target,
    clamp_target,
)
from drrl_core.controllers import controller_names
from drrl_core.ik import LeaderIK


@pytest.fixture
def runner():
    r = LiveRunner()
    yield r
    r.stop()


@pytest.mark.parametrize(
    "patch, message",
    [
        ({"controller": "nope"}, "unknown controller"),
        ({"state_delay_ms": [300, 100]}, "must not exceed"),
        ({"state_delay_ms": [-10, 100]}, "negative"),
        ({"state_delay_ms": [float("nan"), 100]}, "finite"),
        ({"state_delay_ms": [0, 2000]}, "1000"),
        ({"delay": "uniform:a:b"}, "must be a number"),
        ({"delay": "paper-var", "state_delay_ms": [0, 10]}, "not both"),
        ({"obs_delay_ms": -1}, "obs_delay_ms"),
        ({"action_delay_ms": float("nan")}, "action_delay_ms"),
        ({"loss": 1.0}, "loss"),
        ({"receiver": "oldest"}, "receiver"),
        ({"leader_mode": "spiral"}, "leader_mode"),
        ({"speed": 0}, "speed"),
        ({"colour": "red"}, "unknown config field"),
    ],
)
def test_bad_patches_are_refused_naming_the_problem(patch, message):
    with pytest.raises(ValueError, match=message):
        LiveCfg().patched(patch)


def test_state_delay_range_is_a_uniform_delay_and_zero_is_none():
    cfg = LiveCfg().patched({"state_delay_ms": [100, 300]})
    assert cfg.delay == "uniform:100:300"
    assert cfg.state_delay_ms == (100.0, 300.0) and cfg.delay_preset == "custom"
    assert LiveCfg().patched({"state_delay_ms": [0, 0]}).delay == "none"
    assert LiveCfg(delay="paper-low").state_delay_ms == (120.0, 160.0)
    assert LiveCfg(delay="normal:100:10").state_delay_ms is None


def test_workspace_check_and_clamp():
    check_target(START_TARGET_M)
    for bad, message in [
        ((0.4, 0.0, 2.0), "outside the workspace"),
        ((0.0, 0.05, 0.4), "base axis"),
        ((0.9, 0.0, 0.4), "reach"),
        ((math.nan, 0.0, 0.4), "finite"),
    ]:
        with pytest.raises(WorkspaceError, match=message):
            check_target(bad)
    for p in [(0.0, 0.0, 0.0), (3.0, 0.0, 3.0), (0.9, 0.5, -1.0)]:
        check_target(clamp_target(p))  # a clamped point is always accepted


@pytest.mark.parametrize(
    "p", [(0.2, 0.0, 0.3), (0.7, 0.0, 0.35), (0.0, 0.6, 0.3), (0.35, 0.35, 0.1), (0.3, 0.0, 0.8)]
)
def test_workspace_points_are_reachable_by_the_leader_ik(p):
    ik = LeaderIK()
    ik.solve(np.array(p), iterations=300)
    assert np.linalg.norm(ik.tcp_position() - np.array(p)) < 0.01


def test_target_generator_is_rate_limited_and_restarts_in_place():
    gen = TargetGenerator(START_TARGET_M, mode="drag")
    gen.goal_m = np.array(START_TARGET_M) + [0.0, 0.0, -0.3]
    x1 = gen(0.004)
    assert np.linalg.norm(x1 - START_TARGET_M) == pytest.approx(1.5 * 0.004)
    for k in range(2, 200):
        x = gen(0.004 * k)
    assert np.allclose(x, gen.goal_m)
    assert np.allclose(gen(0.0), x)  # loop time going back: same place


def test_autopilot_eases_in_from_rest():
    gen = TargetGenerator(START_TARGET_M, mode="lissajous")
    xs = np.array([gen(0.004 * k) for k in range(1, 1000)])
    v = np.linalg.norm(np.diff(xs, axis=0), axis=1) / 0.004
    assert v[0] < 0.01 and v.max() > 0.3  # starts at rest, then really moves


def test_runner_steps_and_reports(runner):
    runner.step(300)
    s = runner.snapshot()
    assert s.step == 300 and s.t_s == pytest.approx(1.2)
    assert np.all(np.isfinite(s.leader_q)) and s.error_m >= 0
    assert 0 < s.sample_age_ms <= 244  # paper-var, rounded up to 4 ms steps
    m = runner.metrics()
    assert m["samples"] == 300 and m["p95_error_m"] >= m["mean_error_m"] > 0


def test_apply_rebuilds_and_a_refused_patch_changes_nothing(runner):
    runner.step(50)
    before = runner.cfg
    loop = runner.loop
    with pytest.raises(ValueError):
        runner.apply({"controller": "oracle", "state_delay_ms": [500, 100]})
    assert runner.cfg == before and runner.loop is loop
    new = runner.apply({"controller": "oracle-ahead", "action_delay_ms": 80})
    assert runner.cfg == new and runner.loop is not loop
    assert runner.loop.leader.lookahead == runner.loop.cfg.action_delay_steps == 20
    runner.step(10)
    assert runner.snapshot().step == 60  # simulated time keeps counting across rebuilds


def test_speed_change_does_not_rebuild(runner):
    loop = runner.loop
    runner.apply({"speed": 2.0})
    assert runner.loop is loop and runner.target.speed == 2.0


def test_listeners_hear_accepted_changes_only(runner):
    seen = []
    runner.add_listener(lambda cfg: seen.append(cfg.controller))
    runner.apply({"controller": "hold"})
    with pytest.raises(ValueError):
        runner.apply({"controller": "nope"})
    assert seen == ["hold"]


def test_set_target_switches_to_drag_and_the_leader_follows(runner):
    goal = np.array([0.5, -0.15, 0.3])
    runner.set_target(goal)
    assert runner.cfg.leader_mode == "drag"
    runner.step(400)
    assert np.linalg.norm(runner.snapshot().leader_x_m - goal) < 0.01
    with pytest.raises(WorkspaceError):
        runner.set_target([5.0, 0.0, 0.0])
    assert np.allclose(runner.target.goal_m, goal)


def test_non_finite_state_resets_and_is_reported(runner):
    runner.step(20)
    runner.loop.data.qvel[:] = np.nan
    runner.step(1)
    assert runner.divergences == 1
    assert "non-finite" in runner.last_divergence["reason"]
    runner.step(20)
    s = runner.snapshot()
    assert np.all(np.isfinite(s.follower_q)) and runner.divergences == 1


def test_pd_diverges_and_keeps_running(runner):
    runner.apply({"controller": "pd"})
    runner.step(2500)  # pd has no follower-side predictor: BENCHMARK.md says it diverges
    assert runner.divergences >= 1 and runner.last_divergence["controller"] == "pd"
    assert np.all(np.isfinite(runner.snapshot().follower_q))


@pytest.mark.parametrize("name", controller_names())
def test_every_registered_controller_runs_live(runner, name):
    before = runner.cfg
    try:
        runner.apply({"controller": name})
    except ValueError as e:
        # A registered controller that cannot be built here (weights not shipped yet) is
        # refused like bad input, with the running loop untouched.
        assert "could not be built" in str(e) and runner.cfg == before
        pytest.skip(str(e))
    runner.step(100)
    assert np.all(np.isfinite(runner.snapshot().follower_q))


def test_realtime_thread_keeps_simulated_time_near_wall_time(runner):
    import time

    runner.start()
    time.sleep(1.0)
    runner.set_paused(True)
    k = runner.total_steps
    time.sleep(0.2)
    assert runner.total_steps - k <= 1  # paused means paused
    # Not a speed test: only that the thread steps at all, and is paced rather than flat out
    # (unpaced, a step costs under 1 ms: thousands of steps in this second).
    assert 0 < k < 400

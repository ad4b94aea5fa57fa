import time

import numpy as np
import pytest

from app.sim.runner import LiveRunner
from drrl_core.controllers import controller_names
from drrl_core.operator import WorkspaceError


@pytest.fixture
def runner():
    r = LiveRunner()
    yield r
    r.stop()


def test_runner_steps_and_reports(runner):
    runner.step(300)
    s = runner.snapshot()
    assert s.step == 300 and s.t_s == pytest.approx(1.2)
    assert np.all(np.isfinite(s.record.leader_q)) and s.record.error_m >= 0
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
    assert np.linalg.norm(runner.snapshot().record.leader_x_m - goal) < 0.01
    with pytest.raises(WorkspaceError):
        runner.set_target([5.0, 0.0, 0.0])
    assert np.allclose(runner.target.goal_m, goal)


def test_non_finite_state_resets_and_is_reported(runner):
    runner.step(20)
    runner.loop.data.qvel[:] = np.nan
    runner.step(1)
    assert runner.divergences == 1
    assert "non-finite" in runner.resets.last["reason"]
    runner.step(20)
    s = runner.snapshot()
    assert np.all(np.isfinite(s.record.follower_q)) and runner.divergences == 1


def test_pd_diverges_and_keeps_running(runner):
    runner.apply({"controller": "pd"})
    runner.step(2500)  # pd has no follower-side predictor: docs/benchmark.md says it diverges
    assert runner.divergences >= 1 and runner.resets.last["controller"] == "pd"
    assert np.all(np.isfinite(runner.snapshot().record.follower_q))
    n = runner.divergences
    assert runner.resets.run == n == runner.metrics()["divergences_by_controller"]["pd"]
    # Counted per run: a controller change clears the run's count, not the server's total.
    runner.apply({"controller": "oracle-ahead"})
    runner.step(500)
    s = runner.snapshot()
    assert s.run_divergences == 0 and s.divergences == n
    assert runner.metrics()["divergences_by_controller"] == {"pd": n}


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
    assert np.all(np.isfinite(runner.snapshot().record.follower_q))


def test_realtime_thread_keeps_simulated_time_near_wall_time(runner):
    runner.start()
    time.sleep(1.0)
    runner.set_paused(True)
    k = runner.total_steps
    time.sleep(0.2)
    assert runner.total_steps - k <= 1  # paused means paused
    # Not a speed test: only that the thread steps at all, and is paced rather than flat out
    # (unpaced, a step costs under 1 ms: thousands of steps in this second).
    assert 0 < k < 400


def test_agent_belief_tcps_are_the_forward_kinematics_of_its_joints(runner):
    from drrl_core.kinematics import TcpKinematics

    fk = TcpKinematics()
    s = runner.snapshot()  # at rest: the agent holds the leader's own state
    assert s.sample_age_ms == 0 and s.estimate_tcp_m is None
    assert np.linalg.norm(s.sample_tcp_m - s.record.leader_x_m) < 1e-6
    runner.step(100)
    s = runner.snapshot()
    assert s.sample_tcp_m == pytest.approx(fk.tcp_m(s.record.sample.q))
    est = runner.loop.controller.info.leader.q
    assert s.estimate_tcp_m == pytest.approx(fk.tcp_m(est))  # extrapolate has an estimate
    assert s.sample_age_ms == s.record.sample.age_steps * runner.period_s * 1000


def test_gains_and_predictor_reach_the_loop_and_the_agent(runner):
    loop = runner.loop
    runner.apply({"natural_freq_rad_s": 40.0, "follower_predictor": "none"})
    assert runner.loop is not loop
    assert runner.loop.cfg.natural_freq_rad_s == 40.0
    assert runner.loop.cfg.follower_predictor == "none"
    nominal = runner.loop.controller.cfg
    assert nominal.natural_freq_rad_s == 40.0 and nominal.follower_predictor is False


def test_start_and_stop_are_idempotent(runner):
    runner.start()
    runner.start()
    assert runner.running
    runner.stop()
    runner.stop()
    assert not runner.running
    k = runner.total_steps
    time.sleep(0.05)
    assert runner.total_steps == k


def test_slow_motion_runs_the_simulation_at_its_fraction_of_real_time(runner):
    import time

    with pytest.raises(ValueError, match="sim_speed"):
        runner.apply({"sim_speed": 2.0})
    loop = runner.loop
    runner.apply({"sim_speed": 0.25})
    assert runner.loop is loop  # in place: no rebuild, nothing reset
    runner.start()
    try:
        t0, w0 = runner.t_s, time.perf_counter()
        time.sleep(1.2)
        rate = (runner.t_s - t0) / (time.perf_counter() - w0)
    finally:
        runner.stop()
    # Never faster than a quarter of real time (a slow machine only lowers it); ignoring the
    # setting would give about 1.
    assert 0.05 < rate < 0.3
    assert runner.metrics()["sim_speed"] == 0.25


def test_an_injected_outage_stops_new_samples_for_its_window_then_clears(runner):
    runner.step(100)
    event = runner.inject_fault("outage:0:0.4")
    t0 = runner.t_s
    assert event["kind"] == "outage" and event["window_s"] == pytest.approx([t0, t0 + 0.4])
    ages = []
    for _ in range(100):  # 0.4 s: nothing gets through, the held sample only ages
        runner.step(1)
        ages.append(runner.snapshot().sample_age_ms)
    assert np.all(np.diff(ages[5:]) > 0)
    runner.step(150)  # packets flow again
    assert runner.snapshot().sample_age_ms < ages[-1]
    assert [f["spec"] for f in runner.metrics()["injected_faults"]] == ["outage:0:0.4"]
    runner.clear_faults()
    assert runner.metrics()["injected_faults"] == [] and not runner.loop.channel.faults
    with pytest.raises(ValueError, match="unknown fault"):
        runner.inject_fault("meteor:1")


def test_a_network_change_goes_on_with_the_run_and_a_gains_change_rebuilds(runner):
    """The delay, loss and receiver retune the running channel: the follower is not put
    back at rest, the history and the resets counted stay; other loop fields build a loop."""
    runner.step(100)
    loop, follower = runner.loop, runner.loop.data.qpos.copy()
    held = len(runner.history.ordered()[0])
    runner.apply({"delay": "constant:60", "loss": 0.1, "receiver": "newest"})
    assert runner.loop is loop and runner.loop.cfg == runner.cfg.loop
    assert np.array_equal(runner.loop.data.qpos, follower)
    runner.step(50)
    assert runner.loop.channel.cfg.receiver == "newest" and runner.loop.channel.cfg.loss == 0.1
    assert runner.snapshot().step == 150
    assert len(runner.history.ordered()[0]) == held + 50  # the charts keep the run's past
    runner.apply({"natural_freq_rad_s": 25.0})
    assert runner.loop is not loop

"""The simulation process: reads from the published state, changes as commands, clean stop."""

import inspect
import os
import signal
import time

import numpy as np
import pytest

from app.sim.config import LiveCfg
from app.sim.process import SimClient, SimProcessError
from app.sim.protocol import COMMANDS, PUBLISHED, Runner
from app.sim.realtime import CATCH_UP_S
from app.sim.runner import LiveRunner
from drrl_core.operator import WorkspaceError


@pytest.fixture(scope="module")
def sim():
    client = SimClient(LiveCfg(), viser_port=None)
    yield client
    client.stop()


def _wait(pred, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def _surface() -> set[str]:
    """The members :class:`Runner` declares: its attributes and its methods."""
    own = {n for n in vars(Runner) if not n.startswith("_")}
    return own | set(Runner.__annotations__)


def test_the_client_and_the_runner_expose_the_same_surface(sim):
    surface = _surface()
    assert set(COMMANDS) <= surface and set(PUBLISHED) <= surface
    runner = LiveRunner()
    try:
        for name in sorted(surface):
            assert hasattr(runner, name), f"LiveRunner lacks {name}"
            assert hasattr(sim, name), f"SimClient lacks {name}"
            want = getattr(Runner, name, None)
            if callable(want):  # a method: its parameters first on both sides, then defaults
                params = list(inspect.signature(want).parameters)[1:]
                for side in (runner, sim):
                    got = inspect.signature(getattr(side, name)).parameters
                    extra = [p.default for n, p in got.items() if n not in params]
                    assert list(got)[: len(params)] == params, (type(side).__name__, name)
                    assert inspect.Parameter.empty not in extra, (type(side).__name__, name)
        for name in PUBLISHED:  # the client's reading is the child's runner's value
            assert type(getattr(sim, name)) is type(getattr(runner, name)), name
    finally:
        runner.stop()


def test_reads_come_from_the_running_child(sim):
    assert sim.pid != os.getpid() and sim.running
    k0 = sim.total_steps
    _wait(lambda: sim.total_steps > k0 + 50)  # the child steps on its own
    snap = sim.snapshot()
    assert snap.step >= k0 and np.isfinite(snap.record.error_m)
    assert set(sim.metrics()) >= {"mean_error_m", "realtime_factor", "steps"}
    t, e, a, ce, fault = sim.chart_data(max_points=50)
    assert len(t) == len(e) == len(a) == len(ce) <= 50
    assert np.isnan(ce).all()  # no compare follower: its error column is empty


def test_a_step_count_carries_the_childs_time_of_it(sim):
    """``steps_stamp`` is when the child read its count, on the clock both processes share:
    never in the parent's future, and two readings give the loop's own rate (the loop keeps
    real time within its catch-up, so not far above 1 over a second)."""
    k0, t0 = sim.steps_stamp
    assert t0 <= time.perf_counter()
    time.sleep(1.0)
    _wait(lambda: sim.steps_stamp[0] > k0)
    k1, t1 = sim.steps_stamp
    assert t0 < t1 <= time.perf_counter()
    assert 0 < (k1 - k0) * sim.period_s / (t1 - t0) <= 1.0 + CATCH_UP_S / (t1 - t0) + 0.05


def test_a_change_is_in_the_answer_and_in_the_next_read(sim):
    cfg = sim.apply({"controller": "hold", "loss": 0.1})
    assert cfg.controller == "hold" and cfg.loop.loss == 0.1
    assert sim.cfg == cfg  # not the state from before the change
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        sim.apply({"controller": "nope"})
    assert sim.cfg.controller == "hold"  # a refused change leaves everything as it was
    with pytest.raises(WorkspaceError, match="reach"):
        sim.set_target([2.0, 0.0, 0.4])
    p = sim.set_target([0.45, 0.1, 0.35])
    np.testing.assert_allclose(p, [0.45, 0.1, 0.35])
    assert sim.cfg.leader_mode == "drag"


def test_pause_and_step(sim):
    sim.set_paused(True)
    assert sim.paused
    # The step in progress at the pause publishes its state after the call returns (seen
    # under load): read the count once that has arrived.
    time.sleep(0.3)
    k = sim.total_steps
    time.sleep(0.3)
    assert sim.total_steps == k  # paused: no steps
    sim.step(25)
    assert sim.total_steps == k + 25 and sim.snapshot().step == k + 25
    sim.set_paused(False)
    _wait(lambda: sim.total_steps > k + 100)


def test_stop_leaves_no_process_and_a_dead_child_is_reported():
    client = SimClient(LiveCfg(), viser_port=None)
    pid = client.pid
    os.kill(pid, signal.SIGKILL)
    _wait(lambda: not client.running)
    with pytest.raises(SimProcessError, match="not running"):
        client.apply({"loss": 0.2})
    client.stop()
    client = SimClient(LiveCfg(), viser_port=None)
    pid = client.pid
    client.stop()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # gone (reaped)
    client.stop()  # twice is harmless


def test_a_child_that_cannot_start_names_the_reason(monkeypatch):
    bad = LiveCfg.__new__(LiveCfg)  # bypasses validation: the child's LiveRunner refuses it
    object.__setattr__(bad, "controller", "no-such-controller")
    with pytest.raises(SimProcessError, match="could not start"):
        SimClient(bad, viser_port=None, start_timeout_s=60)


def test_a_state_published_before_a_change_never_undoes_its_answer():
    """The publisher may read the state just before a command changes it and deliver it
    after the command's answer: the client keeps the newer by number."""
    import threading

    client = object.__new__(SimClient)  # no child process: only the merge of states
    client._state_lock, client._state = threading.Lock(), {"seq": 0, "cfg": "old", "paused": 0}
    client._merge({"seq": 2, "cfg": "new"})  # the command's answer
    client._merge({"seq": 1, "cfg": "old", "paused": 1})  # read before it, arriving after
    assert client._state == {"seq": 2, "cfg": "new", "paused": 0}
    client._merge({"seq": 3, "paused": 1})  # a later publish (without the statistics)
    assert client._state == {"seq": 3, "cfg": "new", "paused": 1}


def test_the_child_prints_nothing_on_standard_output(capfd):
    """viser's banner and its "Server stopped" go to standard error: a command's standard
    output stays its own (``drrl bench --serve``'s JSON alone, read by scripts)."""
    from app.devtools import free_port

    client = SimClient(LiveCfg(), viser_port=free_port())
    try:
        _wait(lambda: client.total_steps > 0)
    finally:
        client.stop()
    out, err = capfd.readouterr()
    assert out == "" and "viser" in err

"""The view's lag probe (app.view.lag) against stand-in clients whose answers are scripted:
viser's ``local_storage.get_item`` is the round trip it times."""

import threading
import time

import pytest

from app.view.lag import ViewLag


class _Storage:
    def __init__(self, answer_after_s: float = 0.0, error: type[Exception] | None = None,
                 gate: threading.Event | None = None):  # fmt: skip
        self.answer_after_s, self.error, self.gate = answer_after_s, error, gate
        self.asked = 0

    def get_item(self, key: str, timeout: float | None = None):
        self.asked += 1
        if self.gate is not None:
            self.gate.wait()
        time.sleep(self.answer_after_s)
        if self.error is not None:
            raise self.error("scripted")
        return None


class _Client:
    def __init__(self, storage: _Storage):
        self.local_storage = storage


class _Server:
    def __init__(self, *storages: _Storage):
        self.clients = {i: _Client(s) for i, s in enumerate(storages)}

    def get_clients(self):
        return self.clients


def test_no_client_no_lag():
    lag = ViewLag(_Server())
    assert lag.probe_once() == 0.0 and lag.lag_s == 0.0 and lag.pending_s == 0.0


def test_the_slowest_client_sets_the_lag_and_a_gone_one_is_skipped():
    quick, slow = _Storage(0.0), _Storage(0.15)
    gone = _Storage(0.5, error=RuntimeError)  # disconnected mid-probe: not a lagging view
    lag = ViewLag(_Server(quick, gone, slow))
    worst = lag.probe_once()
    assert 0.15 <= worst < 0.5
    assert lag.lag_s == worst and lag.pending_s == 0.0
    assert quick.asked == slow.asked == gone.asked == 1


def test_a_client_past_the_timeout_counts_as_that_far_behind():
    stuck = _Storage(0.2, error=TimeoutError)
    lag = ViewLag(_Server(stuck), timeout_s=0.2)
    assert lag.probe_once() >= 0.2


def test_a_probe_in_flight_ages_and_counts_as_lag_until_answered():
    gate = threading.Event()
    lag = ViewLag(_Server(_Storage(gate=gate)), every_s=0.05)
    lag.start()
    try:
        time.sleep(0.3)  # the first probe waits on the gate
        pending = lag.pending_s
        assert pending >= 0.25 and lag.lag_s >= pending
        gate.set()
        deadline = time.monotonic() + 5
        while lag.probes < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert lag.probes >= 2 and lag.pending_s < 0.25
    finally:
        gate.set()
        lag.stop()


def test_bad_periods_are_refused_by_name():
    with pytest.raises(ValueError, match="every_s"):
        ViewLag(_Server(), every_s=0.0)
    with pytest.raises(ValueError, match="timeout_s"):
        ViewLag(_Server(), timeout_s=-1.0)

"""The delay view (app/sim/network.py): the configured age distribution, the held ages' histogram
and the packet timeline, checked against the channel itself and through the runner."""

import numpy as np
import pytest

from app.sim.config import LiveCfg
from app.sim.network import TIMELINE_S, age_histogram, staircase, timeline
from app.sim.runner import LiveRunner
from drrl_core.channel import ChannelCfg, StateChannel, parse_delay
from drrl_core.timing import CONTROL_PERIOD_S as DT


def _channel_ages(spec: str, receiver: str = "resample", steps: int = 40_000, loss=0.0):
    ch = StateChannel(ChannelCfg(delay=spec, receiver=receiver, loss=loss))
    ch.reset(np.zeros(7), seed=1)
    return np.array([ch.step(np.zeros(7), np.zeros(7)).age_steps for _ in range(steps)])[100:]


@pytest.mark.parametrize("spec", ["paper-var", "paper-low", "uniform:3:9", "normal:30:20",
                                  "constant:50", "none"])  # fmt: skip
def test_the_configured_distribution_is_what_the_paper_receiver_holds(spec):
    """Under ``resample`` without loss the held age is one draw per step, rounded up: its
    histogram must match the configured masses (to sampling noise)."""
    d = parse_delay(spec)
    j, p = d.step_masses(DT)
    assert p.sum() == pytest.approx(1.0) and (p >= 0).all()
    ages = _channel_ages(spec)
    h = age_histogram(ages, d, DT)
    assert np.abs(h["held"] - h["configured"]).max() < 0.012
    assert h["held_mean_ms"] == pytest.approx(h["configured_mean_ms"], abs=1.5)


def test_newest_holds_younger_and_loss_older_samples_than_the_per_packet_delay():
    d = parse_delay("paper-var")
    conf = age_histogram(np.array([0]), d, DT)["configured_mean_ms"]
    newest = age_histogram(_channel_ages("paper-var", "newest", 10_000), d, DT)
    lossy = age_histogram(_channel_ages("paper-var", loss=0.5, steps=10_000), d, DT)
    assert newest["held_mean_ms"] < 0.7 * conf  # the newest of several packets in flight
    assert lossy["held_mean_ms"] > conf + 2  # a lost draw keeps the older sample


def test_bins_cover_every_age_seen_and_stay_few():
    d = parse_delay("paper-high")
    ages = np.array([50, 55, 800])  # an outage held a sample for 3.2 s
    h = age_histogram(ages, d, DT)
    assert len(h["edges_ms"]) - 1 <= 40 and h["edges_ms"][-1] >= 800 * DT * 1000
    assert h["held"].sum() == pytest.approx(1.0) and h["configured"].sum() == pytest.approx(1.0)
    x, y = staircase(h["edges_ms"], h["held"])
    assert len(x) == len(y) == 2 * len(h["held"]) and (np.diff(x) >= 0).all()


def test_the_timeline_is_relative_to_now_and_sorted_by_send_time():
    t = np.array([1.0, 1.004, 1.008])
    out = timeline(t, np.array([-10, -30, 0]), np.array([0, 0, 20]),
                   np.array([False, True, False]), now_s=1.008, period_s=DT)  # fmt: skip
    assert out["sent_s"] == pytest.approx([-0.124, -0.048, 0.0])  # sorted
    assert out["arrival_s"] == pytest.approx([-0.004, -0.008, 0.08])
    assert out["lost"].tolist() == [True, False, False]
    assert out["in_flight"] == 1 and out["lost_fraction"] == pytest.approx(1 / 3)


def test_the_runner_logs_every_step_packet_and_marks_faults():
    r = LiveRunner(LiveCfg(controller="hold").patched({"receiver": "newest", "loss": 0.1}))
    r.step(300)
    r.inject_fault("outage:0:0.4")
    r.step(200)
    nw = r.network()
    pk = nw["packets"]
    assert len(pk["sent_s"]) == int(round(TIMELINE_S / DT))
    assert pk["in_flight"] > 0 and 0.05 < pk["lost_fraction"] < 0.5
    # Under newest, each step sends one packet: send times are the steps themselves.
    assert np.diff(pk["sent_s"]) == pytest.approx(np.full(len(pk["sent_s"]) - 1, DT))
    # Packets sent from the injection on (step 300) that would arrive in the 0.4 s outage
    # are lost (the ones already in flight were sent before it existed).
    last = r.loop.step_index - 1  # "now" is the step just run
    arrive_step = np.rint(pk["arrival_s"] / DT).astype(int) + last
    sent_step = np.rint(pk["sent_s"] / DT).astype(int) + last
    in_outage = (arrive_step >= 300) & (arrive_step < 400) & (sent_step >= 300)
    assert in_outage.sum() > 50 and pk["lost"][in_outage].all()
    h = nw["histogram"]
    beyond = h["edges_ms"][:-1] > 300  # the outage held a sample past the 240 ms of U(40, 240)
    assert h["held"][beyond].sum() > 0.02 and h["configured"][beyond].sum() == 0
    # The charts mark the outage's steps, and only those (a 0.4 s band).
    t, e, a, ce, fault = r.chart_data(max_points=10_000)
    assert fault.sum() == 100 and np.all(np.diff(np.nonzero(fault)[0]) == 1)
    assert nw["receiver"] == "newest" and nw["configured"] == "U(40, 240) ms"

import math

import numpy as np
import pytest

from drrl_core.channel import (
    ChannelCfg,
    DelayLine,
    DelaySpecError,
    StateChannel,
    delay_steps,
    parse_delay,
)
from drrl_core.timing import CONTROL_PERIOD_S as DT


def run_ages(delay, receiver="resample", steps=20000, loss=0.0, seed=0):
    ch = StateChannel(ChannelCfg(delay=delay, receiver=receiver, loss=loss))
    ch.reset(np.zeros(7), seed=seed)
    ages, sent = [], []
    for k in range(steps):
        r = ch.step(np.full(7, float(k)), np.zeros(7))
        if r.sent_step >= 0:
            assert r.q[0] == r.sent_step  # the state held is the one sent at sent_step
        ages.append(r.age_steps)
        sent.append(r.sent_step)
    return np.array(ages), np.array(sent)


@pytest.mark.parametrize(
    "spec, kind",
    [
        ("paper-low", "uniform"),
        ("paper-high", "uniform"),
        ("paper-var", "uniform"),
        ("none", "constant"),
        ("constant:50", "constant"),
        ("uniform:10:20", "uniform"),
        ("normal:100:20", "normal"),
    ],
)
def test_every_delay_spec_parses(spec, kind):
    assert parse_delay(spec).kind == kind


@pytest.mark.parametrize(
    "spec, message",
    [
        ("uniform:200:100", "must not exceed"),
        ("constant:-5", "negative"),
        ("uniform:a:5", "must be a number"),
        ("normal:nan:1", "finite"),
        ("trace:/no/such/trace.txt", "not found"),
        ("gauss:1", "unknown delay spec"),
    ],
)
def test_bad_delay_specs_are_refused(spec, message):
    with pytest.raises(DelaySpecError, match=message):
        parse_delay(spec)


def test_rounding_is_up_never_down():
    assert delay_steps(50.0, 0.004) == 13
    assert delay_steps(52.0, 0.004) == 13
    assert delay_steps(52.1, 0.004) == 14
    assert delay_steps(0.0, 0.004) == 0


def test_paper_var_sample_age_statistics_per_receiver():
    resample, _ = run_ages("paper-var", "resample")
    newest, _ = run_ages("paper-var", "newest")
    # U(40, 240): the paper's resample holds a sample of mean age ~140 ms; a packet network
    # keeping the newest arrival holds much fresher samples (~70 ms).
    assert np.mean(resample[500:]) * 4 == pytest.approx(142, abs=3)
    assert 60 < np.mean(newest[500:]) * 4 < 80
    # ceil(d / 4 ms) for d in (40, 240] ms: 11 to 60 steps.
    assert resample[100:].min() == 11 and resample[100:].max() == 60
    # Under resample ages can go backwards; under newest the held send time never decreases.
    _, sent_newest = run_ages("paper-var", "newest")
    assert np.all(np.diff(sent_newest) >= 0)


def test_constant_and_none_delays_are_exact():
    ages, _ = run_ages("constant:50", steps=200)
    assert np.all(ages[20:] == 13)
    ages, _ = run_ages("none", steps=50)
    assert np.all(ages == 0)


def test_normal_is_clipped_at_zero():
    ages, _ = run_ages("normal:0:50", steps=2000)
    assert ages.min() == 0 and ages.mean() > 2


def test_trace_is_used_in_order_and_cycled(tmp_path):
    f = tmp_path / "trace.csv"
    f.write_text("delay_ms\n4\n8\n12\n")
    spec = parse_delay(f"trace:{f}")
    assert spec.trace_ms == (4.0, 8.0, 12.0)
    ages, _ = run_ages(f"trace:{f}", steps=30)
    np.testing.assert_array_equal(ages[3:9], [1, 2, 3, 1, 2, 3])
    bad = tmp_path / "bad.txt"
    bad.write_text("4\n-3\n")
    with pytest.raises(DelaySpecError, match="finite and >= 0"):
        parse_delay(f"trace:{bad}")


def test_deterministic_for_a_seed():
    a, _ = run_ages("paper-var", steps=500, seed=7)
    b, _ = run_ages("paper-var", steps=500, seed=7)
    c, _ = run_ages("paper-var", steps=500, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_loss_makes_samples_older():
    clean, _ = run_ages("constant:40", "newest", steps=5000)
    lossy, _ = run_ages("constant:40", "newest", steps=5000, loss=0.5)
    assert lossy.mean() > clean.mean() + 0.5
    with pytest.raises(ValueError, match="loss"):
        ChannelCfg(loss=1.5)
    with pytest.raises(ValueError, match="receiver"):
        ChannelCfg(receiver="latest")


def test_start_state_is_prefilled():
    ch = StateChannel(ChannelCfg(delay="constant:100"))
    q0 = np.arange(7.0)
    ch.reset(q0, seed=0)
    r = ch.step(q0 + 1, np.zeros(7))
    np.testing.assert_array_equal(r.q, q0)


def test_delay_line():
    line = DelayLine(3, np.zeros(2))
    out = [line.push(np.full(2, float(i)))[0] for i in range(1, 7)]
    assert out == [0, 0, 0, 1, 2, 3]
    assert DelayLine(0, np.zeros(1)).push(np.ones(1))[0] == 1.0


@pytest.mark.parametrize("receiver", ["resample", "newest"])
def test_the_packet_log_explains_every_sample_held(receiver):
    """The timeline's packets (``last_packet``) are the ones the agent's samples came from:
    under ``newest`` the held sample is the newest packet arrived by then; under
    ``resample`` the draw that was not lost is the sample held at that step."""
    from drrl_core.faults import parse_fault

    ch = StateChannel(ChannelCfg(delay="paper-var", receiver=receiver, loss=0.2,
                                 faults=("outage:1:0.4",)))  # fmt: skip
    assert parse_fault("outage:1:0.4").window_s == (1.0, 1.4)
    ch.reset(np.zeros(7), seed=3)
    packets, held = [], []
    for k in range(800):
        r = ch.step(np.full(7, float(k)), np.zeros(7))
        packets.append(ch.last_packet)
        held.append(r.sent_step)
    lost = np.array([p.lost for p in packets])
    assert 0.15 < lost.mean() < 0.35  # the 20 % loss and the 0.4 s outage
    for k, p in enumerate(packets):
        if receiver == "newest":
            assert p.sent_step == k and 10 <= p.arrival_step - k <= 60  # U(40, 240) ms
            arrived = [q.sent_step for q in packets[: k + 1]
                       if not q.lost and q.arrival_step <= k]  # fmt: skip
            assert held[k] == max(arrived, default=-1)
        else:
            assert p.arrival_step == k and 10 <= k - p.sent_step <= 60
            if not p.lost:
                assert held[k] == max(p.sent_step, -1)
            else:
                assert held[k] == held[k - 1]  # a lost draw keeps the old sample
    # Nothing gets through the outage (steps 250 to 349).
    if receiver == "resample":
        assert all(p.lost for p in packets[250:350])
    else:
        assert all(p.lost for p in packets if 250 <= p.arrival_step < 350)


def test_exact_masses_of_a_uniform_and_a_clipped_normal():
    j, p = parse_delay("uniform:42:50").step_masses(DT)
    # (40, 44] holds 42..44 (2 ms of 8), (44, 48] 4 ms, (48, 52] 2 ms.
    assert j.tolist() == [11, 12, 13] and p == pytest.approx([0.25, 0.5, 0.25])
    j, p = parse_delay("normal:10:20").step_masses(DT)
    phi = 0.5 * (1 + math.erf((0 - 10) / (20 * math.sqrt(2))))
    assert j[0] == 0 and p[0] == pytest.approx(phi, rel=1e-6)  # everything clipped to 0 ms


def test_a_trace_gives_its_own_frequencies(tmp_path):
    f = tmp_path / "d.csv"
    f.write_text("10\n10\n30\n100\n")
    j, p = parse_delay(f"trace:{f}").step_masses(DT)
    assert j.tolist() == [3, 8, 25] and p == pytest.approx([0.5, 0.25, 0.25])


@pytest.mark.parametrize("receiver", ["resample", "newest"])
def test_a_retune_changes_the_packets_sent_from_then_on(receiver):
    """New network conditions mid-run: every packet sent after the retune follows them;
    under ``newest`` a packet already in flight still arrives when it was due."""
    ch = StateChannel(ChannelCfg(delay="constant:100", receiver=receiver))
    ch.reset(np.zeros(7), seed=0)
    for k in range(60):
        ch.step(np.full(7, k, float), np.zeros(7))
    ch.retune(ChannelCfg(delay="constant:20", receiver=receiver))
    ages = []
    for k in range(60, 120):
        out = ch.step(np.full(7, k, float), np.zeros(7))
        assert ch.last_packet.arrival_step - ch.last_packet.sent_step == 5
        ages.append(out.age_steps)
    assert ages[-1] == 5  # 20 ms
    if receiver == "newest":
        # The packets sent at 40-59 (100 ms, arriving at 65-84) came in behind fresher ones:
        # the agent held the newest it had, never an older one.
        assert all(a <= 25 for a in ages) and ages[0] == 25
    with pytest.raises(ValueError, match="period_s"):
        ch.retune(ChannelCfg(delay="constant:20", receiver=receiver, period_s=0.002))


def test_a_retune_takes_the_new_loss_and_receiver():
    ch = StateChannel(ChannelCfg(delay="constant:200", receiver="newest"))
    ch.reset(np.zeros(7), seed=0)
    for k in range(30):
        ch.step(np.full(7, k, float), np.zeros(7))
        assert not ch.last_packet.lost
    ch.retune(ChannelCfg(delay="constant:200", receiver="resample", loss=0.5))
    lost = []
    for k in range(30, 430):
        ch.step(np.full(7, k, float), np.zeros(7))
        lost.append(ch.last_packet.lost)
        assert ch.last_packet.arrival_step == k  # resample's packet: this step's draw
    assert 0.4 < np.mean(lost) < 0.6

import numpy as np
import pytest

from app.devtools.cli import main
from drrl_core.channel import ChannelCfg, StateChannel
from drrl_core.evaluate import simulate
from drrl_core.faults import FaultSpecError, parse_fault, recovery_time_s
from drrl_core.loop import LoopCfg


def ages(delay, receiver, faults, steps=1500, seed=0):
    ch = StateChannel(ChannelCfg(delay=delay, receiver=receiver, faults=tuple(faults)))
    ch.reset(np.zeros(7), seed)
    return np.array([ch.step(np.full(7, k), np.zeros(7)).age_steps for k in range(steps)])


@pytest.mark.parametrize("receiver", ["resample", "newest"])
def test_outage_delivers_nothing_and_the_channel_recovers(receiver):
    a = ages("constant:20", receiver, ["outage:2:1"])
    k0, k1 = 500, 750  # 2 s and 3 s at 4 ms
    # During the outage the held sample only gets older, one step per step.
    assert np.all(np.diff(a[k0 + 5 : k1]) == 1)
    assert a[k1 - 1] >= 250
    assert np.all(a[k1 + 10 : k1 + 100] == 5)  # back to the constant 20 ms = 5 steps
    clean = ages("constant:20", receiver, [])
    np.testing.assert_array_equal(a[:k0], clean[:k0])


def test_burst_loses_about_p_of_the_window():
    a = ages("constant:0", "newest", ["burst:1:2:0.5"], steps=1000)
    window = a[250:750]
    assert 0.3 < np.mean(window > 0) < 0.7  # a stale sample held where packets were lost
    assert np.all(a[800:] == 0)


def test_spike_delays_a_fraction_of_packets():
    a = ages("constant:0", "resample", ["spike:0.1:400"], steps=4000)
    frac = np.mean(a[200:] == 100)
    assert 0.07 < frac < 0.13


def test_faults_do_not_change_the_clean_draws():
    base = ages("paper-var", "resample", [])
    burst = ages("paper-var", "resample", ["burst:5:1:0.5"])
    np.testing.assert_array_equal(base[:1250], burst[:1250])


@pytest.mark.parametrize(
    "spec, message",
    [
        ("outage:1", "unknown fault"),
        ("burst:1:2:1.5", "P must be in"),
        ("spike:x:1", "number"),
        ("outage:-1:2", "T must be in"),
        ("flood:1:2", "unknown fault"),
    ],
)
def test_bad_fault_specs(spec, message):
    with pytest.raises(FaultSpecError, match=message):
        parse_fault(spec)


def test_recovery_time_by_hand():
    e = np.full(2000, 0.001)
    e[1000:1300] = 0.2  # the fault hurts until step 1300 (the window ends at step 1250)
    assert recovery_time_s(e, 0.004, [(4.0, 5.0)]) == pytest.approx(50 * 0.004)
    assert recovery_time_s(e, 0.004, []) is None
    e[1300:] = 0.2
    assert recovery_time_s(e, 0.004, [(4.0, 5.0)]) is None


@pytest.mark.parametrize("controller", ["hold", "extrapolate"])
def test_estimators_ride_out_a_2s_outage(controller, lissajous_path_10s):
    cfg = LoopCfg(delay="paper-var", faults=("outage:3:2",))
    res = simulate(controller, cfg, lissajous_path_10s, 2500, seed=0)
    assert not res.metrics["diverged"]
    assert res.metrics["recovery_s"] is not None and res.metrics["recovery_s"] < 2.0


def test_eval_fault_flag(tmp_path, capsys):
    out = tmp_path / "f"
    assert main(["eval", "--controller", "hold", "--delay", "paper-low", "--seeds", "3",
                 "--duration", "3", "--fault", "outage:1:0.5", "--out", str(out),
                 "--no-plots"]) == 0  # fmt: skip
    assert "recovery_s" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["eval", "--fault", "outage:x:1", "--duration", "1", "--out", str(out)])
    assert "T must be a number" in capsys.readouterr().err


def test_active_marks_the_windows_and_spikes_without_drawing():
    from drrl_core.faults import FaultSchedule

    fs = FaultSchedule(("outage:1:0.5", "burst:3:1:0.2"), 0.004)
    state = fs.rng.bit_generator.state
    marks = [fs.active(k) for k in range(1500)]
    assert fs.rng.bit_generator.state == state  # a mark draws nothing: decisions unchanged
    on = np.nonzero(marks)[0]
    assert on.tolist() == list(range(250, 375)) + list(range(750, 1000))
    fs.add(parse_fault("spike:0.1:300"))
    assert fs.active(0) and fs.active(1499)  # a spike acts until cleared
    fs.clear_added()
    assert not fs.active(0)

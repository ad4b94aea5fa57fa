"""A/B on one packet stream: the compare follower of drrl_core.loop and the runner's use of it."""

import numpy as np
import pytest

from app.sim.runner import LiveRunner
from drrl_core.controllers import AgentContext, make_controller
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, TeleopLoop


def _loop(cfg, path, name="extrapolate"):
    return TeleopLoop(cfg, make_controller(name, AgentContext.for_loop(cfg)), PathLeader(path))


def test_a_compare_follower_with_the_same_controller_is_the_main_follower(lissajous_path_10s):
    # Fed the same samples (one channel realisation), the same plant and the same start, a
    # twin of the main controller must move exactly as the main follower does.
    cfg = LoopCfg(delay="paper-var", plant="torque-noise:0.2")
    loop = _loop(cfg, lissajous_path_10s)
    loop.attach_compare(make_controller("extrapolate", AgentContext.for_loop(cfg)))
    for _ in range(400):
        rec = loop.step()
        c = loop.compare_record
        assert np.array_equal(c.follower_q, rec.follower_q) and c.error_m == rec.error_m
    assert loop.timing_s["compare"] > 0


def test_the_compare_follower_leaves_the_main_one_bit_identical(lissajous_path_10s):
    cfg = LoopCfg(delay="paper-high")
    alone, ab = _loop(cfg, lissajous_path_10s), _loop(cfg, lissajous_path_10s)
    ab.attach_compare(make_controller("hold", AgentContext.for_loop(cfg)))
    for _ in range(300):
        a, b = alone.step(), ab.step()
        assert np.array_equal(a.follower_q, b.follower_q) and a.error_m == b.error_m
    # A different controller on the same stream moves differently (and holds the sample).
    assert not np.allclose(ab.compare_record.follower_q, b.follower_q)


def test_a_compare_follower_attached_mid_run_starts_at_rest_on_its_own_clock(
    lissajous_path_10s,
):
    cfg = LoopCfg(delay="paper-var")
    loop = _loop(cfg, lissajous_path_10s)
    for _ in range(600):
        loop.step()
    loop.attach_compare(make_controller("oracle-ahead", AgentContext.for_loop(cfg)))
    c = loop.compare
    assert c.start_step == 600
    assert np.array_equal(c.data.qpos, lissajous_path_10s.q[600]) and not c.data.qvel.any()
    for _ in range(500):
        loop.step()
    # The oracle reads the truth through the shifted clock: it tracks within a few mm.
    assert loop.compare_record.error_m < 0.01 and not loop.compare_record.diverged


def test_runner_compare_is_validated_and_does_not_touch_the_main_follower():
    r = LiveRunner()
    try:
        r.step(100)
        loop, q = r.loop, r.loop.data.qpos.copy()
        with pytest.raises(ValueError, match="compare.*unknown controller 'nope'"):
            r.apply({"compare": "nope"})
        assert r.cfg.compare is None and r.loop.compare is None
        r.apply({"compare": "hold"})
        assert r.loop is loop and np.array_equal(r.loop.data.qpos, q)  # no rebuild
        r.step(50)
        s = r.snapshot()
        assert s.compare["controller"] == "hold" and s.compare["error_m"] >= 0
        assert r.metrics()["compare_mean_error_m"] is not None
        assert np.isfinite(r.chart_data()[3]).sum() == 50  # the steps it ran
        # A network change keeps both followers running; a rebuild keeps compare on.
        r.apply({"delay": "paper-low"})
        assert r.loop is loop and r.loop.compare.name == "hold"
        r.apply({"natural_freq_rad_s": 25.0})
        assert r.loop is not loop and r.loop.compare.name == "hold"
        r.apply({"compare": None})
        assert r.loop.compare is None and r.snapshot().compare is None
    finally:
        r.stop()


def test_a_diverging_compare_follower_resets_alone_and_is_counted_apart():
    r = LiveRunner()
    try:
        r.apply({"compare": "pd"})  # pd has no follower-side predictor: it diverges
        r.step(2500)
        assert r.compare_resets.total >= 1 and r.compare_resets.run >= 1
        assert r.divergences == 0  # the main follower (extrapolate) was never reset
        assert r.compare_resets.last["controller"] == "pd"
        m = r.metrics()
        assert m["compare_divergences"] == r.compare_resets.total and m["divergences"] == 0
        assert r.snapshot().compare["divergences"] == r.compare_resets.run
        # Its own failure too: a controller that raises is a divergence of that follower.
        r.loop.compare.data.qvel[:] = np.nan
        n = r.compare_resets.total
        r.step(2)
        assert r.compare_resets.total == n + 1 and r.divergences == 0
    finally:
        r.stop()

import numpy as np
import pytest

from drrl_core import panda
from drrl_core.channel import Received
from drrl_core.controllers import (
    AgentContext,
    AgentObservation,
    NominalCfg,
    UnknownControllerError,
    controller_names,
    make_controller,
)
from drrl_core.evaluate import simulate
from drrl_core.loop import LoopCfg


def obs_at_rest(q, step=0):
    s = Received(q.copy(), np.zeros(7), -1, step + 1, False)
    return AgentObservation(step, s, q.copy(), np.zeros(7))


def test_at_rest_on_target_the_torque_is_gravity():
    q = panda.HOME_Q_RAD
    agent = make_controller("hold", AgentContext(NominalCfg()))
    tau0 = agent.reset(q)
    tau = agent.act(obs_at_rest(q))
    np.testing.assert_allclose(tau, tau0, atol=1e-9)
    np.testing.assert_allclose(tau, agent.dyn.gravity(q), atol=1e-9)


def test_gains_follow_the_natural_frequency_and_torque_is_clipped():
    cfg = NominalCfg(natural_freq_rad_s=30.0)
    assert cfg.kp == 900.0 and cfg.kd == 60.0
    agent = make_controller("pd", AgentContext(cfg))
    q = panda.HOME_Q_RAD
    agent.reset(q)
    o = obs_at_rest(q)
    o.sample.q[:] = q + 2.0  # a huge error
    tau = agent.act(o)
    assert np.all(np.abs(tau) <= panda.TORQUE_LIMIT_NM + 1e-12)
    assert np.any(np.abs(tau) == panda.TORQUE_LIMIT_NM)
    with pytest.raises(ValueError):
        NominalCfg(natural_freq_rad_s=-1)


def test_unknown_controller_is_refused_with_the_registered_names():
    with pytest.raises(UnknownControllerError, match="registered: pd"):
        make_controller("nope", AgentContext(NominalCfg()))


@pytest.mark.parametrize("name", controller_names())
def test_every_controller_runs_5s_without_nan(name, lissajous_path_10s):
    res = simulate(name, LoopCfg(delay="paper-var"), lissajous_path_10s, 1250, seed=0)
    assert np.all(np.isfinite(res.trace.error_m))
    assert np.all(np.isfinite(res.trace.follower_x_m))
    if name != "pd":  # the paper's vanilla baseline diverges here (see README)
        assert not res.metrics["diverged"], res.diverged_reason
        assert res.metrics["steps"] == 1250


def test_probe_reports_a_controller_whose_weights_fail(tmp_path):
    from drrl_core.controllers import REGISTRY, probe_controllers, register
    from drrl_core.evaluate import EvalCfg
    from drrl_core.policy_io import load_policy

    bad = tmp_path / "truncated.pt"
    bad.write_bytes(b"\x80\x02trunc")

    @register("test-broken", "a controller whose weights file is corrupt")
    def _broken(ctx):
        load_policy(bad, 3, 1)

    try:
        ok, failed = probe_controllers(["hold", "test-broken"])
        assert ok == ["hold"]
        assert "truncated.pt" in failed["test-broken"]
        with pytest.raises(ValueError, match="cannot build test-broken: .*truncated.pt"):
            EvalCfg(controllers=("hold", "test-broken"))
    finally:
        del REGISTRY["test-broken"]

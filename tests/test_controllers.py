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
def test_every_controller_runs_3s_without_nan(name, lissajous_path_10s):
    # (3 s: past the ramp-in and the first re-anchors; the tables run every one for 50 s)
    res = simulate(name, LoopCfg(delay="paper-var"), lissajous_path_10s, 750, seed=0)
    assert np.all(np.isfinite(res.trace.error_m))
    assert np.all(np.isfinite(res.trace.follower_x_m))
    if name != "pd":  # the paper's vanilla baseline diverges here (see README)
        assert not res.metrics["diverged"], res.diverged_reason
        assert res.metrics["steps"] == 750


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
            EvalCfg(controllers=("hold", "test-broken")).check()
    finally:
        del REGISTRY["test-broken"]


def test_a_deployed_controller_needs_no_training_stack(tmp_path):
    """``drrl eval --controller drrl pmdc`` builds and runs the learned controllers without
    importing gymnasium or Stable-Baselines3 (a fresh interpreter: this one imported them)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from app.devtools.cli import main\n"
        "main(['eval', '--controller', 'drrl', 'pmdc', 'drrl-nominal', '--delay', 'paper-var',"
        " '--seeds', '0', '--duration', '0.2', '--no-plots', '--out', sys.argv[1]])\n"
        "bad = [m for m in ('gymnasium', 'stable_baselines3') if m in sys.modules]\n"
        "print('IMPORTED', bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "IMPORTED []" in out.stdout, out.stdout
    assert (tmp_path / "results.json").is_file()


def test_with_the_true_leader_the_friction_feed_forward_removes_most_of_the_error():
    """Known answer: with the true leader state the paper's law is left with the Coulomb
    friction it does not model (about 1.4 mm on a slow circle); fed forward, the same law
    tracks to a few hundredths of a millimetre. What is left above ``oracle-ahead-ff`` on
    such a path is the estimator's."""
    from drrl_core import evaluate as ev
    from drrl_core.channel import parse_delay

    cfg = LoopCfg(delay=parse_delay("paper-var"))
    steps = 1500
    path = ev.PathCache().get("circle:0.1:0.2", 0, steps, cfg.period_s)[0]
    err = {c: simulate(c, cfg, path, steps, 0).metrics["mean_m"]
           for c in ("oracle-ahead", "oracle-ahead-ff")}  # fmt: skip
    assert err["oracle-ahead"] > 5e-4
    assert err["oracle-ahead-ff"] < 0.1 * err["oracle-ahead"]

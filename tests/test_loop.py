import numpy as np
import pytest

from drrl_core.controllers import AgentContext, NominalCfg, make_controller
from drrl_core.evaluate import simulate
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, TeleopLoop


def test_start_at_rest_in_the_leader_start(lissajous_path_10s):
    cfg = LoopCfg()
    loop = TeleopLoop(
        cfg,
        make_controller("oracle-ahead", AgentContext.for_loop(cfg)),
        PathLeader(lissajous_path_10s),
    )
    r = loop.step()
    np.testing.assert_allclose(r.follower_q, lissajous_path_10s.q[0])
    assert np.all(r.follower_qd == 0) and r.error_m < 1e-3


def test_torque_acts_after_the_action_delay(lissajous_path_10s):
    """A command sent at step k reaches the follower at step k + 13 (50 ms rounded up)."""

    class Kick:
        name = "kick"
        info = type("I", (), {"timing_s": {}})()

        def __init__(self, inner):
            self.inner = inner

        def reset(self, q0):
            return self.inner.reset(q0)

        def act(self, obs):
            tau = self.inner.act(obs)
            return tau + (np.array([20.0, 0, 0, 0, 0, 0, 0]) if obs.step == 5 else 0)

    cfg = LoopCfg(delay="none")
    loop = TeleopLoop(
        cfg,
        Kick(make_controller("hold", AgentContext.for_loop(cfg))),
        PathLeader(lissajous_path_10s),
    )
    applied = []
    for _ in range(25):
        loop.step()
        applied.append(loop.data.ctrl[0])
    jumps = np.nonzero(np.abs(np.diff(applied)) > 10)[0] + 1
    assert jumps[0] == 5 + cfg.action_delay_steps


def test_oracle_ahead_with_the_predictor_tracks_within_millimetres(lissajous_path_10s):
    res = simulate("oracle-ahead", LoopCfg(delay="paper-high"), lissajous_path_10s, 2500, 0)
    assert not res.metrics["diverged"]
    assert res.metrics["mean_m"] < 0.004


def test_without_the_follower_predictor_even_the_oracle_diverges(lissajous_path_10s):
    """docs/benchmark.md's finding: a 104 ms old follower state destabilises the arm."""
    cfg = LoopCfg(delay="paper-low", follower_predictor="none")
    res = simulate("oracle-ahead", cfg, lissajous_path_10s, 2500, 0)
    assert res.metrics["diverged"]


def test_with_only_the_action_delay_low_gains_survive_without_the_predictor(lissajous_path_10s):
    cfg = LoopCfg(
        delay="paper-low", obs_delay_ms=0, follower_predictor="none", natural_freq_rad_s=10.0
    )
    res = simulate("oracle-ahead", cfg, lissajous_path_10s, 2500, 0)
    assert not res.metrics["diverged"]


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"physics_dt_s": 0.003}, "physics_dt_s"),
        ({"obs_delay_ms": -1}, "obs_delay_ms"),
        ({"follower_predictor": "kalman"}, "follower_predictor"),
        ({"delay": "uniform:5:1"}, "LO"),
        ({"action_delay_ms": float("nan")}, "action_delay_ms"),
    ],
)
def test_bad_loop_settings_are_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        LoopCfg(**kw)


def test_agent_context_builds_the_nominal_cfg():
    ctx = AgentContext.for_loop(
        LoopCfg(obs_delay_ms=20, action_delay_ms=10, follower_predictor="none")
    )
    assert isinstance(ctx, AgentContext) and isinstance(ctx.nominal, NominalCfg)
    assert ctx.nominal.obs_delay_steps == 5 and ctx.nominal.action_delay_steps == 3
    assert not ctx.nominal.follower_predictor

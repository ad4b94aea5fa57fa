"""The follower-side predictor's torques through the actuator lag the adaptive cancel reads."""

from dataclasses import replace

import numpy as np
import pytest

from drrl_core import evaluate as ev
from drrl_core.channel import parse_delay
from drrl_core.controllers import AgentContext
from drrl_core.controllers.lag_replay import LaggedReplay
from drrl_core.controllers.residual import LEARNED_RESIDUAL, ResidualAgent, agent_dynamics
from drrl_core.estimators.simple import OracleEstimator
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, TeleopLoop
from drrl_core.plants import PlantEffects, parse_plant


def test_the_replay_applies_what_the_plants_lagged_actuators_apply():
    """Known answer: at each control period's end, the replay's torque is the simulated
    plant's own lagged actuator torque (the lag's exact discretisation, whatever the
    number of physics steps in a period)."""
    cfg = LoopCfg()
    rng = np.random.default_rng(3)
    tau0 = rng.normal(size=7)
    plant = PlantEffects(parse_plant("torque-lag:12").draw(), cfg.physics_dt_s, seed=0, dof=7)
    plant.reset(tau0)
    replay = LaggedReplay(26, cfg.period_s)
    replay.reset(tau0)
    for _ in range(60):
        cmd = rng.normal(scale=5.0, size=7)
        for _ in range(cfg.substeps):
            applied = plant.actuate(cmd)
        replay.push(cmd, 0.012)
        np.testing.assert_allclose(replay.torques_nm[-1], applied, rtol=0, atol=1e-12)
    assert replay.torques_nm.shape == (26, 7)


def test_without_a_lag_the_replay_is_the_commands():
    replay = LaggedReplay(3, 0.004)
    replay.reset(np.zeros(2))
    for k in range(1, 5):
        replay.push(np.full(2, float(k)), 0.0)
    np.testing.assert_array_equal(replay.torques_nm, [[2.0, 2.0], [3.0, 3.0], [4.0, 4.0]])


@pytest.mark.parametrize(("kw", "field"), [({"horizon_steps": 0}, "horizon_steps"),
                                           ({"period_s": 0.0}, "period_s"),
                                           ({"period_s": float("nan")}, "period_s")])  # fmt: skip
def test_bad_arguments_name_the_field(kw, field):
    args = {"horizon_steps": 26, "period_s": 0.004, **kw}
    with pytest.raises(ValueError, match=field):
        LaggedReplay(**args)


def _lagged_run(replay_lag: bool, steps: int = 1750):
    """``drrl-nominal-adapt``'s design on a 12 ms actuator lag, twice the training range's,
    under the paper's variable delay, channel seed 1, on the true leader state when the
    torque acts (no estimator's error to hide the lag's)."""
    rcfg = replace(LEARNED_RESIDUAL, replay_lag=replay_lag)
    cfg = LoopCfg(delay=parse_delay("paper-var"), plant=parse_plant("torque-lag:12"))
    ctx = AgentContext.for_loop(cfg)
    agent = ResidualAgent("t", OracleEstimator(ahead=True), ctx.nominal,
                          agent_dynamics(ctx, rcfg), rcfg)  # fmt: skip
    path = ev.PathCache().get("lissajous", 0, steps + 50, cfg.period_s)[0]
    loop = TeleopLoop(cfg, agent, PathLeader(path))
    loop.reset(1)
    err = []
    for _ in range(steps):
        r = loop.step()
        err.append(r.error_m)
        if r.diverged:
            break
    return agent, loop, np.asarray(err)


def test_the_predictor_replays_the_lag_read_and_the_loop_holds():
    """With the lag read replayed, the predictor follows the lagged arm: the lag reads as
    the plant's (not what the predictor still misses of it) and the loop holds; replayed
    as instant, the same run oscillates."""
    agent, loop, err = _lagged_run(True)
    assert not loop.diverged
    assert 0.6 < agent.adaptive.lag < 1.5  # units of 10 ms; the plant's 12 ms
    _, loop_off, err_off = _lagged_run(False)
    assert loop_off.diverged or err_off[500:].mean() > 2.0 * err[500:].mean()

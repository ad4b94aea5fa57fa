"""The gated cancel's weight (:mod:`drrl_core.controllers.prediction_gate`) on known answers,
and the gated cancel in the loop on a plant the adaptive cancel misreads."""

import numpy as np
import pytest

from drrl_core.controllers import AgentContext, make_controller
from drrl_core.controllers.prediction_gate import PredictionGate
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, TeleopLoop

N_COLS, N_J, H = 4, 7, 5


def _run_gate(truth_gain: np.ndarray, steps: int = 2000, seed: int = 0) -> np.ndarray:
    """A basis that moves, a fixed reading, and a disturbance whose change is
    ``truth_gain`` times the change the reading predicts (per joint)."""
    rng = np.random.default_rng(seed)
    gate = PredictionGate(H)
    gate.reset(N_J)
    theta = rng.normal(size=N_COLS)
    for k in range(steps):
        yf = np.sin(0.01 * k + np.arange(N_COLS * N_J).reshape(N_COLS, N_J))
        gate.update(truth_gain * (yf.T @ theta) + 3.0, yf, theta)
    return gate.weight


def test_the_weight_is_one_where_the_reading_predicts_the_change_and_zero_where_it_does_not():
    gain = np.array([1.0, 0.0, -1.0, 0.5, 1.0, 0.0, 2.0])
    w = _run_gate(gain)
    # (a constant offset in -d_hat has no change: it does not count)
    np.testing.assert_allclose(w, [1.0, 0.0, 0.0, 0.5, 1.0, 0.0, 1.0], atol=0.02)


def test_an_arm_at_rest_keeps_the_weight_at_zero():
    gate = PredictionGate(H)
    gate.reset(N_J)
    yf, theta = np.ones((N_COLS, N_J)), np.ones(N_COLS)
    for _ in range(500):
        gate.update(yf.T @ theta, yf, theta)
    np.testing.assert_array_equal(gate.weight, 0.0)


def test_a_non_finite_estimate_does_not_stick():
    gate = PredictionGate(1)
    gate.reset(2)
    theta = np.ones(1)
    for k in range(300):
        yf = np.array([[np.sin(0.05 * k), np.cos(0.05 * k)]])
        gate.update(yf.T @ theta, yf, theta)
    before = gate.weight.copy()
    gate.update(np.array([np.nan, 1.0]), np.array([[np.inf, 0.0]]), theta)
    np.testing.assert_array_equal(gate.weight, before)
    assert np.all(before > 0.95)


@pytest.mark.slow
def test_on_a_tilted_base_the_gated_cancel_beats_the_adaptive_cancel(lissajous_path_10s):
    """`tilt:3` is outside the adaptive cancel's basis: its misreading of the tilt as payload
    and friction adds error, which the gate stops adding (`paper-var`, seed 0, 8 s)."""
    err = {}
    for name in ("drrl-nominal-adapt", "drrl-nominal-gated"):
        cfg = LoopCfg(plant="tilt:3", delay="paper-var")
        agent = make_controller(name, AgentContext.for_loop(cfg))
        loop = TeleopLoop(cfg, agent, PathLeader(lissajous_path_10s))
        loop.reset(0)
        e = [loop.step().error_m for _ in range(2000)]
        err[name] = float(np.mean(e[500:]))
        if name == "drrl-nominal-gated":
            assert np.all(agent.gate.weight[:6] < 0.5)
    assert err["drrl-nominal-gated"] < 0.75 * err["drrl-nominal-adapt"]


def test_the_gate_action_is_a_share_of_the_step_to_the_gated_cancel():
    """``action='gate'``: the share is the action clipped to [0, 1] (a negative action is the
    adaptive cancel, never past it), times the step, within the bound."""
    from drrl_core.controllers.residual_cfg import GATE_RESIDUAL

    step = np.array([1.0, -2.0, 0.5, 10.0, 0.2, -0.2])
    out = GATE_RESIDUAL.residual_nm(np.array([0.5, 1.0, -0.7, 1.0, 2.0, 0.0]), gate_step_nm=step)
    assert out[:6] == pytest.approx([0.5, -2.0, 0.0, 3.0, 0.2, 0.0])  # J4 at its 3 Nm bound
    assert out[6] == 0.0 and GATE_RESIDUAL.obs_dim == 18 and GATE_RESIDUAL.act_dim == 6
    assert GATE_RESIDUAL.action_obs_columns == ()
    from dataclasses import replace

    with pytest.raises(ValueError, match="action 'gate' steps from the adaptive cancel"):
        replace(GATE_RESIDUAL, cancel="dob")
    with pytest.raises(ValueError, match="give cancel_bound_nm"):
        replace(GATE_RESIDUAL, cancel_bound_nm=None)
    with pytest.raises(ValueError, match="observation must be one of"):
        replace(GATE_RESIDUAL, observation="all")


@pytest.mark.slow
def test_a_share_of_one_is_the_gated_cancel_and_zero_the_adaptive(lissajous_path_10s):
    """On `tilt:3`, an agent on :data:`GATE_RESIDUAL` whose policy holds a share of 0
    commands what `drrl-nominal-adapt` does, step for step; a share of 1 tracks as
    `drrl-nominal-gated` does (within 5 % over 2-8 s: the adaptive cancel's own update sees
    the step as the learned part, not as cancel, so the two are not identical), a third of
    the adaptive cancel's error below it."""
    from drrl_core.controllers.residual import ResidualAgent, agent_dynamics, make_estimator
    from drrl_core.controllers.residual_cfg import GATE_RESIDUAL

    cfg = LoopCfg(plant="tilt:3", delay="paper-var")
    err = {}
    for share, rival in ((0.0, "drrl-nominal-adapt"), (1.0, "drrl-nominal-gated")):
        ctx = AgentContext.for_loop(cfg)
        agent = ResidualAgent("gate", make_estimator("lstm", ctx), ctx.nominal,
                              agent_dynamics(ctx, GATE_RESIDUAL), GATE_RESIDUAL,
                              lambda _obs, s=share: np.full(6, s))  # fmt: skip
        other = make_controller(rival, AgentContext.for_loop(cfg))
        loops = [TeleopLoop(cfg, a, PathLeader(lissajous_path_10s)) for a in (agent, other)]
        for loop in loops:
            loop.reset(0)
        gap, e = 0.0, {share: [], rival: []}
        for k in range(2000):
            for name, loop in zip((share, rival), loops, strict=True):
                r = loop.step()
                if k >= 500:
                    e[name].append(r.error_m)
            gap = max(gap, float(np.max(np.abs(agent.last_residual_nm - other.last_residual_nm))))
        err.update({k: float(np.mean(v)) for k, v in e.items()})
        if share == 0.0:
            assert gap < 1e-9, gap
    assert abs(err[1.0] - err["drrl-nominal-gated"]) < 0.05 * err["drrl-nominal-gated"], err
    assert err[1.0] < 0.75 * err[0.0], err


def test_the_step_memory_is_the_mean_size_of_the_step_over_its_time_constant():
    """``remember``: a first-order mean of |step| (2 s), a non-finite step skipped; the
    ``gate-memory`` observation is the gate's 18 numbers and that memory on joints 1-6."""
    from drrl_core.controllers.residual_cfg import GATE_MEMORY_RESIDUAL

    gate = PredictionGate(H)
    gate.reset(N_J)
    step = np.array([0.5, -0.5, 0.1, -1.0, 0.0, 0.2])
    for _ in range(int(gate.STEP_MEMORY_STEPS)):  # one time constant: 1 - 1/e of the way
        gate.remember(step)
    np.testing.assert_allclose(gate.step_memory_nm[:6], (1 - np.exp(-1)) * np.abs(step), rtol=1e-3)
    assert gate.step_memory_nm[6] == 0.0  # (joint 7 has no step)
    before = gate.step_memory_nm.copy()
    gate.remember(np.full(6, np.nan))
    np.testing.assert_array_equal(gate.step_memory_nm, before)
    for _ in range(10 * int(gate.STEP_MEMORY_STEPS)):  # a sign that flips: its size stays
        step = -step
        gate.remember(step)
    np.testing.assert_allclose(gate.step_memory_nm[:6], np.abs(step), rtol=1e-3)
    assert GATE_MEMORY_RESIDUAL.obs_dim == 24 and GATE_MEMORY_RESIDUAL.action_obs_columns == ()


@pytest.mark.slow
def test_the_memory_observation_carries_the_agents_step_memory(lissajous_path_10s):
    from drrl_core.controllers.residual import ResidualAgent, agent_dynamics, make_estimator
    from drrl_core.controllers.residual_cfg import GATE_MEMORY_RESIDUAL, GATE_RESIDUAL

    cfg = LoopCfg(plant="tilt:3", delay="paper-var")
    seen = {}
    for rcfg in (GATE_RESIDUAL, GATE_MEMORY_RESIDUAL):
        ctx = AgentContext.for_loop(cfg)
        obs = []
        agent = ResidualAgent("gate", make_estimator("lstm", ctx), ctx.nominal,
                              agent_dynamics(ctx, rcfg), rcfg,
                              lambda o, got=obs: got.append(o) or np.zeros(6))  # fmt: skip
        loop = TeleopLoop(cfg, agent, PathLeader(lissajous_path_10s))
        loop.reset(0)
        for _ in range(1000):
            loop.step()
        seen[rcfg.observation] = (np.asarray(obs), agent.gate.step_memory_nm[:6].copy())
    plain, (mem, memory_nm) = seen["gate"][0], seen["gate-memory"]
    assert plain.shape[1] == 18 and mem.shape[1] == 24
    np.testing.assert_allclose(mem[:, :18], plain, atol=1e-6)  # the memory changes nothing else
    np.testing.assert_allclose(mem[-1, 18:], 0.2 * memory_nm, rtol=1e-5)  # (0.2 per Nm)
    assert memory_nm.max() > 0.1  # a tilted base: the step is large
    assert not np.any(seen["gate"][1])  # the plain gate keeps no memory

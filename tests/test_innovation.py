"""The follower-side predictor's innovation and its disturbance estimate."""

import numpy as np
import pytest

from drrl_core import evaluate as ev
from drrl_core.channel import parse_delay
from drrl_core.controllers import AgentContext
from drrl_core.controllers.innovation import InnovationTracker
from drrl_core.controllers.residual import (
    MISMATCH_RESIDUAL,
    ResidualAgent,
    agent_dynamics,
    make_estimator,
)
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, TeleopLoop
from drrl_core.plants import parse_plant


def _run(plant: str, steps: int = 400, cancel: bool = False, rcfg=MISMATCH_RESIDUAL,
         path_spec: str = "circle:0.001:0.02"):  # fmt: skip
    """An extrapolate-based residual agent on ``plant`` with a zero policy (with ``cancel``,
    its residual is minus the disturbance estimate), at rest unless ``path_spec`` moves it;
    returns it and the loop after ``steps``."""
    from dataclasses import replace

    if not cancel:
        rcfg = replace(rcfg, cancel_bound_nm=None)
    cfg = LoopCfg(delay=parse_delay("constant:40"), plant=parse_plant(plant))
    ctx = AgentContext.for_loop(cfg)
    agent = ResidualAgent("t", make_estimator("extrapolate", ctx), ctx.nominal,
                          agent_dynamics(ctx, rcfg), rcfg)  # fmt: skip
    path = ev.PathCache().get(path_spec, 0, steps + 50, cfg.period_s)[0]
    loop = TeleopLoop(cfg, agent, PathLeader(path))
    loop.reset(0)
    for _ in range(steps):
        loop.step()
    return agent, loop


def test_nominal_plant_has_no_disturbance_and_a_payload_shows_as_its_gravity():
    agent, _ = _run("nominal")
    assert np.max(np.abs(agent.innovation.d_hat_nm)) < 0.2  # Nm: the model is the plant's
    agent, loop = _run("payload:1.0")
    d_hat = agent.innovation.d_hat_nm
    # The payload's gravity torque at the arm's pose, from the agent's model with and
    # without 1 kg at the tool: what d_hat estimates (the arm holds still).
    q = loop.data.qpos.copy()
    jac = np.zeros((3, loop.model.nv))
    import mujoco

    mujoco.mj_jacSite(loop.model, loop.data, jac, None, loop._site)
    expected = -jac.T @ np.array([0.0, 0.0, -9.81 * 1.0])  # what the arm must add
    assert np.all(np.isfinite(q))
    assert np.linalg.norm(expected[:4]) > 2.0  # a real load on the shoulder and elbow
    np.testing.assert_allclose(-d_hat[:4], expected[:4], atol=0.25 * np.abs(expected[:4]).max())


def test_the_estimate_holds_whatever_the_residual_does():
    """With the residual not replayed, d_hat = M dqd / T - r_bar stays the plant's
    disturbance while the residual cancels it (no loop through its own output)."""
    free, free_loop = _run("payload:1.0")
    agent, loop = _run("payload:1.0", cancel=True)
    # (within 20 %: the free arm sags into a pose where the payload pulls a little less)
    np.testing.assert_allclose(agent.innovation.d_hat_nm[:4], free.innovation.d_hat_nm[:4],
                               rtol=0.2, atol=0.1)  # fmt: skip
    assert np.abs(agent.last_residual_nm[:4]).max() > 2.0  # it did act
    # ... and the sag the payload caused is gone (the tool error at rest).
    assert loop.error_sum_m < 0.5 * free_loop.error_sum_m


def test_tracker_alignment_by_hand():
    """The observation of step k meets the prediction made horizon steps earlier."""
    from drrl_core.dynamics import ArmDynamics

    dyn = ArmDynamics()
    tr = InnovationTracker(dyn, horizon_steps=3, period_s=0.004, filter_steps=0.0)
    q0 = np.zeros(7)
    tr.reset(q0)
    for k in range(3):
        tr.observe(q0, np.zeros(7))
        tr.predicted(q0 + k, np.full(7, float(k)), np.zeros(7))
    assert np.all(tr.innovation_q == 0)  # nothing predicted for these instants yet
    tr.observe(q0 + 0.5, np.full(7, 0.5))  # meets the prediction of step 0
    np.testing.assert_allclose(tr.innovation_q, 0.5)
    np.testing.assert_allclose(tr.d_hat_nm, dyn.mass_matrix(q0 + 0.5) @ np.full(7, 0.5 / 0.012))
    with pytest.raises(ValueError, match="horizon"):
        InnovationTracker(dyn, horizon_steps=0, period_s=0.004)


def test_a_replayed_residual_biases_the_predictor():
    """Replayed, a residual that cancels the payload is rolled out as if it moved the arm:
    the law then tracks a follower that is not where it predicts."""
    from dataclasses import replace

    _, kept_out = _run("payload:1.0", cancel=True)
    _, replayed = _run("payload:1.0", cancel=True,
                       rcfg=replace(MISMATCH_RESIDUAL, replay_residual=True))  # fmt: skip
    assert kept_out.error_sum_m < 0.5 * replayed.error_sum_m


def test_the_adaptive_cancel_reads_a_payload_and_a_heavier_arm_by_their_size():
    """Known answers: at rest a 1 kg payload reads as theta ~ (1, 0, .) and 20 % more link
    mass as (., 0.2, .); fed forward, the sag is gone. (At rest both are gravity: the two
    columns are nearly parallel, so part of a payload may read as link mass; the torque is
    what counts.)"""
    from drrl_core.controllers.residual import LEARNED_RESIDUAL
    from drrl_core.controllers.teacher import MismatchTeacher

    free, free_loop = _run("payload:1.0")
    agent, loop = _run("payload:1.0", cancel=True, rcfg=LEARNED_RESIDUAL)
    assert agent.adaptive.theta[0] == pytest.approx(1.0, abs=0.15)
    assert abs(agent.adaptive.theta[1]) < 0.06
    want = MismatchTeacher(loop.plant_params, agent.dyn).for_agent(agent)
    np.testing.assert_allclose(agent.adaptive.torque_nm()[:4], want[:4], atol=0.3)
    assert loop.error_sum_m < 0.3 * free_loop.error_sum_m
    heavy, _ = _run("mass:1.2", cancel=True, rcfg=LEARNED_RESIDUAL)
    assert heavy.adaptive.theta[1] == pytest.approx(0.2, abs=0.03)
    assert heavy.adaptive.theta[0] < 0.1


def _moving(plant: str, **rcfg_fields):
    """The adaptive cancel of ``drrl-nominal-adapt``'s design (with ``rcfg_fields``) after
    6 s of a 0.5 Hz circle: motion that excites friction and lag."""
    from dataclasses import replace

    from drrl_core.controllers.residual import LEARNED_RESIDUAL

    rcfg = replace(LEARNED_RESIDUAL, **rcfg_fields)
    agent, _ = _run(plant, 1500, cancel=True, rcfg=rcfg, path_spec="circle:0.15:0.5")
    return agent.adaptive


def test_the_adaptive_cancel_reads_an_actuator_lag_as_a_lag_not_as_friction():
    """Known answers: a 5 ms lag reads as about 5 ms and leaves the friction reading at the
    model's; doubled friction reads as friction and no lag. (Without the lag's column a 5 ms
    lag read as -0.09 of the model's friction.)"""
    lag = _moving("torque-lag:5")
    assert 0.3 < lag.lag < 0.8  # units of 10 ms (the prior shrinks it a little)
    assert abs(lag.theta[2]) < 0.1  # (Coulomb; the viscous column takes some of the lag)
    rough = _moving("friction:2")
    assert rough.theta[2] > 0.2
    nominal = _moving("nominal")
    assert abs(nominal.theta[2]) < 0.05 and nominal.lag < 0.2
    assert rough.lag < nominal.lag + 0.03  # friction adds no lag to the start's reading


def test_the_adaptive_cancel_reads_coulomb_and_viscous_friction_apart():
    """Known answers of the least squares (theta = payload, mass, Coulomb, viscous; each
    scale - 1; the viscous column's prior off): doubled friction reads (1, 1), doubled
    Coulomb friction alone (1, 0), tripled viscous friction alone (0, 2). The wrist roll,
    which the cancel does not drive, stalls under a doubled friction, so the basis's sliding
    friction is not what its plant applies: read with the other six joints, Coulomb friction
    fell to a tenth of its size."""
    both = _moving("friction:2", viscous_prior=False).theta
    assert both[2] == pytest.approx(1.0, abs=0.2) and both[3] == pytest.approx(1.0, abs=0.3)
    coulomb = _moving("friction:2+damping:0.5", viscous_prior=False).theta
    assert coulomb[2] == pytest.approx(1.0, abs=0.2) and abs(coulomb[3]) < 0.3
    viscous = _moving("damping:3", viscous_prior=False).theta
    assert abs(viscous[2]) < 0.2 and viscous[3] == pytest.approx(2.0, abs=0.3)
    with_wrist = _moving("friction:2+damping:0.5", cancel_joints=7, viscous_prior=False).theta
    assert with_wrist[2] < 0.3


def test_the_viscous_prior_keeps_a_slow_paths_reading_at_the_model():
    """On the nominal plant a slow circle's small velocities read as about -0.17 of the
    model's viscous friction without the prior; with it the reading stays near zero, and a
    tripled viscous friction still reads as most of its size (the prior shrinks it)."""
    from dataclasses import replace

    from drrl_core.controllers.residual import LEARNED_RESIDUAL

    def viscous(plant: str, path_spec: str, prior: bool = True) -> float:
        rcfg = replace(LEARNED_RESIDUAL, viscous_prior=prior)
        agent, _ = _run(plant, 1500, cancel=True, rcfg=rcfg, path_spec=path_spec)
        return float(agent.adaptive.theta[3])

    assert abs(viscous("nominal", "circle:0.1:0.2")) < 0.08
    assert viscous("damping:3", "circle:0.15:0.5") > 1.2
    assert viscous("nominal", "circle:0.1:0.2", prior=False) < -0.12


def test_the_plant_action_is_the_basis_times_its_span_within_the_bound():
    from dataclasses import replace

    from drrl_core.controllers.residual import (
        LEARNED_RESIDUAL,
        MISMATCH_RESIDUAL,
        PLANT_ACTION_SPAN,
    )

    cfg = replace(LEARNED_RESIDUAL, action="plant", plant_terms=(0, 1, 2))
    assert cfg.act_dim == 3 and LEARNED_RESIDUAL.act_dim == 1  # the shipped one: friction
    basis = np.zeros((3, 7))
    basis[0, 1] = -5.0  # 1 kg pulls joint 2 by 5 Nm
    basis[2, 3] = 0.4
    tau = cfg.residual_nm(np.array([0.5, 0.0, 1.0]), basis)
    assert tau[1] == pytest.approx(-2.5 * PLANT_ACTION_SPAN[0])
    assert tau[3] == pytest.approx(0.4 * PLANT_ACTION_SPAN[2])
    assert tau[6] == 0.0
    big = cfg.residual_nm(np.array([1.0, 0.0, 0.0]), basis * 10)
    assert big[1] == -cfg.bound_nm[1]  # clipped to the learned part's bound
    with pytest.raises(ValueError, match="adaptive cancel"):
        replace(MISMATCH_RESIDUAL, action="plant")
    with pytest.raises(ValueError, match="action must be one of"):
        replace(cfg, action="gains")
    with pytest.raises(ValueError, match="plant_terms must be distinct"):
        replace(cfg, plant_terms=(2, 2))
    only_friction = replace(cfg, plant_terms=(2,)).residual_nm(np.array([0.5]), basis)
    assert only_friction[3] == pytest.approx(0.4 * 0.5 * PLANT_ACTION_SPAN[2])
    assert only_friction[1] == 0.0


def test_the_plant_scale_action_scales_the_cancels_own_reading():
    """The shipped student's action: a multiple of what the least squares read, so a plant
    whose friction reads as the model's gets no correction whatever the policy says."""
    from drrl_core.controllers.residual import LEARNED_RESIDUAL, PLANT_SCALE_SPAN

    assert LEARNED_RESIDUAL.action == "plant-scale" and LEARNED_RESIDUAL.plant_terms == (2,)
    basis = np.zeros((3, 7))
    basis[0, 1] = -5.0
    basis[2, 3] = 0.4
    read = np.array([0.8, 0.1, 0.37])  # the cancel's theta (payload, mass, friction)
    tau = LEARNED_RESIDUAL.residual_nm(np.array([0.5]), basis, read)
    assert tau[3] == pytest.approx(0.4 * 0.37 * 0.5 * PLANT_SCALE_SPAN)
    assert tau[1] == 0.0  # the payload is the cancel's alone
    nothing_read = LEARNED_RESIDUAL.residual_nm(np.array([1.0]), basis, np.zeros(3))
    assert not np.any(nothing_read)
    # A negative reading is scaled the same way (less friction than the model's).
    less = LEARNED_RESIDUAL.residual_nm(np.array([0.5]), basis, -read)
    assert less[3] == pytest.approx(-tau[3])

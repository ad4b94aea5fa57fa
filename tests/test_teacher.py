"""The privileged teacher and the mismatch basis: known answers a hand calculation gives."""

import mujoco
import numpy as np
import pytest

from drrl_core import panda
from drrl_core.controllers.mismatch_basis import (
    UNIT_PLANTS,
    MismatchBasis,
    plant_sizes,
    unit_plants,
)
from drrl_core.controllers.teacher import MismatchTeacher
from drrl_core.dynamics import ArmDynamics, DynamicsCfg
from drrl_core.plants import PlantParams, parse_plant

Q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.8])
Z = np.zeros(7)


@pytest.fixture(scope="module")
def dyn():
    return ArmDynamics(DynamicsCfg(law_friction=True))


def _payload_gravity(dyn, q, kg):
    """J^T m g at the payload's point (the hand's TCP offset), from the agent's model."""
    m = dyn.model
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    hand = m.body("hand").id
    point = d.xpos[hand] + d.xmat[hand].reshape(3, 3) @ np.array([0, 0, panda.TCP_OFFSET_M])
    jac = np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jac, None, point, hand)
    return jac.T @ np.array([0.0, 0.0, 9.81 * kg])


def test_the_nominal_plant_needs_nothing(dyn):
    t = MismatchTeacher(PlantParams(), dyn)
    np.testing.assert_allclose(t.torque_nm(Q, Z, Z), 0.0, atol=1e-9)
    np.testing.assert_allclose(t.torque_nm(Q, np.full(7, 0.5), np.ones(7)), 0.0, atol=1e-9)


def test_a_payload_at_rest_needs_its_gravity_torque(dyn):
    t = MismatchTeacher(parse_plant("payload:1.0").draw(), dyn)
    want = _payload_gravity(dyn, Q, 1.0)
    assert np.abs(want).max() > 4.0  # a real load on the shoulder and elbow
    np.testing.assert_allclose(t.torque_nm(Q, Z, Z), want, atol=0.02 * np.abs(want).max())


def test_heavier_links_scale_the_rigid_body_torque(dyn):
    """mass x1.2 asks for 20 % of the rigid-body torque (gravity at rest), friction
    and damping untouched."""
    t = MismatchTeacher(parse_plant("mass:1.2").draw(), dyn)
    g = dyn.gravity(Q)
    np.testing.assert_allclose(t.torque_nm(Q, Z, Z), 0.2 * g, atol=0.01 * np.abs(g).max())


def test_more_friction_costs_nothing_at_rest_and_opposes_motion(dyn):
    t = MismatchTeacher(parse_plant("friction:2").draw(), dyn)
    np.testing.assert_allclose(t.torque_nm(Q, Z, Z), 0.0, atol=1e-6)
    qd = np.array([0.5, -0.5, 0.5, -0.5, 0.5, -0.5, 0.5])
    tau = t.torque_nm(Q, qd, Z)
    assert np.all(np.sign(tau) == np.sign(qd))  # the extra torque pushes along the motion


def test_the_basis_is_the_teacher_of_a_unit_plant_and_adds_up(dyn):
    """Y theta reproduces the teacher of a plant theta describes (linear in each size)."""
    basis = MismatchBasis(dyn, horizon_steps=2, filter_steps=0.0)
    qd, qdd = np.full(7, 0.3), np.full(7, -0.5)
    y = basis.at(Q, qd, qdd)
    for i, unit in enumerate(UNIT_PLANTS):
        np.testing.assert_allclose(y[i], MismatchTeacher(unit, dyn).torque_nm(Q, qd, qdd))
    payload = MismatchTeacher(PlantParams(payload_kg=0.5), dyn).torque_nm(Q, Z, Z)
    np.testing.assert_allclose(basis.at(Q, Z, Z)[0] * 0.5, payload, atol=1e-6)


def test_the_split_basis_is_coulomb_and_viscous_and_adds_up_to_friction(dyn):
    """With the viscous column, each column is its unit plant's teacher (the viscous one,
    D qd, computed without a model of its own), the two friction parts add up to the one
    friction column, and a plant's sizes along them are what the teacher of that plant
    asks for."""
    split = MismatchBasis(dyn, horizon_steps=2, filter_steps=0.0, viscous=True)
    one = MismatchBasis(dyn, horizon_steps=2, filter_steps=0.0)
    qd, qdd = np.array([0.4, -0.3, 0.2, -0.5, 0.6, -0.2, 0.1]), np.full(7, 0.2)
    y = split.at(Q, qd, qdd)
    assert y.shape == (4, 7) and split.n == 4
    for i, unit in enumerate(unit_plants(True)):
        np.testing.assert_allclose(y[i], MismatchTeacher(unit, dyn).torque_nm(Q, qd, qdd),
                                   atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(y[2] + y[3], one.at(Q, qd, qdd)[2], atol=1e-9)
    assert np.abs(y[3]).max() > 0.05  # (a column worth testing)
    params = parse_plant("friction:1.5+damping:3").draw()
    theta = plant_sizes(params, True)
    np.testing.assert_allclose(theta, [0.0, 0.0, 0.5, 3.5])
    np.testing.assert_allclose(theta @ y, MismatchTeacher(params, dyn).torque_nm(Q, qd, qdd),
                               atol=1e-6)  # fmt: skip


def test_the_filtered_basis_lags_by_the_innovations_window(dyn):
    """With no filter, the filtered basis is the mean of the older half of the last 2h."""
    basis = MismatchBasis(dyn, horizon_steps=2, filter_steps=0.0)
    basis.reset(7)
    qs = [Q + 0.1 * k for k in range(4)]
    for q in qs:
        basis.step(q, Z, Z)
    want = np.mean([basis.at(q, Z, Z) for q in qs[:2]], axis=0)
    np.testing.assert_allclose(basis.filtered, want)


def test_a_tilted_base_needs_the_tilted_gravity_minus_the_level_one(dyn):
    from drrl_core.plants import follower_spec

    p = parse_plant("tilt:3:90").draw()
    t = MismatchTeacher(p, dyn)
    m = follower_spec(p, dyn.cfg.timestep_s, joint_limits=False).compile()
    d = mujoco.MjData(m)
    d.qpos[:] = Q
    mujoco.mj_inverse(m, d)
    want = d.qfrc_inverse - dyn.gravity(Q)
    assert abs(want[0]) > 0.3  # joint 1 carries gravity the level model says is zero
    np.testing.assert_allclose(t.torque_nm(Q, Z, Z), want, atol=1e-6)


def test_state_torques_are_what_the_teacher_takes_away(dyn):
    """A ripple adds NM sin(PER_RAD q + phase) to the motors: the teacher asks that much less;
    Gaz et al.'s friction takes its sigmoid: the teacher gives it back (minus the model's own
    friction there, which the plant no longer has on joints 1-6)."""
    from drrl_core.plants import gaz_friction_nm, ripple_phases

    rip = parse_plant("ripple:0.4:32").draw()
    t = MismatchTeacher(rip, dyn)
    want = -0.4 * np.sin(32 * Q + ripple_phases(rip.run_seed, 7))
    np.testing.assert_allclose(t.torque_nm(Q, Z, Z), want, atol=1e-9)
    other = MismatchTeacher(rip, dyn)
    other.params = parse_plant("ripple:0.4:32").draw().__class__(**{**rip.to_dict(), "run_seed": 5})
    assert not np.allclose(other.torque_nm(Q, Z, Z), want)  # another run, other phases
    qd = np.array([0.5, -0.5, 0.3, 0.4, -0.2, 0.6, 0.0])
    gaz = MismatchTeacher(parse_plant("gaz-friction").draw(), dyn)
    nominal = MismatchTeacher(PlantParams(), dyn)
    got = gaz.torque_nm(Q, qd, Z) - nominal.torque_nm(Q, qd, Z)
    model_friction = dyn.damping * qd + panda.COULOMB_FRICTION_NM * np.sign(qd)
    want = gaz_friction_nm(qd) - model_friction
    np.testing.assert_allclose(got[:6], want[:6], atol=0.02)

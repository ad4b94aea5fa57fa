import mujoco
import numpy as np
import pytest

from drrl_core import panda
from drrl_core.dynamics import ArmDynamics, DynamicsCfg

Q = np.array([0.3, -0.5, 0.2, -2.0, 0.4, 1.8, 0.6])
QD = np.array([0.4, -0.3, 0.5, 0.2, -0.6, 0.3, 0.8])


@pytest.fixture(scope="module")
def dyn():
    return ArmDynamics()


def test_mass_matrix_is_the_jacobian_of_inverse_dynamics(dyn):
    M = dyn.mass_matrix(Q)
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    eps = 1e-6
    base = dyn.computed_torque(Q, QD, np.zeros(7))
    fd = np.column_stack(
        [(dyn.computed_torque(Q, QD, eps * np.eye(7)[i]) - base) / eps for i in range(7)]
    )
    np.testing.assert_allclose(fd, M, atol=1e-6)


def test_gravity_is_the_gradient_of_potential_energy(dyn):
    m, d = dyn.model, mujoco.MjData(dyn.model)

    def potential(q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        return -sum(m.body_mass[b] * d.xipos[b] @ m.opt.gravity for b in range(m.nbody))

    eps = 1e-6
    fd = np.array(
        [(potential(Q + eps * e) - potential(Q - eps * e)) / (2 * eps) for e in np.eye(7)]
    )
    np.testing.assert_allclose(dyn.gravity(Q), fd, atol=1e-5)


def test_computed_torque_produces_the_reference_acceleration_on_a_frictionless_plant(dyn):
    plant = panda.arm_model(
        panda.PandaCfg(visual_meshes=False, coulomb_friction=False, joint_limits=False)
    )
    plant.actuator_ctrllimited[:] = 0
    d = mujoco.MjData(plant)
    qdd = np.array([1.0, -2.0, 0.5, 3.0, -1.0, 2.0, 4.0])
    d.qpos[:], d.qvel[:] = Q, QD
    d.ctrl[:] = dyn.computed_torque(Q, QD, qdd)
    mujoco.mj_forward(plant, d)
    np.testing.assert_allclose(d.qacc, qdd, atol=1e-8)
    # Eq. (3) includes D qd: the torque at rest-acceleration is bias + D qd.
    np.testing.assert_allclose(
        dyn.computed_torque(Q, QD, np.zeros(7)), dyn.bias(Q, QD) + dyn.damping * QD, atol=1e-9
    )


def test_rollout_predicts_the_plant_over_the_104ms_loop(dyn):
    """The predictor (one 4 ms step per period, identified friction) against the 1 ms plant."""
    plant = panda.arm_model(panda.PandaCfg(visual_meshes=False))
    d = mujoco.MjData(plant)
    d.qpos[:], d.qvel[:] = Q, QD
    rng = np.random.default_rng(0)
    torques = dyn.gravity(Q) + rng.normal(0, 1.0, size=(26, 7))
    for tau in torques:
        d.ctrl[:] = tau
        for _ in range(4):
            mujoco.mj_step(plant, d)
    q, qd = dyn.rollout(Q, QD, torques)
    assert np.abs(q - d.qpos).max() < 5e-3
    mujoco.mj_kinematics(plant, d)
    assert np.linalg.norm(dyn.tcp_position(q) - d.site_xpos[plant.site("tcp").id]) < 1e-3
    # Without the friction model the prediction is clearly worse.
    q_nf, _ = ArmDynamics(DynamicsCfg(predictor_friction=False)).rollout(Q, QD, torques)
    assert np.abs(q_nf - d.qpos).max() > np.abs(q - d.qpos).max()


def test_tcp_matches_the_plant(dyn):
    plant = panda.arm_model()
    d = mujoco.MjData(plant)
    d.qpos[:] = Q
    mujoco.mj_kinematics(plant, d)
    np.testing.assert_allclose(dyn.tcp_position(Q), d.site_xpos[plant.site("tcp").id])

import mujoco
import numpy as np
import pytest

from drrl_core import panda


def test_arm_has_identified_masses_and_limits():
    m = panda.arm_model()
    assert m.nq == m.nv == m.nu == 7
    # Seven links (Gaz et al.) plus the base and the hand.
    expected = sum(v[0] for v in panda._INERTIA.values()) + panda.HAND_MASS_KG
    assert m.body_mass.sum() == pytest.approx(expected)
    assert m.body_mass[m.body("link1").id] == pytest.approx(4.970684)
    # Ranges are radians (MjSpec's default compiler would read degrees).
    np.testing.assert_allclose(m.jnt_range, panda.JOINT_RANGE_RAD)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], panda.TORQUE_LIMIT_NM)
    assert np.all(m.actuator_ctrllimited)
    np.testing.assert_allclose(m.dof_damping, panda.DAMPING_NMS_RAD)
    assert m.dof_damping[5] == 0.0  # joint 6's identified -0.0132 is clamped
    np.testing.assert_allclose(m.dof_frictionloss, panda.COULOMB_FRICTION_NM)


def test_inertia_is_the_identified_full_tensor():
    m = panda.arm_model()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    # Principal moments of the identified link1 tensor are the compiled diagonal inertia.
    ixx, iyy, izz, ixy, ixz, iyz = panda._INERTIA["link1"][2]
    full = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    np.testing.assert_allclose(
        np.sort(m.body_inertia[m.body("link1").id]), np.sort(np.linalg.eigvalsh(full)), rtol=1e-6
    )


def test_tcp_at_home_points_down_in_front_of_the_base():
    m = panda.arm_model()
    d = mujoco.MjData(m)
    d.qpos[:] = panda.HOME_Q_RAD
    mujoco.mj_kinematics(m, d)
    site = m.site(panda.TCP_SITE).id
    x = d.site_xpos[site]
    # Franka's published flange at home is about (0.307, 0, 0.59); the TCP hangs 0.1034 below.
    np.testing.assert_allclose(x, [0.307, 0.0, 0.590 - 0.1034], atol=2e-3)
    np.testing.assert_allclose(d.site_xmat[site].reshape(3, 3)[:, 2], [0, 0, -1], atol=1e-3)


def test_meshes_come_from_rtb_data():
    assert (panda.mesh_dir() / "link0.stl").is_file()
    m = panda.arm_model()
    assert m.nmesh == 10  # link0..link7, hand, finger
    assert not np.any(m.geom_contype)  # visual only


def test_scene_has_two_arms_side_by_side():
    m = panda.scene_spec(separation_m=1.0).compile()
    assert m.njnt == 14
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    lead = d.xpos[m.body(panda.LEADER_PREFIX + "link0").id]
    foll = d.xpos[m.body(panda.FOLLOWER_PREFIX + "link0").id]
    np.testing.assert_allclose(lead - foll, [0, 1.0, 0])


def test_bad_timestep_is_refused():
    with pytest.raises(ValueError, match="timestep"):
        panda.PandaCfg(timestep_s=0.0)

"""The Franka Emika Panda as a MuJoCo model, built with ``mujoco.MjSpec``.

Kinematics and limits are Franka's documented robot constants; inertial parameters, viscous
damping and Coulomb friction are the identified values of Gaz et al., "Dynamic Identification of
the Franka Emika Panda Robot With Retrieval of Feasible Parameters Using Penalty-Based
Optimization", IEEE RA-L 4(4), 2019. Visual meshes come from the installed ``rtb-data`` package
and are never copied into this repository.
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from drrl_core.timing import CONTROL_PERIOD_S

NUM_JOINTS = 7
JOINT_NAMES = tuple(f"joint{i}" for i in range(1, NUM_JOINTS + 1))
TCP_SITE = "tcp"

# Home configuration (rad), the usual "ready" pose with the tool pointing down.
HOME_Q_RAD = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])

# Franka robot constants.
TORQUE_LIMIT_NM = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
VELOCITY_LIMIT_RAD_S = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
JOINT_RANGE_RAD = np.array(
    [
        [-2.8973, 2.8973],
        [-1.7628, 1.7628],
        [-2.8973, 2.8973],
        [-3.0718, -0.0698],
        [-2.8973, 2.8973],
        [-0.0175, 3.7525],
        [-2.8973, 2.8973],
    ]
)

# Body placement in the parent frame: (name, pos m, quat wxyz as written, unnormalised).
_CHAIN = (
    ("link1", (0.0, 0.0, 0.333), (1, 0, 0, 0)),
    ("link2", (0.0, 0.0, 0.0), (1, -1, 0, 0)),
    ("link3", (0.0, -0.316, 0.0), (1, 1, 0, 0)),
    ("link4", (0.0825, 0.0, 0.0), (1, 1, 0, 0)),
    ("link5", (-0.0825, 0.384, 0.0), (1, -1, 0, 0)),
    ("link6", (0.0, 0.0, 0.0), (1, 1, 0, 0)),
    ("link7", (0.088, 0.0, 0.0), (1, 1, 0, 0)),
)
FLANGE_OFFSET_M = 0.107

# Gaz et al. 2019, identified inertial parameters in each link frame:
# mass kg, centre of mass m, fullinertia (Ixx Iyy Izz Ixy Ixz Iyz) kg m^2.
_INERTIA = {
    "link0": (0.629769, (-0.041018, -0.00014, 0.049974),
              (3.15e-3, 3.88e-3, 4.285e-3, 8.2904e-7, 1.5e-4, 8.2299e-6)),
    "link1": (4.970684, (0.003875, 0.002081, -0.04762),
              (0.70337, 0.70661, 0.009117, -1.39e-4, 0.006772, 0.019169)),
    "link2": (0.646926, (-0.003141, -0.02872, 0.003495),
              (0.007962, 0.02811, 0.025995, -0.003925, 0.010254, 7.04e-4)),
    "link3": (3.228604, (0.027518, 0.039252, -0.066502),
              (0.037242, 0.036155, 0.01083, -0.004761, -0.011396, -0.012805)),
    "link4": (3.587895, (-0.05317, 0.104419, 0.027454),
              (0.025853, 0.019552, 0.028323, 0.007796, -0.001332, 0.008641)),
    "link5": (1.225946, (-0.011953, 0.041065, -0.038437),
              (0.035549, 0.029474, 0.008627, -0.002117, -0.004037, 2.29e-4)),
    "link6": (1.666555, (0.060149, -0.014117, -0.010517),
              (0.001964, 0.004354, 0.005433, 1.09e-4, -0.001158, 3.41e-4)),
    "link7": (0.735522, (0.010517, -0.004252, 0.061597),
              (0.012516, 0.010027, 0.004815, -4.28e-4, -0.001196, -7.41e-4)),
}  # fmt: skip

# Gaz et al. 2019, identified viscous damping (Nm s/rad) and Coulomb friction (Nm). The
# identified viscous value of joint 6 is -0.0132, which a simulator cannot use: clamped to 0.
DAMPING_NMS_RAD = np.array([0.0665, 0.1987, 0.0399, 0.2257, 0.1023, 0.0, 0.0638])
COULOMB_FRICTION_NM = np.array([0.2450, 0.1523, 0.1827, 0.3591, 0.2669, 0.1658, 1.2109])

# Franka Hand, rigid on the flange: rotated -pi/4 about z; tool centre point 0.1034 m along z.
HAND_MASS_KG = 0.73
HAND_COM_M = (-0.01, 0.0, 0.03)
HAND_INERTIA_KGM2 = (0.001, 0.0025, 0.0017)
TCP_OFFSET_M = 0.1034

LINK_RGBA = (0.92, 0.92, 0.95, 1.0)
JOINT_RGBA = (0.25, 0.25, 0.28, 1.0)


def mesh_dir() -> Path:
    """The folder of Panda STL meshes inside the installed ``rtb-data`` package."""
    return Path(str(importlib.resources.files("rtbdata"))) / "meshes" / "FRANKA-EMIKA" / "Panda"


@dataclass(frozen=True)
class PandaCfg:
    """How to build one Panda arm."""

    visual_meshes: bool = True
    """Attach the rtb-data STL meshes as visual geoms (physics needs none)."""
    coulomb_friction: bool = True
    """Include the identified Coulomb friction (``frictionloss``); the agent's nominal model
    leaves it out, since the paper's Eq. (1) lumps friction into the unknown d(q, qd)."""
    joint_limits: bool = True
    """Enforce the joint ranges as hard stops (the real arm has them)."""
    timestep_s: float = 0.001
    """Physics step. The authors' code used 1 ms; the benchmark allows at most 2 ms."""
    rgba: tuple[float, float, float, float] = LINK_RGBA
    """Colour of the link meshes."""

    def __post_init__(self) -> None:
        if not (0.0 < self.timestep_s <= CONTROL_PERIOD_S):
            raise ValueError(
                f"PandaCfg.timestep_s must be in (0, {CONTROL_PERIOD_S}] s, got {self.timestep_s}"
            )


def _normalised(quat: tuple[float, ...]) -> np.ndarray:
    q = np.asarray(quat, dtype=float)
    return q / np.linalg.norm(q)


def _add_mesh_geom(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, rgba, **kw) -> None:
    mesh_name = f"mesh_{name}"
    if spec.mesh(mesh_name) is None:
        spec.add_mesh(name=mesh_name, file=str(mesh_dir() / f"{name}.stl"))
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=mesh_name,
        contype=0,
        conaffinity=0,
        group=2,
        rgba=rgba,
        **kw,
    )


def _set_inertia(body: mujoco.MjsBody, mass, com, fullinertia) -> None:
    body.explicitinertial = True
    body.mass = mass
    body.ipos = com
    body.fullinertia = fullinertia


def add_arm(spec: mujoco.MjSpec, parent, cfg: PandaCfg, prefix: str = "") -> None:
    """Add one Panda (base link0 .. hand and TCP site) under ``parent`` with name ``prefix``."""
    link0 = parent.add_body(name=f"{prefix}link0")
    _set_inertia(link0, *_INERTIA["link0"])
    if cfg.visual_meshes:
        _add_mesh_geom(spec, link0, "link0", cfg.rgba)
    body = link0
    for i, (name, pos, quat) in enumerate(_CHAIN):
        body = body.add_body(name=f"{prefix}{name}", pos=pos, quat=_normalised(quat))
        _set_inertia(body, *_INERTIA[name])
        body.add_joint(
            name=f"{prefix}{JOINT_NAMES[i]}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=(0, 0, 1),
            range=JOINT_RANGE_RAD[i],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE
            if cfg.joint_limits
            else mujoco.mjtLimited.mjLIMITED_FALSE,
            damping=DAMPING_NMS_RAD[i],
            frictionloss=COULOMB_FRICTION_NM[i] if cfg.coulomb_friction else 0.0,
        )
        if cfg.visual_meshes:
            _add_mesh_geom(spec, body, name, cfg.rgba if i % 2 == 0 else cfg.rgba)
    # The hand is rigid on the flange, rotated -pi/4 about the flange's z axis.
    c, s = np.cos(-np.pi / 8), np.sin(-np.pi / 8)
    hand = body.add_body(name=f"{prefix}hand", pos=(0, 0, FLANGE_OFFSET_M), quat=(c, 0, 0, s))
    hand.explicitinertial = True
    hand.mass = HAND_MASS_KG
    hand.ipos = HAND_COM_M
    hand.inertia = HAND_INERTIA_KGM2
    if cfg.visual_meshes:
        _add_mesh_geom(spec, hand, "hand", JOINT_RGBA)
        # Fingers are drawn half open and fixed: the experiment never grasps.
        for _side, sign in (("left", 1.0), ("right", -1.0)):
            finger_quat = (1, 0, 0, 0) if sign > 0 else (0, 0, 0, 1)
            _add_mesh_geom(
                spec, hand, "finger", JOINT_RGBA, pos=(0, sign * 0.02, 0.0584), quat=finger_quat
            )
    hand.add_site(name=f"{prefix}{TCP_SITE}", pos=(0, 0, TCP_OFFSET_M), size=(0.005, 0, 0))


def _base_spec(cfg: PandaCfg) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False  # every angle in this module is in radians
    spec.option.timestep = cfg.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = (0.0, 0.0, -9.81)
    return spec


def arm_spec(cfg: PandaCfg = PandaCfg(), actuated: bool = True) -> mujoco.MjSpec:
    """One Panda at the origin; with ``actuated`` a torque motor per joint, clipped to the
    Franka torque limits (the follower is torque-controlled)."""
    spec = _base_spec(cfg)
    add_arm(spec, spec.worldbody, cfg)
    if actuated:
        for i, joint in enumerate(JOINT_NAMES):
            spec.add_actuator(
                name=f"motor{i + 1}",
                target=joint,
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
                ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                ctrlrange=(-TORQUE_LIMIT_NM[i], TORQUE_LIMIT_NM[i]),
            )
    return spec


def arm_model(cfg: PandaCfg = PandaCfg(), actuated: bool = True) -> mujoco.MjModel:
    """Compile :func:`arm_spec`."""
    return arm_spec(cfg, actuated).compile()


LEADER_PREFIX = "leader/"
FOLLOWER_PREFIX = "follower/"


def scene_spec(separation_m: float = 1.0, cfg: PandaCfg = PandaCfg()) -> mujoco.MjSpec:
    """Leader and follower side by side (leader at +y, follower at -y), for drawing.

    The scene is kinematic: its joints are set from the simulation and only
    ``mj_kinematics`` is run on it. Physics runs on the follower's own :func:`arm_model`.
    """
    spec = _base_spec(cfg)
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=(2.0, 2.0, 0.05),
        rgba=(0.85, 0.87, 0.9, 1.0),
        contype=0,
        conaffinity=0,
    )
    leader = spec.worldbody.add_body(name="leader_base", pos=(0, separation_m / 2, 0))
    follower = spec.worldbody.add_body(name="follower_base", pos=(0, -separation_m / 2, 0))
    add_arm(spec, leader, cfg, LEADER_PREFIX)
    add_arm(spec, follower, cfg, FOLLOWER_PREFIX)
    return spec

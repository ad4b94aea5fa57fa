"""The follower's MuJoCo model with a plant's structural changes (masses, friction, gravity)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from drrl_core import panda
from drrl_core.plants.spec import PlantParams

GAZ_JOINTS = 6
"""Joints whose friction ``gaz-friction`` replaces: 1-6. The sigmoid's joint 7 saturates at
about 0.28 Nm against the identified 1.21 Nm Coulomb of the wrist roll, and with that little
friction on it every controller here, the privileged oracle too, diverges within 2 s on
``lissajous`` (as on ``friction:0.2``): the law's loop through the 50 ms delays leans on that
friction. The residual does not drive joint 7 either."""

GRAVITY_M_S2 = 9.81
PAYLOAD_BODY = "payload"


def gravity_m_s2(params: PlantParams) -> np.ndarray:
    """Gravity in the base's frame: -z for a level base, tilted by ``tilt_deg`` toward the
    azimuth ``tilt_azimuth_deg`` (from the base's x axis about its z) otherwise."""
    t, az = math.radians(params.tilt_deg), math.radians(params.tilt_azimuth_deg)
    s = math.sin(t)
    return GRAVITY_M_S2 * np.array([s * math.cos(az), s * math.sin(az), -math.cos(t)])


def _moving_bodies(spec: mujoco.MjSpec):
    """The bodies with mass that move (every link but the fixed base, the Hand's too)."""
    return [b for b in spec.bodies if b.name not in ("world", "link0") and b.mass > 0]


def _perturb_links(spec: mujoco.MjSpec, frac: float, seed: int) -> None:
    """Each moving link's mass, inertia (one factor, so the tensor stays physical) and centre
    of mass (each coordinate) times an independent 1 + U(-frac, frac)."""
    rng = np.random.default_rng([seed, 0x11A5])
    for body in _moving_bodies(spec):
        u = rng.uniform(-frac, frac, 5)
        body.mass *= 1.0 + u[0]
        body.fullinertia = np.asarray(body.fullinertia) * (1.0 + u[1])
        body.inertia = np.asarray(body.inertia) * (1.0 + u[1])
        body.ipos = np.asarray(body.ipos) * (1.0 + u[2:5])


def follower_spec(params: PlantParams, timestep_s: float,
                  joint_limits: bool = True) -> mujoco.MjSpec:  # fmt: skip
    """The torque-controlled follower with the plant's structural changes (without its joint
    stops: the plant's rigid-body model as a privileged teacher reads it,
    :mod:`drrl_core.controllers.teacher`)."""
    cfg = panda.PandaCfg(visual_meshes=False, joint_limits=joint_limits, timestep_s=timestep_s)
    spec = panda.arm_spec(cfg)
    spec.option.gravity = gravity_m_s2(params)
    if params.mass_scale != 1.0:
        for body in _moving_bodies(spec):
            body.mass *= params.mass_scale
            body.fullinertia = np.asarray(body.fullinertia) * params.mass_scale
            body.inertia = np.asarray(body.inertia) * params.mass_scale
    if params.links_frac > 0:
        _perturb_links(spec, params.links_frac, params.links_seed)
    if params.gaz_friction_scale > 0:
        # The sigmoid friction replaces both identified terms on joints 1-6
        # (effects.state_torque_nm; the wrist roll keeps its own: GAZ_JOINTS).
        for joint in list(spec.joints)[:GAZ_JOINTS]:
            joint.frictionloss = 0.0
            joint.damping *= 0.0  # (an array in MjSpec)
    elif params.friction_scale != 1.0 or params.damping_scale != 1.0:
        viscous = params.friction_scale * params.damping_scale
        for joint in spec.joints:
            joint.frictionloss *= params.friction_scale
            joint.damping *= viscous
    if params.joint_friction_frac > 0:
        rng = np.random.default_rng([params.joint_friction_seed, 0xF1C7])
        joints = list(spec.joints)
        u = rng.uniform(-params.joint_friction_frac, params.joint_friction_frac, (2, len(joints)))
        for i, joint in enumerate(joints):
            joint.frictionloss *= 1.0 + u[0, i]
            joint.damping *= 1.0 + u[1, i]
    if params.payload_kg > 0 or params.pickup_kg > 0:
        hand = spec.body("hand")
        payload = hand.add_body(name=PAYLOAD_BODY, pos=(0, 0, panda.TCP_OFFSET_M))
        payload.explicitinertial = True
        payload.ipos = (0, 0, 0)  # (MjSpec would otherwise put its centre a second offset out)
        payload.mass = params.payload_kg  # (a pickup's mass joins at its time: effects.py)
        payload.inertia = (1e-6, 1e-6, 1e-6)  # a point mass (MuJoCo needs some inertia)
    return spec

"""Follower plants that differ from the agent's model, as a real robot does.

The agent's model (the law's dynamics and the follower-side predictor) is always the
nominal identified Panda (:mod:`drrl_core.dynamics`); a plant spec changes only the
simulated follower. Specs compose with ``+``; each kind appears at most once.

Kinds the adaptive cancel has a column for (:mod:`drrl_core.controllers.mismatch_basis`):

- ``nominal``: the identified model itself (the default);
- ``payload:KG``: a point mass at the tool centre point;
- ``mass:SCALE``: every moving link's mass and inertia (the Hand's too) times SCALE;
- ``friction:SCALE``: the Coulomb and the viscous friction of every joint times SCALE;
- ``damping:SCALE``: the viscous friction only;
- ``torque-lag:MS``: a first-order actuator lag of time constant MS;
- ``torque-noise:NM``: zero-mean Gaussian actuator noise of NM standard deviation, drawn
  per control step and joint;
- ``sensor-noise:RAD``: zero-mean Gaussian noise on the follower's measured joint positions
  (what the agent observes; the error metric uses the true ones).

Kinds no column of the cancel spans (the residual's room):

- ``tilt:DEG[:AZIMUTH_DEG]``: the base mounted DEG off level, gravity tipped toward the
  azimuth (from the base's x axis): joint 1, whose axis the model takes as vertical, feels a
  gravity torque the model says is zero, and every other joint's gravity load changes shape;
- ``links:FRAC:SEED``: each moving link's mass, centre of mass (each coordinate) and inertia
  off by an independent factor within 1 +- FRAC, drawn from SEED: identification uncertainty
  (Gaz et al., RA-L 2019, identify one robot's parameters; another unit, or a fit's spread,
  differs link by link, not as one uniform scale);
- ``joint-friction:FRAC:SEED``: each joint's Coulomb and viscous friction times an
  independent factor within 1 +- FRAC, drawn from SEED;
- ``gaz-friction[:SCALE]``: the follower's friction is Gaz et al.'s identified sigmoid model
  instead of the model's Coulomb plus viscous terms,
  tau_f,i = phi1_i / (1 + exp(-phi2_i (qd_i + phi3_i))) - phi1_i / (1 + exp(-phi2_i phi3_i)),
  with their published per-joint phi (asymmetric in the velocity's sign, smooth, zero at
  rest), times SCALE (:data:`~drrl_core.plants.effects.GAZ_PHI1_NM`), on joints 1-6: the
  wrist roll keeps the model's friction (:data:`~drrl_core.plants.model.GAZ_JOINTS` says why);
- ``ripple:NM:PER_RAD``: a position-periodic torque NM sin(PER_RAD q_i + phase_i) on each
  joint (harmonic-drive and cogging ripple), the phases drawn from the run's seed;
- ``pickup:KG:T_S``: a payload of KG at the tool centre point from T_S seconds into the run
  on (a grasp: the plant changes while the operator works).

Presets, every magnitude with its source or the admission that it is an assumption, chosen
before any result was run: ``sim2real`` (:data:`SIM2REAL_TEXT`) and ``sim2real-hard``
(:data:`SIM2REAL_HARD_TEXT`). ``random:KIND:LO:HI[:...]`` draws KIND's first argument
uniformly in [LO, HI] at every loop reset, from the reset's seed; its further arguments are
given as in the fixed form, and a seed or an optional argument left out is drawn too (domain
randomisation for training).

``PlantSpec`` is parsed once (:mod:`~drrl_core.plants.spec`); ``PlantSpec.draw(rng)`` gives the
:class:`PlantParams` of one episode, from which :func:`follower_spec` builds the follower
(:mod:`~drrl_core.plants.model`) and :class:`PlantEffects` adds the state torques, the pickup,
the noise and the lag at run time (:mod:`~drrl_core.plants.effects`). No web code here.
"""

from drrl_core.plants.effects import (
    PlantEffects,
    gaz_friction_nm,
    ripple_phases,
    state_torque_nm,
)
from drrl_core.plants.model import follower_spec, gravity_m_s2
from drrl_core.plants.spec import (
    KINDS,
    NOMINAL,
    PRESETS,
    SIM2REAL,
    SIM2REAL_HARD,
    SIM2REAL_HARD_TEXT,
    SIM2REAL_TEXT,
    PlantParams,
    PlantSpec,
    PlantSpecError,
    parse_plant,
)

__all__ = [
    "KINDS",
    "NOMINAL",
    "PRESETS",
    "SIM2REAL",
    "SIM2REAL_HARD",
    "SIM2REAL_HARD_TEXT",
    "SIM2REAL_TEXT",
    "PlantEffects",
    "PlantParams",
    "PlantSpec",
    "PlantSpecError",
    "follower_spec",
    "gaz_friction_nm",
    "gravity_m_s2",
    "parse_plant",
    "ripple_phases",
    "state_torque_nm",
]

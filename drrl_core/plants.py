"""Follower plants that differ from the agent's model, as a real robot does.

The agent's model (the law's dynamics and the follower-side predictor) is always the
nominal identified Panda (:mod:`drrl_core.dynamics`); a plant spec changes only the
simulated follower. Specs compose with ``+``; each kind appears at most once:

- ``nominal``: the identified model itself (the default);
- ``payload:KG``: a point mass at the tool centre point;
- ``mass:SCALE``: every moving link's mass and inertia (the Hand's too) times SCALE;
- ``friction:SCALE``: the Coulomb and the viscous friction of every joint times SCALE;
- ``damping:SCALE``: the viscous friction only;
- ``torque-noise:NM``: zero-mean Gaussian actuator noise of NM standard deviation, drawn
  per control step and joint;
- ``sensor-noise:RAD``: zero-mean Gaussian noise on the follower's measured joint positions
  (what the agent observes; the error metric uses the true ones);
- ``torque-lag:MS``: a first-order actuator lag of time constant MS;
- ``sim2real``: the named preset :data:`SIM2REAL`;
- ``random:KIND:LO:HI``: KIND's value drawn uniformly in [LO, HI] at every loop reset, from
  the reset's seed (domain randomisation for training).

``PlantSpec`` is parsed once; ``PlantSpec.draw(rng)`` gives the :class:`PlantParams` of one
episode, from which :func:`follower_spec` builds the follower and :class:`PlantEffects` adds
the noise and the lag at run time. No web code here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import mujoco
import numpy as np

from drrl_core import panda

KINDS = {
    # kind: (field of PlantParams, unit, smallest, largest)
    "payload": ("payload_kg", "kg", 0.0, 3.0),  # the Panda's rated payload is 3 kg
    "mass": ("mass_scale", "", 0.5, 2.0),
    "friction": ("friction_scale", "", 0.0, 5.0),
    "damping": ("damping_scale", "", 0.0, 10.0),
    "torque-noise": ("torque_noise_nm", "Nm", 0.0, 5.0),
    "sensor-noise": ("sensor_noise_rad", "rad", 0.0, 0.01),
    "torque-lag": ("torque_lag_ms", "ms", 0.0, 50.0),
}


class PlantSpecError(ValueError):
    """A plant spec that does not parse or is out of range."""


@dataclass(frozen=True)
class PlantParams:
    """One follower plant, every unmodelled effect resolved to a number."""

    payload_kg: float = 0.0
    mass_scale: float = 1.0
    friction_scale: float = 1.0
    damping_scale: float = 1.0
    torque_noise_nm: float = 0.0
    sensor_noise_rad: float = 0.0
    torque_lag_ms: float = 0.0

    @property
    def structural(self) -> tuple[float, ...]:
        """What the MuJoCo model depends on (the rest acts at run time)."""
        return (self.payload_kg, self.mass_scale, self.friction_scale, self.damping_scale)

    def to_dict(self) -> dict:
        return asdict(self)


# The named stand-in for a real Panda against its identified model (the paper's sim-to-real
# table: the same weights, 1.22x the simulated mean error). Every number, and its source or
# the admission that it is an assumption, chosen before any result was run:
SIM2REAL_TEXT = "payload:0.1+friction:1.5+sensor-noise:0.0001+torque-noise:0.05+torque-lag:1.6"
"""- payload 0.1 kg: a wrist camera and its mount, unmodelled (an Intel RealSense D435 weighs
  72 g, Intel's datasheet); the Franka Hand itself (0.73 kg) is in the model;
- torque lag 1.6 ms: libfranka's default first-order low-pass on commands, cutoff 100 Hz
  (``franka::kDefaultCutoffFrequency``; tau = 1 / (2 pi 100 Hz));
- sensor noise 0.1 mrad: Franka's datasheet pose repeatability, +-0.1 mm, over a lever of
  about 1 m;
- friction x1.5 and torque noise 0.05 Nm: assumptions (no source here gives a number):
  harmonic-drive friction varies with temperature and between units around Gaz et al.'s
  identified values (RA-L 2019, one robot), and a torque-controlled joint does not deliver
  exactly the commanded torque."""


@dataclass(frozen=True)
class _Term:
    kind: str
    lo: float
    hi: float  # == lo unless drawn


@dataclass(frozen=True)
class PlantSpec:
    """A parsed plant spec (:func:`parse_plant`); ``text`` is its canonical form."""

    text: str
    terms: tuple[_Term, ...] = ()

    @property
    def randomised(self) -> bool:
        return any(t.lo != t.hi for t in self.terms)

    @property
    def nominal(self) -> bool:
        return not self.terms

    def draw(self, rng: np.random.Generator | None = None) -> PlantParams:
        """The plant of one episode; fixed specs need no ``rng``."""
        p = PlantParams()
        for t in self.terms:
            v = t.lo if t.lo == t.hi else float(rng.uniform(t.lo, t.hi))
            p = replace(p, **{KINDS[t.kind][0]: v})
        return p

    def __str__(self) -> str:
        return self.text


def _placeholder(kind: str) -> str:
    return KINDS[kind][1].upper() or "SCALE"


def _number(text: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise PlantSpecError(f"plant {spec!r}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise PlantSpecError(f"plant {spec!r}: {text!r} is not finite")
    return v


def _term(part: str, spec: str) -> _Term:
    name, _, rest = part.partition(":")
    drawn = name == "random"
    if drawn:
        name, _, rest = rest.partition(":")
    if name not in KINDS:
        raise PlantSpecError(
            f"unknown plant {part!r} in {spec!r}: use nominal, sim2real, "
            + ", ".join(f"{k}:{_placeholder(k)}" for k in KINDS)
            + " or random:KIND:LO:HI, joined by +"
        )
    args = rest.split(":") if rest else []
    want = 2 if drawn else 1
    if len(args) != want:
        form = f"random:{name}:LO:HI" if drawn else f"{name}:{_placeholder(name)}"
        raise PlantSpecError(f"plant {part!r} in {spec!r}: expected {form}")
    vals = [_number(a, spec) for a in args]
    lo, hi = (vals[0], vals[0]) if not drawn else (vals[0], vals[1])
    _, unit, smallest, largest = KINDS[name]
    if lo > hi:
        raise PlantSpecError(f"plant {part!r}: LO {lo:g} must not exceed HI {hi:g}")
    if lo < smallest or hi > largest:
        unit = f" {unit}" if unit else ""
        raise PlantSpecError(f"plant {part!r}: {name} must be in [{smallest:g}, {largest:g}]{unit}")
    return _Term(name, lo, hi)


def parse_plant(spec: PlantSpec | str) -> PlantSpec:
    """Parse a spec (idempotent on a :class:`PlantSpec`); raises :class:`PlantSpecError`."""
    if isinstance(spec, PlantSpec):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise PlantSpecError(f"a plant spec must be a non-empty string, got {spec!r}")
    text = spec.strip()
    parts = [p.strip() for p in text.split("+")]
    expanded: list[str] = []
    for part in parts:
        if part == "sim2real":
            expanded += SIM2REAL_TEXT.split("+")
        elif part == "nominal":
            continue
        elif not part:
            raise PlantSpecError(f"plant {spec!r}: an empty term between '+'")
        else:
            expanded.append(part)
    terms = tuple(_term(p, text) for p in expanded)
    kinds = [t.kind for t in terms]
    twice = sorted({k for k in kinds if kinds.count(k) > 1})
    if twice:
        raise PlantSpecError(f"plant {spec!r}: {', '.join(twice)} given more than once")
    return PlantSpec(text if terms or text == "nominal" else "nominal", terms)


NOMINAL = parse_plant("nominal")
SIM2REAL = parse_plant("sim2real")


def follower_spec(params: PlantParams, timestep_s: float,
                  joint_limits: bool = True) -> mujoco.MjSpec:  # fmt: skip
    """The torque-controlled follower with the plant's structural changes (without its joint
    stops: the plant's rigid-body model as a privileged teacher reads it,
    :mod:`drrl_core.controllers.teacher`)."""
    cfg = panda.PandaCfg(visual_meshes=False, joint_limits=joint_limits, timestep_s=timestep_s)
    spec = panda.arm_spec(cfg)
    if params.mass_scale != 1.0:
        for body in spec.bodies:
            if body.name not in ("world", "link0") and body.mass > 0:
                body.mass *= params.mass_scale
                body.fullinertia = np.asarray(body.fullinertia) * params.mass_scale
                body.inertia = np.asarray(body.inertia) * params.mass_scale
    if params.friction_scale != 1.0 or params.damping_scale != 1.0:
        viscous = params.friction_scale * params.damping_scale
        for joint in spec.joints:
            joint.frictionloss *= params.friction_scale
            joint.damping *= viscous
    if params.payload_kg > 0:
        hand = spec.body("hand")
        payload = hand.add_body(name="payload", pos=(0, 0, panda.TCP_OFFSET_M))
        payload.explicitinertial = True
        payload.ipos = (0, 0, 0)  # (MjSpec would otherwise put its centre a second offset out)
        payload.mass = params.payload_kg
        payload.inertia = (1e-6, 1e-6, 1e-6)  # a point mass (MuJoCo needs some inertia)
    return spec


class PlantEffects:
    """The plant's run-time effects: actuator lag and noise on the applied torque, sensor
    noise on the agent's measurement. Deterministic for a reset seed."""

    def __init__(self, params: PlantParams, physics_dt_s: float, seed: int, dof: int):
        self.params = params
        self._rng = np.random.default_rng([seed, 0x91A7])
        self._lag = params.torque_lag_ms / 1000.0
        # Exact discretisation of d(tau)/dt = (u - tau) / T over one physics step.
        self._alpha = 1.0 - math.exp(-physics_dt_s / self._lag) if self._lag > 0 else 1.0
        self._tau = None
        self._dof = dof

    def reset(self, tau0: np.ndarray) -> None:
        self._tau = np.array(tau0, dtype=float)

    def command(self, tau_cmd: np.ndarray) -> np.ndarray:
        """The torque this control step asks of the actuators: the command plus noise."""
        if self.params.torque_noise_nm > 0:
            return tau_cmd + self._rng.normal(0.0, self.params.torque_noise_nm, self._dof)
        return tau_cmd

    def actuate(self, tau_cmd: np.ndarray) -> np.ndarray:
        """The torque of one physics step after the actuator's lag."""
        if self._lag <= 0:
            return tau_cmd
        self._tau = self._tau + self._alpha * (tau_cmd - self._tau)
        return self._tau

    def sense(self, q: np.ndarray) -> np.ndarray:
        """The measured joint positions (what the observation carries)."""
        if self.params.sensor_noise_rad > 0:
            return q + self._rng.normal(0.0, self.params.sensor_noise_rad, self._dof)
        return q

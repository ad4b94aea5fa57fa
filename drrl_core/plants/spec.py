"""Plant specs: the text of ``--plant``, parsed once into terms, drawn per episode into the
:class:`PlantParams` of one follower (the kinds and their physics: :mod:`drrl_core.plants`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Arg:
    """One argument of a plant kind: the :class:`PlantParams` field it sets and its range."""

    field: str
    unit: str
    lo: float
    hi: float
    integer: bool = False
    default: float | None = None
    """The value when the argument is left out (None: required). Left out of a ``random:``
    term, an argument with a default or a seed is drawn per episode over its range."""
    label: str = ""
    """Its name in the spec's form (``SEED``, ``PER_RAD``); empty: from its unit."""

    @property
    def placeholder(self) -> str:
        if self.label:
            return self.label
        return {"kg": "KG", "Nm": "NM", "rad": "RAD", "ms": "MS", "deg": "DEG", "s": "T_S"}.get(
            self.unit, "SCALE"
        )


SEED = (0, 2**31 - 1)
KINDS: dict[str, tuple[Arg, ...]] = {
    "payload": (Arg("payload_kg", "kg", 0.0, 3.0),),  # the Panda's rated payload is 3 kg
    "mass": (Arg("mass_scale", "", 0.5, 2.0),),
    "friction": (Arg("friction_scale", "", 0.0, 5.0),),
    "damping": (Arg("damping_scale", "", 0.0, 10.0),),
    "torque-noise": (Arg("torque_noise_nm", "Nm", 0.0, 5.0),),
    "sensor-noise": (Arg("sensor_noise_rad", "rad", 0.0, 0.01),),
    "torque-lag": (Arg("torque_lag_ms", "ms", 0.0, 50.0),),
    "tilt": (
        Arg("tilt_deg", "deg", 0.0, 15.0),
        Arg("tilt_azimuth_deg", "deg", -360.0, 360.0, default=0.0, label="AZIMUTH_DEG"),
    ),  # fmt: skip
    "links": (
        Arg("links_frac", "", 0.0, 0.5, label="FRAC"),
        Arg("links_seed", "seed", *SEED, integer=True, label="SEED"),
    ),
    "joint-friction": (
        Arg("joint_friction_frac", "", 0.0, 0.9, label="FRAC"),
        Arg("joint_friction_seed", "seed", *SEED, integer=True, label="SEED"),
    ),
    "gaz-friction": (Arg("gaz_friction_scale", "", 0.0, 3.0, default=1.0),),
    "ripple": (
        Arg("ripple_nm", "Nm", 0.0, 5.0),
        Arg("ripple_per_rad", "1/rad", 0.1, 100.0, label="PER_RAD"),
    ),
    "pickup": (Arg("pickup_kg", "kg", 0.0, 3.0), Arg("pickup_t_s", "s", 0.0, 3600.0)),
}
"""Each kind's arguments in order (``tilt:DEG[:AZIMUTH_DEG]``, ``links:FRAC:SEED``, ...)."""
REPLACES_FRICTION = ("friction", "damping", "joint-friction")
"""Kinds that scale the model's Coulomb and viscous friction, which ``gaz-friction`` replaces."""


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
    tilt_deg: float = 0.0
    tilt_azimuth_deg: float = 0.0
    links_frac: float = 0.0
    links_seed: int = 0
    joint_friction_frac: float = 0.0
    joint_friction_seed: int = 0
    gaz_friction_scale: float = 0.0
    ripple_nm: float = 0.0
    ripple_per_rad: float = 1.0
    pickup_kg: float = 0.0
    pickup_t_s: float = 0.0
    run_seed: int = 0
    """The run's reset seed (set by the loop): the ripple's phases are drawn from it."""

    @property
    def structural(self) -> tuple[float, ...]:
        """What the MuJoCo model depends on (the rest acts at run time)."""
        return (self.payload_kg, self.mass_scale, self.friction_scale, self.damping_scale,
                self.tilt_deg, self.tilt_azimuth_deg, self.links_frac, self.links_seed,
                self.joint_friction_frac, self.joint_friction_seed,
                self.gaz_friction_scale > 0, self.pickup_kg > 0)  # fmt: skip

    @property
    def state_torques(self) -> bool:
        """Whether the plant adds torques that are a function of its state (the sigmoid
        friction, the ripple; :func:`drrl_core.plants.effects.state_torque_nm`)."""
        return self.gaz_friction_scale > 0 or self.ripple_nm > 0

    def payload_at(self, t_s: float) -> float:
        """The payload carried at time ``t_s`` (s) of the run: a ``pickup`` adds its mass from
        its time on."""
        return self.payload_kg + (self.pickup_kg if t_s >= self.pickup_t_s else 0.0)

    def at(self, t_s: float) -> PlantParams:
        """The plant as it is at ``t_s``, with a pickup that happened folded into the payload
        (what a privileged teacher reads)."""
        if self.pickup_kg <= 0:
            return self
        return replace(self, payload_kg=self.payload_at(t_s), pickup_kg=0.0, pickup_t_s=0.0)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class _Term:
    kind: str
    lo: float
    hi: float  # == lo unless drawn
    rest: tuple[float | None, ...] = ()  # the kind's further arguments (None: drawn)


@dataclass(frozen=True)
class PlantSpec:
    """A parsed plant spec (:func:`parse_plant`); ``text`` is its canonical form."""

    text: str
    terms: tuple[_Term, ...] = ()

    @property
    def randomised(self) -> bool:
        return any(t.lo != t.hi or None in t.rest for t in self.terms)

    @property
    def nominal(self) -> bool:
        return not self.terms

    def draw(self, rng: np.random.Generator | None = None) -> PlantParams:
        """The plant of one episode; fixed specs need no ``rng``."""
        p = PlantParams()
        for t in self.terms:
            args = KINDS[t.kind]
            v = t.lo if t.lo == t.hi else float(rng.uniform(t.lo, t.hi))
            kw = {args[0].field: v}
            for a, r in zip(args[1:], t.rest, strict=True):
                if r is None:  # left out of a random term: drawn over its whole range
                    r = (
                        int(rng.integers(a.lo, a.hi))
                        if a.integer
                        else float(rng.uniform(a.lo, a.hi))
                    )
                kw[a.field] = int(r) if a.integer else r
            p = replace(p, **kw)
        return p

    def __str__(self) -> str:
        return self.text


def _number(text: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise PlantSpecError(f"plant {spec!r}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise PlantSpecError(f"plant {spec!r}: {text!r} is not finite")
    return v


def _form(name: str, drawn: bool) -> str:
    args = KINDS[name]
    first = "LO:HI" if drawn else args[0].placeholder
    rest = "".join(
        f"[:{a.placeholder}]" if a.default is not None or (drawn and a.integer) else
        f":{a.placeholder}" for a in args[1:]
    )  # fmt: skip
    if len(args) == 1 and args[0].default is not None and not drawn:
        return f"{name}[:{first}]"
    return f"{'random:' if drawn else ''}{name}:{first}{rest}"


def _check(name: str, a: Arg, v: float, part: str) -> None:
    if v < a.lo or v > a.hi:
        unit = f" {a.unit}" if a.unit and a.unit != "seed" else ""
        what = name if a is KINDS[name][0] else f"{name}'s {a.field}"
        raise PlantSpecError(f"plant {part!r}: {what} must be in [{a.lo:g}, {a.hi:g}]{unit}")
    if a.integer and v != int(v):
        raise PlantSpecError(f"plant {part!r}: {name}'s seed must be a whole number, got {v:g}")


def _term(part: str, spec: str) -> _Term:
    name, _, rest = part.partition(":")
    drawn = name == "random"
    if drawn:
        name, _, rest = rest.partition(":")
    if name not in KINDS:
        raise PlantSpecError(
            f"unknown plant {part!r} in {spec!r}: use nominal, sim2real, sim2real-hard, "
            + ", ".join(_form(k, False) for k in KINDS)
            + " or random:KIND:LO:HI, joined by +"
        )
    args = KINDS[name]
    given = rest.split(":") if rest else []
    lead = 2 if drawn else 1
    need = lead + sum(1 for a in args[1:] if a.default is None and not (drawn and a.integer))
    most = lead + len(args) - 1
    if len(args) == 1 and args[0].default is not None and not drawn:
        need = 0
    if not need <= len(given) <= most:
        raise PlantSpecError(f"plant {part!r} in {spec!r}: expected {_form(name, drawn)}")
    vals = [_number(g, spec) for g in given]
    if not vals:  # (a kind whose one argument has a default: gaz-friction)
        vals = [args[0].default]
    lo, hi = (vals[0], vals[0]) if not drawn else (vals[0], vals[1])
    if lo > hi:
        raise PlantSpecError(f"plant {part!r}: LO {lo:g} must not exceed HI {hi:g}")
    _check(name, args[0], lo, part)
    _check(name, args[0], hi, part)
    extra: list[float | None] = []
    for i, a in enumerate(args[1:]):
        j = lead + i
        v = vals[j] if j < len(vals) else (None if drawn else a.default)
        if v is not None:
            _check(name, a, v, part)
        extra.append(v)
    return _Term(name, lo, hi, tuple(extra))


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
SIM2REAL_HARD_TEXT = (
    "payload:0.1+gaz-friction+tilt:1:30+links:0.1:2019+ripple:0.1:32"
    "+sensor-noise:0.0001+torque-noise:0.05+torque-lag:1.6"
)
"""``sim2real``'s camera, lag and noise, with the effects no column of the adaptive cancel
spans, each chosen before any result was run:

- ``gaz-friction``: the friction Gaz et al. identified on a real Panda (RA-L 2019, their
  sigmoid model and published phi) instead of the model's Coulomb plus viscous terms;
- ``tilt:1:30``: the base 1 degree off level (an assumption: a table levelled by eye; the
  azimuth is arbitrary);
- ``links:0.1:2019``: every link's mass, centre of mass and inertia off by up to 10 % (an
  assumption of the size of an identification's spread; Gaz et al. fit one robot);
- ``ripple:0.1:32``: 0.1 Nm of position-periodic torque ripple at 32 periods per joint
  radian (an assumption: a harmonic drive's ripple repeats twice per wave-generator turn,
  and a reduction of about 100 gives 200 periods per joint turn)."""
PRESETS = {"sim2real": SIM2REAL_TEXT, "sim2real-hard": SIM2REAL_HARD_TEXT}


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
        if part in PRESETS:
            expanded += PRESETS[part].split("+")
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
    clash = [k for k in REPLACES_FRICTION if k in kinds]
    if "gaz-friction" in kinds and clash:
        raise PlantSpecError(
            f"plant {spec!r}: gaz-friction replaces the model's friction; it does not "
            f"combine with {', '.join(clash)}"
        )
    return PlantSpec(text if terms or text == "nominal" else "nominal", terms)


NOMINAL = parse_plant("nominal")
SIM2REAL = parse_plant("sim2real")
SIM2REAL_HARD = parse_plant("sim2real-hard")

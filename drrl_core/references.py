"""End-effector references for the leader: x_ref(t) in metres, the leader's base frame.

Every reference is a path x(s) evaluated at a ramped time s(t): ds/dt rises from 0 to 1 over the
first ``RAMP_S`` seconds with a continuously differentiable profile (docs/benchmark.md,
"References"), so no run begins with a velocity step.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

RAMP_S = 2.0
LISSAJOUS_CENTRE_M = (0.4, 0.0, 0.4)
MAX_CSV_BYTES = 20_000_000
SEEDED = ("figure8", "jumps")
"""The references drawn from the trial's seed; the others are the same for every seed."""
JUMPS_BOX_M = ((0.35, 0.55), (-0.25, 0.25), (0.25, 0.5))
"""Where ``jumps`` draws its points: a box inside the playground's workspace
(tests/test_references.py checks its corners against :mod:`drrl_core.operator`)."""
JUMPS_DWELL_S = 3.0
"""``jumps`` holds each point this long before the next jump."""


class ReferenceError(ValueError):
    """A reference that cannot be used (bad spec, bad file, unreachable point)."""


def ramped_time(t_s: np.ndarray, ramp_s: float = RAMP_S) -> np.ndarray:
    """s(t) with ds/dt = 3u^2 - 2u^3 (u = t / ramp) during the ramp, then 1.

    ds/dt and its derivative are continuous at both ends (smoothstep), so the leader starts
    at rest with zero acceleration. Integrating gives s = ramp (u^3 - u^4 / 2) on the ramp.
    """
    t = np.asarray(t_s, dtype=float)
    if ramp_s <= 0:
        return np.maximum(t, 0.0)
    u = np.clip(t / ramp_s, 0.0, 1.0)
    s_ramp = ramp_s * (u**3 - 0.5 * u**4)
    return np.where(t <= ramp_s, s_ramp, 0.5 * ramp_s + (t - ramp_s))


@dataclass
class Reference:
    """A path x(s) (vectorised, metres) with a name and the parameters that define it."""

    name: str
    path: Callable[[np.ndarray], np.ndarray]
    params: dict = field(default_factory=dict)
    ramp_s: float = RAMP_S

    def position_m(self, t_s: np.ndarray | float) -> np.ndarray:
        """Reference positions at times ``t_s``: shape (..., 3)."""
        return self.path(ramped_time(np.asarray(t_s, dtype=float), self.ramp_s))


@dataclass(frozen=True)
class MotionLimits:
    """Bounds on how fast an operator's target may move: the rate limit of the playground's
    dragged target and of the ``jumps`` reference. A jump of the goal becomes a
    bounded-acceleration reach, so the leader (and the estimator that extrapolates it) never
    sees a velocity step."""

    speed_m_s: float = 1.0
    """Peak tool speed; the evaluation Lissajous peaks at 0.98 m/s."""
    accel_m_s2: float = 4.0
    """Peak tool acceleration; the evaluation Lissajous peaks at 3.7 m/s^2."""

    def step(self, pos_m, vel_m_s, goal_m, goal_vel_m_s, dt_s: float):
        """One ``dt_s`` step of the target toward a goal moving at ``goal_vel_m_s``:
        returns the new (position, velocity).

        The commanded velocity is the goal's plus a braking-curve approach,
        sqrt(2 a d) toward it (so it stops at the goal without overshoot), capped at the peak
        speed; the velocity moves toward it by at most a dt."""
        pos = np.asarray(pos_m, dtype=float)
        vel = np.asarray(vel_m_s, dtype=float)
        gap = np.asarray(goal_m, dtype=float) - pos
        d = float(np.linalg.norm(gap))
        # Brake a step early (d - v dt) so the discrete stop does not overshoot.
        closing = math.sqrt(2 * self.accel_m_s2 * max(d - float(np.linalg.norm(vel)) * dt_s, 0))
        want = np.asarray(goal_vel_m_s, dtype=float)
        if d > 1e-9:
            want = want + gap / d * min(self.speed_m_s, closing, d / dt_s)
        n = float(np.linalg.norm(want))
        if n > self.speed_m_s:
            want *= self.speed_m_s / n
        dv = want - vel
        n = float(np.linalg.norm(dv))
        if n > self.accel_m_s2 * dt_s:
            dv *= self.accel_m_s2 * dt_s / n
        vel = vel + dv
        return pos + vel * dt_s, vel


def interp_points(s: np.ndarray, t: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Points ``xyz`` (N, 3) sampled at times ``t``, linearly interpolated at ``s`` (held past
    either end)."""
    return np.stack([np.interp(s, t, xyz[:, j]) for j in range(3)], axis=-1)


def lissajous(centre_m=LISSAJOUS_CENTRE_M, scale: float = 1.0) -> Reference:
    """The evaluation reference of docs/benchmark.md:
    x(s) = c + [0.2 sin(3s), 0.2 sin(4s + pi/2), 0.02 sin(s)] m."""
    c = np.asarray(centre_m, dtype=float)

    def path(s):
        s = np.asarray(s, dtype=float)[..., None]
        a = np.array([0.2, 0.2, 0.02]) * scale
        w = np.array([3.0, 4.0, 1.0])
        ph = np.array([0.0, math.pi / 2, 0.0])
        return c + a * np.sin(w * s + ph)

    return Reference("lissajous", path, {"centre_m": c.tolist(), "scale": scale})


def figure8(rng: np.random.Generator, centre_z_m: float = 0.5) -> Reference:
    """A randomized figure-8 from the paper's training distribution (DR-RL, Appendix A):
    centre x in [0.3, 0.4] m, y in [-0.1, 0.1] m; amplitudes x, y in [0.1, 0.3] m, z in
    [0.01, 0.03] m; frequency in [0.05, 0.15] Hz. The authors' code centres z at 0.5 m."""
    cx, cy = rng.uniform(0.3, 0.4), rng.uniform(-0.1, 0.1)
    ax, ay = rng.uniform(0.1, 0.3, size=2)
    az = rng.uniform(0.01, 0.03)
    hz = rng.uniform(0.05, 0.15)
    w = 2 * math.pi * hz
    c = np.array([cx, cy, centre_z_m])

    def path(s):
        s = np.asarray(s, dtype=float)
        # A lemniscate of Gerono: x sweeps once per period, y twice.
        return c + np.stack(
            [ax * np.sin(w * s), ay * np.sin(2 * w * s) / 2, az * np.sin(w * s)], axis=-1
        )

    params = {"centre_m": c.tolist(), "amplitude_m": [ax, ay, az], "hz": hz}
    return Reference("figure8", path, params)


def circle(radius_m: float, hz: float, centre_m=LISSAJOUS_CENTRE_M) -> Reference:
    """A horizontal circle of ``radius_m`` at ``hz`` revolutions per second."""
    if not (0 < radius_m <= 0.5):
        raise ReferenceError(f"circle radius must be in (0, 0.5] m, got {radius_m}")
    if not (0 < hz <= 2.0):
        raise ReferenceError(f"circle frequency must be in (0, 2] Hz, got {hz}")
    c = np.asarray(centre_m, dtype=float)
    w = 2 * math.pi * hz

    def path(s):
        s = np.asarray(s, dtype=float)
        # Start on the +y side so that x(0) matches cos/sin phase of a smooth start.
        return c + np.stack(
            [radius_m * np.sin(w * s), radius_m * np.cos(w * s), np.zeros_like(s)], axis=-1
        )

    return Reference("circle", path, {"radius_m": radius_m, "hz": hz, "centre_m": c.tolist()})


def from_csv(path: str | Path) -> Reference:
    """Columns ``t,x,y,z`` (s and m, base frame), a header row, linearly interpolated and held
    after the last row. Refuses files with fewer than two rows or non-increasing time."""
    p = Path(path)
    if not p.is_file():
        raise ReferenceError(f"trajectory file not found: {p}")
    if p.stat().st_size > MAX_CSV_BYTES:
        raise ReferenceError(f"trajectory file {p} is larger than {MAX_CSV_BYTES} bytes")
    rows = []
    with p.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or [h.strip().lower() for h in header[:4]] != ["t", "x", "y", "z"]:
            raise ReferenceError(f"{p}: the first row must be the header t,x,y,z")
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < 4:
                raise ReferenceError(f"{p}:{lineno}: expected 4 columns t,x,y,z, got {len(row)}")
            try:
                vals = [float(c) for c in row[:4]]
            except ValueError:
                raise ReferenceError(f"{p}:{lineno}: not a number in {row[:4]}") from None
            if not all(math.isfinite(v) for v in vals):
                raise ReferenceError(f"{p}:{lineno}: non-finite value in {row[:4]}")
            rows.append(vals)
    if len(rows) < 2:
        raise ReferenceError(f"{p}: needs at least two rows of t,x,y,z, found {len(rows)}")
    data = np.asarray(rows)
    t = data[:, 0]
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        i = int(bad[0])
        raise ReferenceError(
            f"{p}: time must increase strictly; row {i + 3} has t={t[i + 1]} after t={t[i]}"
        )
    xyz = data[:, 1:4]
    t0 = t[0]

    def path_fn(s):
        return interp_points(np.asarray(s, dtype=float) + t0, t, xyz)

    return Reference("csv", path_fn, {"file": str(p), "rows": len(rows)})


def rest(point_m) -> Reference:
    """A leader held still at ``point_m`` (the operator who parks the target): the estimators'
    steady state, which no moving path measures."""
    p = np.asarray(point_m, dtype=float)

    def path(s):
        return np.broadcast_to(p, np.shape(s) + (3,)).copy()

    return Reference("rest", path, {"point_m": p.tolist()}, ramp_s=0.0)


def jumps(
    rng: np.random.Generator,
    start_m=LISSAJOUS_CENTRE_M,
    dwell_s: float = JUMPS_DWELL_S,
    limits: MotionLimits = MotionLimits(),
    dt_s: float = 0.004,
) -> Reference:
    """A fast operator: the goal jumps every ``dwell_s`` to a point drawn uniformly from
    ``JUMPS_BOX_M``, and the target follows it under ``limits`` (as a dragged target does in
    the playground). It starts at rest at ``start_m`` (so it needs no ramp) and is simulated
    every ``dt_s`` as far as it is asked for, then interpolated."""
    box = np.asarray(JUMPS_BOX_M)
    per_dwell = max(1, round(dwell_s / dt_s))
    xs = [np.asarray(start_m, dtype=float)]
    state = {"pos": xs[0], "vel": np.zeros(3), "goal": xs[0]}
    zero = np.zeros(3)
    first_goals = [rng.uniform(box[:, 0], box[:, 1]) for _ in range(4)]
    pending = list(first_goals)

    def extend(t_end_s: float) -> None:
        while (len(xs) - 1) * dt_s < t_end_s:
            k = len(xs) - 1
            if k % per_dwell == 0 and k:  # the first dwell rests at the start
                state["goal"] = pending.pop(0) if pending else rng.uniform(box[:, 0], box[:, 1])
            state["pos"], state["vel"] = limits.step(
                state["pos"], state["vel"], state["goal"], zero, dt_s
            )
            xs.append(state["pos"])

    def path(s):
        s = np.asarray(s, dtype=float)
        extend(float(np.max(s, initial=0.0)) + dt_s)
        return interp_points(s, np.arange(len(xs)) * dt_s, np.asarray(xs))

    params = {"dwell_s": dwell_s, "first_goals_m": np.round(first_goals, 4).tolist(),
              "speed_m_s": limits.speed_m_s, "accel_m_s2": limits.accel_m_s2}  # fmt: skip
    return Reference("jumps", path, params, ramp_s=0.0)


HAND_DURATION_S = 120.0
"""How long a ``hand`` reference's hand moves (then it holds): longer than any trial."""


def parse_trajectory(spec: str, seed: int = 0) -> Reference:
    """``lissajous``, ``figure8``, ``jumps`` and ``hand`` (each drawn from ``seed``),
    ``circle:RADIUS_M:HZ``, ``rest:X:Y:Z`` or ``csv:PATH``."""
    name, _, args = spec.partition(":")
    if name == "lissajous" and not args:
        return lissajous()
    if name == "figure8" and not args:
        # Offset the stream so a trajectory seed never equals a channel seed's stream.
        return figure8(np.random.default_rng([seed, 8]))
    if name == "jumps" and not args:
        return jumps(np.random.default_rng([seed, 11]))
    if name == "hand" and not args:
        from drrl_core.hand import random_drag  # (hand.py builds on this module)

        return random_drag(np.random.default_rng([seed, 13]), HAND_DURATION_S)
    if name == "circle":
        parts = args.split(":")
        if len(parts) != 2:
            raise ReferenceError(f"circle needs circle:RADIUS_M:HZ, got {spec!r}")
        try:
            r, hz = float(parts[0]), float(parts[1])
        except ValueError:
            raise ReferenceError(f"circle:RADIUS_M:HZ needs numbers, got {spec!r}") from None
        return circle(r, hz)
    if name == "rest":
        parts = args.split(":")
        try:
            point = [float(v) for v in parts]
        except ValueError:
            raise ReferenceError(f"rest:X:Y:Z needs numbers (m), got {spec!r}") from None
        if len(point) != 3 or not all(math.isfinite(v) for v in point):
            raise ReferenceError(
                f"rest needs rest:X:Y:Z with three finite numbers (m), got {spec!r}"
            )
        return rest(point)
    if name == "csv" and args:
        return from_csv(args)
    raise ReferenceError(
        f"unknown trajectory {spec!r}: use lissajous, figure8, jumps, hand, circle:RADIUS_M:HZ, "
        "rest:X:Y:Z or csv:PATH"
    )

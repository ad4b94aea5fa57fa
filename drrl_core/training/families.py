"""The training families of leader references: randomised paths drawn from a training bank's
own generator (:mod:`drrl_core.training.banks`), none containing an evaluation reference
(those are named specs with seeds 0-2, 100-102; docs/benchmark.md, "Out-of-family references
and training data"). Speeds run from near rest to the evaluation Lissajous's 1 m/s peak.
"""

from __future__ import annotations

import math

import numpy as np

from drrl_core.references import MotionLimits, Reference


def random_lissajous(rng: np.random.Generator) -> Reference:
    """A randomized Lissajous-type curve for training: x(s) = c + a sin(w s + phi) per axis,
    centre x in [0.33, 0.47], y in [-0.08, 0.08], z in [0.35, 0.5] m; amplitudes x, y in
    [0.08, 0.22] m, z in [0, 0.04] m; angular frequencies x, y in [1.5, 4.5] rad/s, z in
    [0.5, 1.5] rad/s; random phases. The paper's training figure-8s are far slower than its
    evaluation Lissajous; this family covers the evaluation curve's speed (0.2 m at 3 and
    4 rad/s) without containing it on purpose."""
    c = np.array([rng.uniform(0.33, 0.47), rng.uniform(-0.08, 0.08), rng.uniform(0.35, 0.5)])
    a = np.array([rng.uniform(0.08, 0.22), rng.uniform(0.08, 0.22), rng.uniform(0.0, 0.04)])
    w = np.array([rng.uniform(1.5, 4.5), rng.uniform(1.5, 4.5), rng.uniform(0.5, 1.5)])
    ph = rng.uniform(0, 2 * math.pi, size=3)

    def path(s):
        s = np.asarray(s, dtype=float)[..., None]
        return c + a * np.sin(w * s + ph)

    params = {"centre_m": c.tolist(), "amplitude_m": a.tolist(), "w_rad_s": w.tolist()}
    return Reference("random-lissajous", path, params)


# -- beyond the paper's family (the estimator issue): what operators do ------------------------
TRAIN_BOX_M = ((0.3, 0.55), (-0.22, 0.22), (0.25, 0.55))
"""Where the training families' points lie (inside the playground's workspace)."""


def random_circle(rng: np.random.Generator) -> Reference:
    """A circle, tilted up to 30 degrees, radius 0.03-0.12 m, from 0.02 revolutions a second
    (log-uniform) up to 1.2, 0.9 m/s or 4 m/s^2, either direction."""
    box = np.asarray(TRAIN_BOX_M)
    r = rng.uniform(0.03, 0.12)
    # Speed at most 0.9 m/s and centripetal acceleration at most the operator's 4 m/s^2.
    w_max = min(2 * math.pi * 1.2, 0.9 / r, math.sqrt(MotionLimits().accel_m_s2 / r))
    hz = math.exp(rng.uniform(math.log(0.02), math.log(w_max / (2 * math.pi))))
    c = rng.uniform(box[:, 0] + r, box[:, 1] - r)
    tilt = rng.uniform(0, math.radians(30))
    yaw = rng.uniform(0, 2 * math.pi)
    u = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    v = np.cross([0.0, 0.0, 1.0], u) * math.cos(tilt) + np.array([0.0, 0.0, math.sin(tilt)])
    w = 2 * math.pi * hz * rng.choice([-1.0, 1.0])
    ph = rng.uniform(0, 2 * math.pi)

    def path(s):
        a = w * np.asarray(s, dtype=float)[..., None] + ph
        return c + r * (np.cos(a) * u + np.sin(a) * v)

    return Reference("random-circle", path, {"centre_m": c.tolist(), "radius_m": r, "hz": hz})


def _min_jerk(u: np.ndarray) -> np.ndarray:
    """The minimum-jerk blend 10u^3 - 15u^4 + 6u^5 of u in [0, 1] (Flash and Hogan, 1985)."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u * u)


def random_reaches(rng: np.random.Generator, duration_s: float = 120.0) -> Reference:
    """Minimum-jerk reaches between points drawn in ``TRAIN_BOX_M``, each at a peak speed of
    0.02-1.0 m/s (log-uniform) and at most 4 m/s^2, with pauses of 0-2 s between them (slow
    drifts and stops at the low end)."""
    box = np.asarray(TRAIN_BOX_M)
    knots_t, knots_x = [0.0], [rng.uniform(box[:, 0], box[:, 1])]
    while knots_t[-1] < duration_s:
        pause = rng.uniform(0.0, 2.0) * (rng.random() < 0.7)
        goal = rng.uniform(box[:, 0], box[:, 1])
        d = float(np.linalg.norm(goal - knots_x[-1]))
        peak = math.exp(rng.uniform(math.log(0.02), 0.0))
        # A minimum-jerk reach of length d and time T peaks at 1.875 d / T in speed and at
        # 5.77 d / T^2 in acceleration: keep it within the operator's 4 m/s^2 (MotionLimits).
        span = max(1.875 * d / peak, math.sqrt(5.77 * d / MotionLimits().accel_m_s2), 0.2)
        knots_t += [knots_t[-1] + pause, knots_t[-1] + pause + span]
        knots_x += [knots_x[-1], goal]
    t_k, x_k = np.asarray(knots_t), np.asarray(knots_x)

    def path(s):
        s = np.asarray(s, dtype=float)
        i = np.clip(np.searchsorted(t_k, s, side="right") - 1, 0, len(t_k) - 2)
        span = t_k[i + 1] - t_k[i]
        u = np.where(span > 0, (s - t_k[i]) / np.where(span > 0, span, 1.0), 1.0)
        b = _min_jerk(u)[..., None]
        return x_k[i] + b * (x_k[i + 1] - x_k[i])

    return Reference("random-reaches", path, {"reaches": int((len(t_k) - 1) // 2)}, ramp_s=0.0)


def random_spline(rng: np.random.Generator, duration_s: float = 120.0) -> Reference:
    """A smooth random path: a Catmull-Rom spline through points drawn in ``TRAIN_BOX_M``
    0.7-5 s apart (one spacing per path, so speeds from a slow drift to about 1 m/s)."""
    box = np.asarray(TRAIN_BOX_M)
    gap = math.exp(rng.uniform(math.log(0.7), math.log(5.0)))
    n = int(duration_s / gap) + 4
    pts = rng.uniform(box[:, 0], box[:, 1], size=(n, 3))
    # Shrink toward the box centre so the spline's overshoot stays inside the box.
    mid = box.mean(axis=1)
    pts = mid + 0.8 * (pts - mid)

    def path(s):
        s = np.asarray(s, dtype=float)
        f = np.clip(s / gap, 0.0, n - 3 - 1e-9)
        i = np.floor(f).astype(int)
        u = (f - i)[..., None]
        p0, p1, p2, p3 = pts[i], pts[i + 1], pts[i + 2], pts[i + 3]
        return 0.5 * (2 * p1 + (p2 - p0) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2
                      + (3 * p1 - p0 - 3 * p2 + p3) * u**3)  # fmt: skip

    return Reference("random-spline", path, {"spacing_s": gap})

"""An operator's hand dragging the playground's gizmo: a reference family and its generator.

A hand moves between points of the workspace with a bell-shaped speed (a minimum-jerk
profile, Flash and Hogan 1985; 0.05-0.6 m/s peak), overshoots a little and corrects, rests
between moves and trembles (1-3 mm at 8-12 Hz, physiological tremor); the gizmo reports it
at :data:`GIZMO_HZ`, and the playground's :class:`~drrl_core.operator.TargetGenerator`
(drag mode, its motion limits) turns those updates into the leader's target. The dragged
path of the tables (``tools/operator_path.py``, seed 0) is one draw; training banks draw
their own (:func:`random_drag`, from the bank's seed).
"""

from __future__ import annotations

import math

import numpy as np

from drrl_core import references
from drrl_core.operator import START_TARGET_M, TargetGenerator, clamp_target
from drrl_core.timing import CONTROL_PERIOD_S

GIZMO_HZ = 30.0
"""How often the browser's gizmo reports the hand's position."""
BOX_M = ((0.33, 0.52), (-0.2, 0.2), (0.28, 0.48))
"""Where the hand's moves end: the middle of the playground's workspace."""


def hand_path(rng: np.random.Generator, duration_s: float,
              start_m=START_TARGET_M) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The hand's position at the gizmo's update times: (times (N,), positions (N, 3))."""
    box = np.asarray(BOX_M)
    t = np.arange(0.0, duration_s, 1.0 / GIZMO_HZ)
    x = np.empty((len(t), 3))
    pos = np.asarray(start_m, dtype=float)
    i = 0
    while i < len(t):
        rest = rng.uniform(0.3, 2.5)
        goal = rng.uniform(box[:, 0], box[:, 1])
        over = goal + (goal - pos) * rng.uniform(0.0, 0.12)  # overshoot, then correct
        for target, frac in ((over, 1.0), (goal, 0.25)):
            d = float(np.linalg.norm(target - pos))
            peak = rng.uniform(0.05, 0.6)
            # A minimum-jerk move of length d peaks at 1.875 d / T.
            span = max(1.875 * d / peak, 0.15) * frac**0.5
            n = max(1, int(span * GIZMO_HZ))
            u = np.linspace(0, 1, n + 1)[1:]
            b = u**3 * (10 - 15 * u + 6 * u * u)
            for bb in b:
                if i >= len(t):
                    break
                x[i] = pos + bb * (target - pos)
                i += 1
            pos = target
        for _ in range(int(rest * GIZMO_HZ)):
            if i >= len(t):
                break
            x[i] = pos
            i += 1
    f = rng.uniform(8, 12, 3)
    a = rng.uniform(0.001, 0.003, 3)
    ph = rng.uniform(0, 2 * math.pi, 3)
    x = x + a * np.sin(2 * math.pi * f * t[:, None] + ph)
    return t, np.array([clamp_target(p) for p in x])


def dragged_target(rng: np.random.Generator, duration_s: float,
                   start_m=START_TARGET_M) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The leader's target every control period while the hand drags the gizmo: the gizmo's
    last update is the drag-mode generator's goal (times (K,), positions (K, 3))."""
    t_g, x_g = hand_path(rng, duration_s, start_m)
    gen = TargetGenerator(start_m, mode="drag")
    steps = int(duration_s / CONTROL_PERIOD_S)
    t = np.arange(steps) * CONTROL_PERIOD_S
    x = np.empty((steps, 3))
    j = 0
    for k in range(steps):
        while j + 1 < len(t_g) and t_g[j + 1] <= t[k]:
            j += 1
        gen.goal_m = x_g[j]
        x[k] = gen(t[k]) if k else gen.position_m
    return t, x


def random_drag(rng: np.random.Generator, duration_s: float = 120.0) -> references.Reference:
    """A training draw of the dragged target, from a random start in :data:`BOX_M` (held
    after ``duration_s``; no ramp: the target starts at rest)."""
    box = np.asarray(BOX_M)
    start = rng.uniform(box[:, 0], box[:, 1])
    t, x = dragged_target(rng, duration_s, start)

    def path(s):
        return references.interp_points(np.asarray(s, dtype=float), t, x)

    return references.Reference("random-drag", path, {"duration_s": duration_s}, ramp_s=0.0)

"""The estimator trainer's closed-loop validation: ``drrl-nominal`` with the network being
trained in the simulated loop (:func:`drrl_core.evaluate.simulate`) on references and seeds
that the evaluation never uses (:mod:`drrl_core.training.estimator`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from drrl_core import ik, references
from drrl_core.channel import PAPER_DELAYS
from drrl_core.controllers import learned
from drrl_core.estimators.lstm import FastARLSTM
from drrl_core.evaluate import LOOKAHEAD_STEPS, simulate
from drrl_core.loop import LoopCfg
from drrl_core.timing import CONTROL_PERIOD_S, steps_of
from drrl_core.training import families
from drrl_core.training.banks import load_paths, save_paths

if TYPE_CHECKING:
    from drrl_core.training.estimator import TrainCfg

VALIDATION_SEEDS = (200, 201)  # never an evaluation seed (0-2, and 100-102 off the family)
VALIDATION_REFS = (f"figure8/seed{VALIDATION_SEEDS[0]}",
                   f"random-lissajous/seed{VALIDATION_SEEDS[1]}",
                   f"random-reaches/seed{VALIDATION_SEEDS[1]}")  # fmt: skip
VALIDATION_PROTOCOL = 3  # bumped when the validation's meaning changes (resume resets best)
EDGE_SEED = 300
EDGE_PROTOCOL = 4
"""The validation protocol with :data:`EDGE_REF` among the references (one draw)."""


def edge_ref(draw: int) -> str:
    """The name of the fast edge reference of ``draw`` (numpy seed ``EDGE_SEED + draw``)."""
    return f"edge-lissajous/seed{EDGE_SEED + draw}"


EDGE_REF = edge_ref(0)
"""The validation's optional fourth reference (``TrainCfg.val_edge``): the training
Lissajous family near its fast end, at the evaluation curve's speed (:func:`edge_lissajous`)."""


def edge_lissajous(rng: np.random.Generator) -> references.Reference:
    """The evaluation curve's amplitudes and angular frequencies (docs/benchmark.md: 0.2 m
    at 3 and 4 rad/s, 0.02 m at 1 rad/s) with a centre (the training Lissajous family's
    range) and phases drawn: a point of the training Lissajous family near its fast end (its
    box reaches 0.22 m at 4.5 rad/s), with the evaluation curve's speed and not its path."""
    c = np.array([rng.uniform(0.33, 0.47), rng.uniform(-0.08, 0.08), rng.uniform(0.35, 0.5)])
    a, w = np.array([0.2, 0.2, 0.02]), np.array([3.0, 4.0, 1.0])
    ph = rng.uniform(0, 2 * math.pi, size=3)

    def path(s):
        s = np.asarray(s, dtype=float)[..., None]
        return c + a * np.sin(w * s + ph)

    return references.Reference("edge-lissajous", path, {"centre_m": c.tolist()})


def validation_refs(cfg: TrainCfg) -> tuple[str, ...]:
    """The names of the validation's references (the edge draws last, with ``val_edge``;
    the first is :data:`EDGE_REF`)."""
    edges = tuple(edge_ref(i) for i in range(cfg.val_edge_draws)) if cfg.val_edge else ()
    return VALIDATION_REFS + edges


def validation_protocol(cfg: TrainCfg) -> int | str:
    """What a checkpoint's best score was measured by (resume keeps it only if the same)."""
    if not cfg.val_edge:
        return VALIDATION_PROTOCOL
    return EDGE_PROTOCOL if cfg.val_edge_draws == 1 else f"{EDGE_PROTOCOL}x{cfg.val_edge_draws}"


def validation_paths(cfg: TrainCfg, cache_dir: Path | None) -> list[tuple[str, ik.LeaderPath]]:
    """A figure-8, a randomized Lissajous curve and operator reaches (and, with
    ``val_edge``, ``val_edge_draws`` of the fast :func:`edge_lissajous`), from seeds the
    evaluation never uses."""
    steps = steps_of(cfg.val_duration_s) + LOOKAHEAD_STEPS
    names = list(validation_refs(cfg))
    tag = ("e" if cfg.val_edge_draws == 1 else f"e{cfg.val_edge_draws}") if cfg.val_edge else ""
    cache = cache_dir / f"val_paths_v3{tag}_T{steps}.npz" if cache_dir is not None else None
    if cache is not None and cache.is_file():
        return list(zip(names, load_paths(cache)[0], strict=True))
    solver = ik.LeaderIK()
    refs = [
        references.parse_trajectory("figure8", VALIDATION_SEEDS[0]),
        families.random_lissajous(np.random.default_rng([VALIDATION_SEEDS[1], 0x11])),
        families.random_reaches(np.random.default_rng([VALIDATION_SEEDS[1], 0x12])),
    ]
    if cfg.val_edge:
        refs += [edge_lissajous(np.random.default_rng([EDGE_SEED + i, 0x13]))
                 for i in range(cfg.val_edge_draws)]  # fmt: skip
    paths = [ik.solve_path(r, steps, CONTROL_PERIOD_S, solver) for r in refs]
    if cache is not None:
        save_paths(cache, paths, names)
    return list(zip(names, paths, strict=True))


def validate(fast: FastARLSTM, paths, cfg: TrainCfg, dyn=None) -> dict:
    """Closed-loop validation: ``drrl-nominal`` with ``fast`` in the simulated loop, the three
    paper delays under ``resample``; returns the mean tracking error and estimate RMSE, and
    the mean error of each reference (``val_by_ref_m``)."""
    steps = steps_of(cfg.val_duration_s)
    errs, est, by_ref = [], [], {}
    with learned.using_net(fast):
        for n, (name, path) in enumerate(paths):
            own = []
            for d, delay in enumerate(PAPER_DELAYS):
                res = simulate(
                    "drrl-nominal", LoopCfg(delay=delay), path, steps, 1000 + 10 * n + d, dyn
                )
                m = res.metrics
                own.append(m["mean_m"] if not m["diverged"] else 1.0)
                est.append(m["est_rmse_rad"])
            errs += own
            by_ref[name] = float(np.mean(own))
    return {"val_mean_m": float(np.mean(errs)), "val_est_rmse_rad": float(np.mean(est)),
            "val_by_ref_m": by_ref}  # fmt: skip

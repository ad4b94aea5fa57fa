"""Write an operator-like ``csv:`` reference: a hand dragging the playground's gizmo.

    python tools/operator_path.py results/references/operator-drag.csv

The hand and the gizmo are :mod:`drrl_core.hand`'s (minimum-jerk moves with overshoots and
corrections, rests, 8-12 Hz tremor, 30 Hz updates through the drag-mode target generator),
sampled here every control period. Seed 0 is the tables' draw; training banks draw their own
(``drrl train-estimator --bank-drag N``, from the bank's seed).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from drrl_core.hand import dragged_target


def operator_csv(path: Path, seed: int = 0, duration_s: float = 60.0) -> None:
    t, x = dragged_target(np.random.default_rng([seed, 0x0DAC]), duration_s)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "x", "y", "z"])
        for tk, p in zip(t, x, strict=True):
            w.writerow([f"{tk:.3f}", *(f"{v:.6f}" for v in p)])


if __name__ == "__main__":
    operator_csv(Path(sys.argv[1] if len(sys.argv) > 1 else "results/references/operator-drag.csv"))

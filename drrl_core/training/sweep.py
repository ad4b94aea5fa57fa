"""Training sweeps: one run per seed, in parallel, and the best by closed-loop validation
shipped.

Each seed trains in ``OUT/seedS`` (its own checkpoints, log and summary), as a task of
:func:`drrl_core.parallel.run_tasks`: a local process or a Ray task. A Ray task carries the
weights files its training needs (the residual trains on the frozen shipped estimator) and
returns its run folder's small files (logs, summaries, the best weights; not the replay
buffer), which are written into ``OUT/seedS`` here: no shared file system is assumed.
``OUT/sweep.json`` records every seed's validation score; it is attached to the shipped
weights' ``.json``.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drrl_core import parallel
from drrl_core.controllers import weights
from drrl_core.training.run import RunDir

RETURNED_SUFFIXES = (".json", ".csv", ".pt")
"""What a remote seed sends back (a checkpoint's replay buffer stays there)."""


@dataclass(frozen=True)
class Trainer:
    """How to train one seed of a trainer and read its validation score."""

    name: str
    train: Callable[[Any, int, Path], dict]
    """``train(cfg, seed, out)`` -> the run's summary (module-level: tasks pickle it)."""
    score: Callable[[dict], float]
    """The closed-loop validation score in a summary."""
    higher_is_better: bool
    needs_weights: tuple[str, ...] = ()
    """Shipped weights files the training reads (sent with a Ray task)."""


def _seed_task(trainer: Trainer, cfg: Any, seed: int, out: str,
               files: dict[str, bytes] | None) -> tuple[dict, dict[str, bytes]]:  # fmt: skip
    if files is None:  # a local process: the run folder is on this file system
        return trainer.train(cfg, seed, Path(out)), {}
    with tempfile.TemporaryDirectory(prefix="drrl-seed-") as d:
        wdir, run_dir = Path(d) / "weights", Path(d) / "run"
        wdir.mkdir()
        for name, data in files.items():
            (wdir / name).write_bytes(data)
        with weights.use_dir(wdir):
            summary = trainer.train(cfg, seed, run_dir)
        back = {p.name: p.read_bytes() for p in run_dir.iterdir()
                if p.suffix in RETURNED_SUFFIXES and p.name != "last.pt"}  # fmt: skip
        return summary, back


def train_seeds(trainer: Trainer, cfg: Any, seeds: list[int], out: Path, workers: int = 1,
                ray: str | None = None, on_done=None) -> dict:  # fmt: skip
    """Train every seed; returns (and writes to ``OUT/sweep.json``) every seed's score and
    the best seed. A seed whose worker died twice or that raised is reported, not fatal."""
    if len(set(seeds)) != len(seeds) or not seeds:
        raise ValueError(f"--seeds needs distinct seeds, got {seeds}")
    rd = RunDir(out)
    files = weights.file_bytes(list(trainer.needs_weights)) if ray is not None else None
    tasks = [parallel.Task(f"seed{s}", _seed_task, (trainer, cfg, s, str(rd / f"seed{s}"), files))
             for s in seeds]  # fmt: skip
    outcomes = parallel.run_tasks(tasks, workers=workers, ray=ray, on_done=on_done)
    table, best_seed = {}, None
    best = -math.inf if trainer.higher_is_better else math.inf
    for seed, o in zip(seeds, outcomes, strict=True):
        if not o.ok:
            table[str(seed)] = {"error": o.error, "attempts": o.attempts}
            continue
        summary, back = o.value
        seed_dir = rd / f"seed{seed}"
        seed_dir.mkdir(parents=True, exist_ok=True)
        for name, data in back.items():
            (seed_dir / name).write_bytes(data)
        score = float(trainer.score(summary))
        table[str(seed)] = {"validation": score, "summary": summary}
        if (score > best) if trainer.higher_is_better else (score < best):
            best, best_seed = score, seed
    report = {"trainer": trainer.name, "seeds": table, "best_seed": best_seed,
              "best_validation": None if best_seed is None else best,
              "higher_is_better": trainer.higher_is_better}  # fmt: skip
    rd.write_json("sweep.json", report)
    if best_seed is not None:  # shipped with the best seed's weights
        RunDir(rd / f"seed{best_seed}").write_json("sweep.json", report)
    return report

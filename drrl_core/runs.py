"""The runs of one ``drrl eval``: their grid, their identity, their cache, and where they run.

A run is (controller, delay, seed) inside an :class:`~drrl_core.evaluate.EvalCfg`. Its
identity (:func:`run_key`) is everything that decides its result: the source of
``drrl_core``, the controller and the content of the weights files it loads, the delay spec
(a trace's delays included), the solved leader path (so a ``csv:`` file's content and the IK
count), the seed, the trial length and every field of the loop setting. Finished runs are
kept in ``OUT/.runs/`` (the run's entry of ``results.json`` and its trace) as they end, so a
re-run with the same ``--out`` skips them and an interrupted sweep loses nothing that
finished.

The runs themselves (:func:`drrl_core.evaluate.trial`) go through
:func:`drrl_core.parallel.run_tasks`: inline, in local processes, or as Ray tasks that carry
their leader path and weights files.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

import drrl_core
from drrl_core import ik
from drrl_core.channel import DelaySpec
from drrl_core.controllers import get_spec, weights
from drrl_core.loop import LoopCfg

RUNS_DIR = ".runs"
"""Under ``--out``: one ``KEY.json`` (the run's entry) and ``KEY.npz`` (its trace) a run."""
TRAINERS_DIR = "training"
"""The package folder of the trainers, outside the code digest (``code_digest``)."""


@dataclass(frozen=True)
class RunSpec:
    controller: str
    delay: DelaySpec
    seed: int

    @property
    def label(self) -> str:
        return f"{self.controller} {self.delay.text} s{self.seed}"


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def weights_digest(controller: str) -> dict[str, str]:
    """SHA-256 of each weights file the controller loads (and the config beside it)."""
    out = {}
    for name in get_spec(controller).weights:
        for p in (weights.shipped(name), weights.shipped(name).with_suffix(".json")):
            out[p.name] = _sha(p.read_bytes()) if p.is_file() else "missing"
    return out


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """SHA-256 over the source of ``drrl_core`` a run executes: a change of it reruns every
    run (a cached result is only as good as the code that made it). The trainers
    (``training/``) are left out: no run imports them, and what they make reaches a run
    only through a weights file, whose digest is in the key."""
    root = Path(drrl_core.__file__).parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        if p.relative_to(root).parts[0] == TRAINERS_DIR:
            continue
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def run_key(spec: RunSpec, loop: LoopCfg, path: ik.LeaderPath, trajectory: str,
            num_steps: int) -> str:  # fmt: skip
    """A digest of everything that defines the run (see the module docstring)."""
    loop_fields = {**loop.to_dict(), "delay": None}
    ident = {
        "controller": spec.controller,
        "weights": weights_digest(spec.controller),
        "delay": spec.delay.text,
        "delay_trace": _sha(np.asarray(spec.delay.trace_ms).tobytes()) if spec.delay.trace_ms
        else None,
        "trajectory": trajectory,
        "path": _sha(np.ascontiguousarray(path.q[:num_steps]).tobytes()),
        "seed": spec.seed,
        "steps": num_steps,
        "loop": loop_fields,
        "drrl": drrl_core.__version__,
        "code": code_digest(),
    }  # fmt: skip
    return _sha(json.dumps(ident, sort_keys=True).encode())[:24]


class RunCache:
    """Finished runs under ``OUT/.runs``: the entry of ``results.json`` and the trace, rebuilt
    by ``trace_type`` from its arrays (:class:`~drrl_core.evaluate.Trace`)."""

    def __init__(self, out_dir: Path | None, trace_type: Callable[..., Any]):
        self.dir = Path(out_dir) / RUNS_DIR if out_dir is not None else None
        self.trace_type = trace_type

    def load(self, key: str):
        """(run entry, trace) or None."""
        if self.dir is None or not (self.dir / f"{key}.json").is_file():
            return None
        try:
            run = json.loads((self.dir / f"{key}.json").read_text())
            z = np.load(self.dir / f"{key}.npz")
            trace = self.trace_type(**{f: z[f] for f in z.files})
        except (OSError, ValueError, KeyError, TypeError):
            return None  # a damaged entry is run again
        return run, trace

    def save(self, key: str, run: dict, trace) -> None:
        if self.dir is None:
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        np.savez(self.dir / f"{key}.tmp.npz", **asdict(trace))
        (self.dir / f"{key}.tmp.npz").replace(self.dir / f"{key}.npz")
        (self.dir / f"{key}.tmp").write_text(json.dumps(run) + "\n")
        (self.dir / f"{key}.tmp").replace(self.dir / f"{key}.json")  # last: the run is complete

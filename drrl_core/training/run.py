"""What every training run needs, written once: its output folder, a CSV log appended on
resume, JSON files, a wall clock that survives resumes, the best-so-far, and shipping the
result into the package's weights.

Each trainer (estimator, residual, PMDC) keeps only what is its own: the model, its update
and its validation.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TypeVar

C = TypeVar("C")


def pick_preset(presets: Mapping[str, C], name: str, **overrides: Any) -> C:
    """The preset ``name`` with ``overrides`` applied (a ``ValueError`` names the choices)."""
    if name not in presets:
        raise ValueError(f"unknown preset {name!r}; presets: {', '.join(presets)}")
    return replace(presets[name], **overrides) if overrides else presets[name]


DEVICES = ("auto", "cpu", "cuda")
"""Where a trainer runs torch (``--device``)."""


def pick_device(name: str) -> str:
    """``auto``: CUDA where torch sees a GPU, else the CPU; ``cuda`` without one is refused."""
    import torch

    if name not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {name!r}")
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: torch sees no CUDA device here (use auto or cpu)")
    return name


class CsvLog:
    """A CSV log with a fixed header, flushed every row; appended to on resume."""

    def __init__(self, path: Path, header: list[str], append: bool):
        append = append and path.is_file()
        self._f = path.open("a" if append else "w", newline="")
        self._w = csv.writer(self._f)
        if not append:
            self._w.writerow(header)
        self._f.flush()

    def row(self, values: list) -> None:
        self._w.writerow(values)
        self._f.flush()

    def close(self) -> None:
        self._f.close()


class WallClock:
    """Seconds of training across sessions: ``prior_s`` from the checkpoint plus this one."""

    def __init__(self, prior_s: float = 0.0, limit_s: float = math.inf):
        self.prior_s = prior_s
        self.limit_s = limit_s
        self._t0 = time.perf_counter()

    @property
    def elapsed_s(self) -> float:
        return self.prior_s + time.perf_counter() - self._t0

    @property
    def expired(self) -> bool:
        """Past the wall-time stop (the run then ends, keeping its best)."""
        return self.elapsed_s > self.limit_s


@dataclass
class Best:
    """The best validation score so far (``higher`` better or lower)."""

    higher: bool = True
    value: float = field(default=-math.inf)
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.higher and self.value == -math.inf:
            self.value = math.inf

    def offer(self, value: float, **info: Any) -> bool:
        """Keep ``value`` if it beats the best; True when it does."""
        better = value > self.value if self.higher else value < self.value
        if better:
            self.value, self.info = float(value), {**info}
        return better


class RunDir:
    """A run's output folder. ``resume`` needs ``checkpoint`` to exist there: checked before
    any work, so a mistyped ``--out`` fails at once."""

    def __init__(self, path: Path, resume: bool = False, checkpoint: str | None = None):
        self.path = Path(path)
        self.resume = resume
        if resume and checkpoint is not None and not (self.path / checkpoint).is_file():
            raise FileNotFoundError(f"--resume: no checkpoint at {self.path / checkpoint}")
        self.path.mkdir(parents=True, exist_ok=True)

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    def write_json(self, name: str, obj: Any) -> Path:
        p = self.path / name
        p.write_text(json.dumps(obj, indent=1) + "\n")
        return p

    def read_json(self, name: str) -> Any:
        return json.loads((self.path / name).read_text())

    def log(self, name: str, header: list[str]) -> CsvLog:
        return CsvLog(self.path / name, header, append=self.resume)


def ship(
    run_dir: Path,
    files: Mapping[str, Path],
    attach: Mapping[str, str] | None = None,
    check: Callable[[Path], object] | None = None,
) -> list[Path]:
    """Copy each ``run_dir/NAME.pt`` of ``files`` (and the ``.json`` beside it) to its
    destination. ``attach`` adds run files to the shipped ``.json`` ({key: file name}), so that
    the shipped config records the run's budget, seed and summary; ``check(src)`` refuses a
    file that does not load before anything is copied."""
    run_dir = Path(run_dir)
    srcs = {run_dir / name: Path(dest) for name, dest in files.items()}
    for src in srcs:
        for p in (src, src.with_suffix(".json")):
            if not p.is_file():
                raise FileNotFoundError(f"nothing to ship: {p} is missing")
        if check is not None:
            check(src)
    extra = {k: json.loads((run_dir / f).read_text()) for k, f in (attach or {}).items()
             if (run_dir / f).is_file()}  # fmt: skip
    shipped = []
    for src, dest in srcs.items():
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dest)
        meta = {**json.loads(src.with_suffix(".json").read_text()), **extra}
        dest.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
        shipped.append(dest)
    return shipped

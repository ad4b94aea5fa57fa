"""Banks of solved leader paths for training and validation: the IK runs once per bank and
the result is cached as ``.npz``.

IK costs about 0.2 ms a control step, so every trainer solves its references once; the delay
realisations over them are cheap and drawn afresh. A bank mixes the paper's randomized
figure-8s (:func:`references.figure8`, DR-RL Appendix A) with the randomized Lissajous-type
family (:func:`references.random_lissajous`), each drawn from the bank's own seed (never an
evaluation seed: the evaluation's references are named specs with seeds 0, 1, 2).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drrl_core import ik, references
from drrl_core.timing import CONTROL_PERIOD_S

_FIELDS = ("q", "qd", "qdd", "x_m", "x_ref_m")
_FAMILIES: dict[str, Callable[[np.random.Generator], references.Reference]] = {
    "figure8": references.figure8,
    "lissajous": references.random_lissajous,
}


@dataclass(frozen=True)
class BankCfg:
    """Which references a bank holds."""

    seed: int = 1000
    """Seed of the bank's random references."""
    figure8: int = 8
    """Randomized figure-8s of the paper's training distribution."""
    lissajous: int = 24
    """Randomized Lissajous-type curves."""
    cache_dir: str | None = "runs/cache"
    """Where solved banks are cached (None: solve every time)."""

    def __post_init__(self) -> None:
        if self.figure8 < 0 or self.lissajous < 0 or self.figure8 + self.lissajous < 1:
            raise ValueError(
                f"a bank needs at least one reference, got figure8={self.figure8}, "
                f"lissajous={self.lissajous}"
            )

    @property
    def plan(self) -> list[str]:
        return ["figure8"] * self.figure8 + ["lissajous"] * self.lissajous


def save_paths(file: Path, paths: Sequence[ik.LeaderPath], kinds: Sequence[str]) -> None:
    file.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f: np.stack([getattr(p, f) for p in paths]) for f in _FIELDS}
    np.savez(file, kind=np.array(list(kinds)), **arrays)


def load_paths(file: Path) -> tuple[list[ik.LeaderPath], list[str]]:
    z = np.load(file, allow_pickle=False)
    paths = [
        ik.LeaderPath(CONTROL_PERIOD_S, *(z[f][i] for f in _FIELDS)) for i in range(len(z["q"]))
    ]
    return paths, [str(k) for k in z["kind"]]


class PathBank:
    """The solved paths of a :class:`BankCfg`, ``steps`` control steps each."""

    def __init__(
        self, cfg: BankCfg, steps: int, progress: Callable[[int, int], None] | None = None
    ):
        self.cfg = cfg
        self.steps = steps
        key = f"paths_s{cfg.seed}_f{cfg.figure8}_l{cfg.lissajous}_T{steps}.npz"
        cache = Path(cfg.cache_dir) / key if cfg.cache_dir else None
        if cache is not None and cache.is_file():
            self.paths, self.kinds = load_paths(cache)
            return
        rng = np.random.default_rng([cfg.seed, 0xBA4C])
        solver = ik.LeaderIK()
        self.paths, self.kinds = [], []
        plan = cfg.plan
        for kind in plan:
            while True:  # redraw the rare reference the arm cannot reach
                ref = _FAMILIES[kind](rng)
                try:
                    self.paths.append(ik.solve_path(ref, steps, CONTROL_PERIOD_S, solver))
                    break
                except references.ReferenceError:
                    continue
            self.kinds.append(kind)
            if progress:
                progress(len(self.paths), len(plan))
        if cache is not None:
            save_paths(cache, self.paths, self.kinds)

    def __len__(self) -> int:
        return len(self.paths)

    def stacked(self, field: str, dtype=np.float32) -> np.ndarray:
        """``field`` of every path as one (paths, steps, ...) array."""
        return np.stack([getattr(p, field) for p in self.paths]).astype(dtype)

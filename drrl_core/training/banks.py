"""Banks of solved leader paths for training and validation: the IK runs once per bank and
the result is cached as ``.npz``.

IK costs about 0.2 ms a control step, so every trainer solves its references once; the delay
realisations over them are cheap and drawn afresh. A bank mixes the paper's randomized
figure-8s (:func:`references.figure8`, DR-RL Appendix A), the randomized Lissajous-type
family (:func:`families.random_lissajous`) and what operators do (tilted circles,
minimum-jerk reaches with pauses, random splines, a hand dragging the gizmo), each drawn
from the bank's own seed (never an evaluation seed: the evaluation's references are named
specs with seeds 0-2 and 100-102).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drrl_core import hand, ik, references
from drrl_core.timing import CONTROL_PERIOD_S
from drrl_core.training import families

_FIELDS = ("q", "qd", "qdd", "x_m", "x_ref_m")
_FAMILIES: dict[str, Callable[[np.random.Generator], references.Reference]] = {
    "figure8": references.figure8,
    "lissajous": families.random_lissajous,
    "circle": families.random_circle,
    "reaches": families.random_reaches,
    "spline": families.random_spline,
    "drag": hand.random_drag,
}
FAMILIES = tuple(_FAMILIES)
"""The reference families a bank draws, in its plan's order (a count field each)."""


@dataclass(frozen=True)
class BankCfg:
    """Which references a bank holds."""

    seed: int = 1000
    """Seed of the bank's random references."""
    figure8: int = 8
    """Randomized figure-8s of the paper's training distribution."""
    lissajous: int = 24
    """Randomized Lissajous-type curves."""
    circle: int = 0
    """Tilted circles from near rest to 0.9 m/s."""
    reaches: int = 0
    """Minimum-jerk reaches between workspace points, with pauses."""
    spline: int = 0
    """Random smooth splines through workspace points."""
    drag: int = 0
    """A hand dragging the playground's gizmo (:mod:`drrl_core.hand`: tremor, 30 Hz updates,
    overshoots and corrections)."""
    cache_dir: str | None = "runs/cache"
    """Where solved banks are cached (None: solve every time)."""

    def __post_init__(self) -> None:
        counts = self.counts
        if any(n < 0 for n in counts.values()) or sum(counts.values()) < 1:
            raise ValueError(
                f"a bank needs at least one reference and no negative count, got {counts}"
            )

    @property
    def counts(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in _FAMILIES}

    @property
    def plan(self) -> list[str]:
        return [k for k, n in self.counts.items() for _ in range(n)]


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
        extra = "".join(f"_{k[0]}{n}" for k, n in list(cfg.counts.items())[2:] if n)
        key = f"paths_s{cfg.seed}_f{cfg.figure8}_l{cfg.lissajous}{extra}_T{steps}.npz"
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

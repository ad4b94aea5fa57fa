"""The shipped weights files and the one load-once cache every learned controller reads.

A learned controller loads its files here once per process (a server builds controllers on
every config change; the benchmark builds one per run). Training swaps in the model it is
training with :func:`override`, so that closed-loop validation runs the deployed controller's
own code on the new weights.

Your own weights (``drrl eval --weights DIR``, ``drrl serve --weights DIR``): :func:`weight_set`
reads a training run's folder (or a sweep's, or a folder of weights files named as the shipped
ones) into a :class:`WeightSet`, and :func:`use_set` makes :func:`shipped` answer with its
files. The parts the folder holds replace the shipped ones; the rest stay shipped
(:meth:`WeightSet.listing` says which came from where).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
"""The package's shipped weights (what ``--ship`` writes)."""
ESTIMATOR_FILE = WEIGHTS_DIR / "estimator.pt"
RESIDUAL_POLICY_FILE = WEIGHTS_DIR / "residual_policy.pt"
PMDC_SBSP_FILE = WEIGHTS_DIR / "pmdc_sbsp.pt"
PMDC_POLICY_FILE = WEIGHTS_DIR / "pmdc_policy.pt"

RUN_FILES = {"best.pt": "estimator", "best_policy.pt": "residual", "pmdc_sbsp.pt": "pmdc",
             "pmdc_policy.pt": "pmdc"}  # fmt: skip
"""The final weights a training run's folder holds (what ``--ship`` copies), and its kind:
``drrl train-estimator`` writes ``best.pt``, ``train-residual`` ``best_policy.pt``,
``train-pmdc`` both ``pmdc_*.pt``."""
SWEEP_FILE = "sweep.json"
"""A sweep's folder (``--seeds``): its ``best_seed`` names the run ``seedN`` that is used."""

T = TypeVar("T")
_CACHE: dict[tuple[str, Hashable], Any] = {}
_OVERRIDES: dict[str, list[Any]] = {}
_DIRS: list[Path | WeightSet] = []


class WeightSetError(ValueError):
    """A ``--weights`` folder that cannot be used (the message names the folder or file)."""


def shipped_names() -> list[str]:
    """The weights files the package ships (``estimator.pt``, ``residual_policy.pt``, ...)."""
    return sorted(p.name for p in WEIGHTS_DIR.glob("*.pt"))


@dataclass(frozen=True)
class WeightSet:
    """Weights files to load instead of the shipped ones of the same name."""

    dir: Path
    """The folder given (absolute)."""
    files: dict[str, Path]
    """The shipped file's name -> the file that replaces it."""
    what: str
    """What the folder is, in words (a residual run, a folder of weights files, ...)."""

    @property
    def name(self) -> str:
        return self.dir.name

    def listing(self) -> dict:
        """The set for ``results.json`` and the playground: where it is, what it is, and for
        each weights file the file loaded (``from``: ``yours`` or ``shipped``)."""
        names = sorted(set(shipped_names()) | set(self.files))
        files = {n: {"from": "yours", "file": str(self.files[n])} if n in self.files
                 else {"from": "shipped", "file": str(WEIGHTS_DIR / n)} for n in names}  # fmt: skip
        return {"dir": str(self.dir), "what": self.what, "replaces": sorted(self.files),
                "files": files}  # fmt: skip


def _residual_names(run_dir: Path) -> list[str]:
    """The shipped names a residual run's ``best_policy.pt`` replaces (as its ``--ship``):
    ``drrl``'s policy and its stage's own (``drrl-bc`` or ``drrl-sac``)."""
    from drrl_core.controllers.residual import BC_FILE, SAC_FILE

    cfg_file = run_dir / "train_config.json"
    stage = "sac"
    if cfg_file.is_file():
        try:
            stage = json.loads(cfg_file.read_text()).get("stage", "sac")
        except (ValueError, AttributeError) as e:
            raise WeightSetError(f"--weights: {cfg_file} is unreadable: {e}") from None
    return ["residual_policy.pt", BC_FILE if stage == "bc" else SAC_FILE]


def weight_set(path: Path | str) -> WeightSet:
    """The weights of folder ``path``: a training run's (its final files, :data:`RUN_FILES`),
    a sweep's (its best seed's run) or a folder of files named as the shipped ones. A
    ``WeightSetError`` names the folder, or the file that is missing."""
    d = Path(path).expanduser().resolve()
    if not d.is_dir():
        why = "not a folder" if d.exists() else "no such folder"
        raise WeightSetError(f"--weights {path}: {why} (give a training run's --out folder or "
                             "a folder of weights files)")  # fmt: skip
    sweep = d / SWEEP_FILE
    if sweep.is_file():
        try:
            best = json.loads(sweep.read_text()).get("best_seed")
        except (ValueError, AttributeError) as e:
            raise WeightSetError(f"--weights: {sweep} is unreadable: {e}") from None
        if best is None:
            raise WeightSetError(f"--weights: {sweep} names no best seed (no seed finished)")
        ws = weight_set(d / f"seed{best}")
        return WeightSet(ws.dir, ws.files, f"{ws.what}, the best seed ({best}) of the sweep {d}")
    files: dict[str, Path] = {}
    kinds = []
    for run_file, kind in RUN_FILES.items():
        if (d / run_file).is_file():
            names = _residual_names(d) if kind == "residual" else (
                ["estimator.pt"] if kind == "estimator" else [run_file])  # fmt: skip
            files.update({n: d / run_file for n in names})
            kinds.append(kind)
    known = set(shipped_names())
    for p in sorted(d.glob("*.pt")):
        if p.name in known and p.name not in files:
            files[p.name] = p
    has_pmdc = [n for n in ("pmdc_sbsp.pt", "pmdc_policy.pt") if n in files]
    if len(has_pmdc) == 1:
        other = ({"pmdc_sbsp.pt", "pmdc_policy.pt"} - set(has_pmdc)).pop()
        raise WeightSetError(f"--weights: {d / other} is missing (the predictor and the policy "
                             f"of PMDC are trained together; {has_pmdc[0]} is there)")  # fmt: skip
    if not files:
        raise WeightSetError(
            f"--weights {path}: no weights file in {d} (a training run writes best.pt "
            "(train-estimator), best_policy.pt (train-residual) or pmdc_sbsp.pt and "
            "pmdc_policy.pt (train-pmdc) when it ends; a folder of weights files holds "
            f"{', '.join(sorted(known))})"
        )
    for f in set(files.values()):
        meta = f.with_suffix(".json")
        if not meta.is_file():
            raise WeightSetError(f"--weights: {meta} is missing (the config beside {f.name}: "
                                 "its architecture)")  # fmt: skip
    what = (" and ".join(f"a {k} training run" for k in dict.fromkeys(kinds)) if kinds
            else "a folder of weights files")  # fmt: skip
    return WeightSet(d, files, what)


def shipped(name: str) -> Path:
    """The weights file ``name`` (e.g. ``estimator.pt``) that controllers load: the package's,
    those of the directory :func:`use_dir` points at, or the file of the :class:`WeightSet`
    :func:`use_set` made current that replaces it."""
    for source in reversed(_DIRS):
        if isinstance(source, WeightSet):
            if name in source.files:
                return source.files[name]
            continue  # a part the set does not hold: the shipped one (or an outer folder's)
        return source / name
    return WEIGHTS_DIR / name


@contextmanager
def use_set(ws: WeightSet | None) -> Iterator[WeightSet | None]:
    """Load the files of ``ws`` instead of the shipped ones of the same name (None: nothing
    changes)."""
    if ws is None:
        yield None
        return
    _DIRS.append(ws)
    try:
        yield ws
    finally:
        _DIRS.remove(ws)


SHIPPED_SUFFIX = "@shipped"
"""A learned controller's name with this suffix (``drrl@shipped``) is that controller on the
package's weights, whatever set is in use: the playground's A/B of the shipped policy against
yours (``drrl serve --weights DIR``)."""


def split_shipped(name: str) -> tuple[str, bool]:
    """``(controller, on the shipped weights?)`` of a name such as ``drrl@shipped``."""
    if name.endswith(SHIPPED_SUFFIX):
        return name[: -len(SHIPPED_SUFFIX)], True
    return name, False


@contextmanager
def shipped_only() -> Iterator[None]:
    """Load the package's own files, whatever :func:`use_set` is in force around it."""
    _DIRS.append(WEIGHTS_DIR)
    try:
        yield
    finally:
        _DIRS.pop()


def current_set() -> WeightSet | None:
    """The innermost :func:`use_set` in force, if any."""
    return next((s for s in reversed(_DIRS) if isinstance(s, WeightSet)), None)


@contextmanager
def use_dir(path: Path) -> Iterator[Path]:
    """Load the shipped weights from ``path`` (a remote worker that received the files with
    its task, or a test)."""
    _DIRS.append(Path(path))
    try:
        yield Path(path)
    finally:
        _DIRS.pop()


def file_bytes(names: list[str]) -> dict[str, bytes]:
    """The bytes of ``names`` and the ``.json`` beside each, to send with a task, under the
    shipped names (a :class:`WeightSet`'s ``best_policy.pt`` goes as ``residual_policy.pt``)."""
    out = {}
    for n in names:
        src = shipped(n)
        for p, as_name in ((src, n), (src.with_suffix(".json"), Path(n).with_suffix(".json").name)):
            if p.is_file():
                out[as_name] = p.read_bytes()
    return out


def cached(kind: str, key: Hashable, load: Callable[[], T]) -> T:
    """``load()``'s result for ``(kind, key)``, loaded once per process; an active
    :func:`override` of ``kind`` wins. A failing ``load`` caches nothing (its error names the
    file, and a fixed file loads on the next call)."""
    stack = _OVERRIDES.get(kind)
    if stack:
        return stack[-1]
    k = (kind, key)
    if k not in _CACHE:
        _CACHE[k] = load()
    return _CACHE[k]


@contextmanager
def override(kind: str, value: T) -> Iterator[T]:
    """Build the controllers of ``kind`` on ``value`` instead of the shipped files."""
    stack = _OVERRIDES.setdefault(kind, [])
    stack.append(value)
    try:
        yield value
    finally:
        stack.pop()


def clear() -> None:
    """Forget every loaded file (tests that rewrite a weights file)."""
    _CACHE.clear()


def shipped_twins(ws: WeightSet | None, names: list[str] | None = None) -> list[str]:
    """``NAME@shipped`` for each controller (of ``names``) that loads a file of ``ws``: the
    same controller on the package's weights (none without a set)."""
    return [] if ws is None else [n + SHIPPED_SUFFIX for n in users(ws, names)]


def users(ws: WeightSet, names: list[str] | None = None) -> list[str]:
    """The registered controllers (of ``names``) that load a file of ``ws``."""
    from drrl_core.controllers.registry import controller_names, get_spec

    return [n for n in (controller_names() if names is None else names)
            if set(get_spec(n).weights) & set(ws.files)]  # fmt: skip


def check_set(ws: WeightSet, names: list[str] | None = None) -> list[str]:
    """Build each controller (of ``names``) that loads a file of ``ws``, on them; returns
    those controllers. ``WeightSetError`` with the loaders' messages (each names its file:
    missing, damaged, or from another architecture) when one fails."""
    from drrl_core.controllers.registry import probe_controllers

    used = users(ws, names)
    with use_set(ws):
        _, failed = probe_controllers(used)
    if failed:
        raise WeightSetError(
            f"--weights {ws.dir}: " + "; ".join(f"{n}: {e}" for n, e in failed.items())
        )
    return used

"""The shipped weights files and the one load-once cache every learned controller reads.

A learned controller loads its files here once per process (a server builds controllers on
every config change; the benchmark builds one per run). Training swaps in the model it is
training with :func:`override`, so that closed-loop validation runs the deployed controller's
own code on the new weights.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
"""The package's shipped weights (what ``--ship`` writes)."""
ESTIMATOR_FILE = WEIGHTS_DIR / "estimator.pt"
RESIDUAL_POLICY_FILE = WEIGHTS_DIR / "residual_policy.pt"
PMDC_SBSP_FILE = WEIGHTS_DIR / "pmdc_sbsp.pt"
PMDC_POLICY_FILE = WEIGHTS_DIR / "pmdc_policy.pt"

T = TypeVar("T")
_CACHE: dict[tuple[str, Hashable], Any] = {}
_OVERRIDES: dict[str, list[Any]] = {}
_DIRS: list[Path] = []


def shipped(name: str) -> Path:
    """The weights file ``name`` (e.g. ``estimator.pt``) that controllers load: the package's,
    or those of the directory :func:`use_dir` points at."""
    return (_DIRS[-1] if _DIRS else WEIGHTS_DIR) / name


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
    """The bytes of ``names`` and the ``.json`` beside each, to send with a task."""
    out = {}
    for n in names:
        for p in (shipped(n), shipped(n).with_suffix(".json")):
            if p.is_file():
                out[p.name] = p.read_bytes()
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

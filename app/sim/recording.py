"""Recordings of the playground: every step's state, the events, and what a replay needs.

A recording starts with a rebuild of the loop (both robots at rest where the leader is), so
that it has a known start; from there on the run is deterministic given the config, the seed
and the targets the leader's IK was given. A recording therefore keeps

- the config at its start and every change after it (``events``, at the step before which
  they happened: config changes, resets, faults, compare changes; drags, divergences as
  information);
- every target the leader's IK asked for, in order (``targets``): a replay feeds them back,
  so the leader, and with it everything else, repeats to the last bit;
- every step's state (:data:`COLUMNS`), for the export and to check a replay against.

Recordings live in memory: the last :data:`RECORDINGS_KEPT`, each at most
:data:`MAX_RECORDING_S` long (a recording stops itself there); both are settings
(:class:`app.sim.recording_files.RecordingSettings`, ``drrl serve --max-recordings
--max-recording-s``). With a data folder (``drrl serve --data-dir``) each finished recording is
also written to a file there and loaded again at the next start
(:mod:`app.sim.recording_files`). Ids are made here (``rec-0001``), never paths. A JSON
export (:mod:`app.sim.recording_export`) loads back (:meth:`Recording.from_json`, validated
by :mod:`app.sim.recording_upload`; ``POST /api/recordings``) under a new id, to be replayed
(:mod:`app.sim.replay`) like a recording of this server.

The CSV export is also a ``csv:`` reference of ``drrl eval`` (its first four columns, t, x,
y, z): x, y, z are the targets of the leader's IK at each step, and t is the ramped time
s(t) of docs/benchmark.md ("References") at each step's time, because ``drrl eval``
evaluates every reference at s(t): so eval's leader is given the very targets the live one
was, and ``drrl eval --trajectory csv:FILE`` with the recording's config and seed
(:func:`app.sim.recording_export.eval_command`) reproduces its mean error
(tests/test_sim_recording.py).
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from app.sim.config import LiveCfg
from drrl_core.panda import NUM_JOINTS

RECORDINGS_KEPT = 8
"""Recordings kept (in memory, and in the data folder when there is one) by default; the
oldest goes when a new one is stored (``--max-recordings``)."""
MAX_RECORDING_S = 60.0
"""By default a recording stops itself after this much simulated time (15,000 steps, about
8 MB; ``--max-recording-s``)."""


def _joints(name: str) -> tuple[str, ...]:
    return tuple(f"{name}{j + 1}" for j in range(NUM_JOINTS))


def _xyz(name: str) -> tuple[str, ...]:
    return tuple(f"{name}_{a}" for a in "xyz")


# fmt: off
COLUMNS = (
    "time_s", "step", "error_m", "sample_age_ms", "sample_sent_step",
    *_xyz("target"), *_joints("leader_q"), *_joints("leader_qd"), *_xyz("leader_ee"),
    *_joints("follower_q"), *_joints("follower_qd"), *_xyz("follower_ee"), *_joints("tau"),
    *_joints("estimate_q"), "compare_error_m", *_joints("compare_q"), *_xyz("compare_ee"),
)
# fmt: on
"""Per step: the playground's time, the loop's step, the tracking error, the agent's sample,
the IK's target, both robots (rad, rad/s, m in each base frame), the torque sent, the
estimate (NaN without one) and the compare follower (NaN when off)."""
COL = {c: i for i, c in enumerate(COLUMNS)}
REQUIRED_COLUMNS = ("time_s", "step", "sample_age_ms", "sample_sent_step", *_xyz("target"))
"""Columns that are never NaN (null); the others may be (no estimate, no compare follower,
a follower that diverged)."""
REPLAYED = ("config", "reset", "fault", "clear_faults")
"""Events a replay applies at their step; the others (target drags, divergences, the
compare follower's resets) follow from the targets and the determinism of the loop."""
EXACT_BREAKERS = ("config", "reset", "fault", "clear_faults", "divergence")
"""Events after which ``drrl eval`` on the CSV no longer is the same run (it has no
mid-run change, and stops at a divergence where the playground resets)."""


class RecordingNotFound(LookupError):
    """No recording with that id (the API answers 404)."""


@dataclass
class Recording:
    """One recorded run (see the module's docstring)."""

    id: str
    cfg: LiveCfg
    """The config at the start (the loop was rebuilt from it)."""
    seed: int
    period_s: float
    lookahead_steps: int
    start_t_s: float
    """The playground's clock at the start."""
    created: float = field(default_factory=time.time)
    targets: list[tuple[float, np.ndarray]] = field(default_factory=list)
    """Every (loop time, target) the leader's IK was given, in order."""
    events: list[dict] = field(default_factory=list)
    stopped: str = ""
    """Why it ended ("" while it runs): ``stopped``, ``full`` (its ``max_s``), ``uploaded``."""
    _rows: np.ndarray = field(default_factory=lambda: np.empty((1024, len(COLUMNS))))
    n: int = 0
    max_s: float = MAX_RECORDING_S
    """It stops itself after this much simulated time (the server's ``--max-recording-s``)."""
    file: str = ""
    """The file it is saved in, in the data folder ("" while not saved)."""
    save_error: str = ""
    """Why it could not be saved ("" when saved, or while no data folder is set)."""
    saved_event: threading.Event | None = field(default=None, repr=False, compare=False)
    """Set once its save finished (or failed); None when no save was asked for."""
    dropped: list[str] = field(default_factory=list)
    """The recordings the cap dropped to make room for this one."""

    @property
    def max_steps(self) -> int:
        return int(round(self.max_s / self.period_s))

    @property
    def full(self) -> bool:
        return self.n >= self.max_steps

    @property
    def rows(self) -> np.ndarray:
        """(steps, COLUMNS) of the steps so far (a view)."""
        return self._rows[: self.n]

    def add_row(self, row: np.ndarray) -> None:
        if self.n == len(self._rows):
            grown = np.empty((min(2 * self.n, self.max_steps), len(COLUMNS)))
            grown[: self.n] = self._rows
            self._rows = grown
        self._rows[self.n] = row
        self.n += 1

    def event(self, kind: str, **detail) -> None:
        """An event before the next step (``step`` = steps recorded so far)."""
        self.events.append({"step": self.n, "t_s": self.n * self.period_s, "kind": kind,
                            **detail})  # fmt: skip

    @property
    def duration_s(self) -> float:
        return self.n * self.period_s

    @property
    def exact_for_eval(self) -> bool:
        return not any(e["kind"] in EXACT_BREAKERS for e in self.events)

    @classmethod
    def from_json(cls, d, rec_id: str, period_s: float, seed: int = 0,
                  max_s: float = MAX_RECORDING_S) -> Recording:  # fmt: skip
        """A recording from its JSON export (:func:`to_json`, e.g. a download), validated
        completely: ``ValueError`` names the first bad field. It gets ``rec_id`` (never the
        file's id) and ``stopped = "uploaded"``; ``period_s`` and ``seed`` are this
        playground's, and a recording made with others would not replay the same; it may be
        at most ``max_s`` long (this server's longest recording)."""
        # Imported here: the upload's module builds Recordings, so it imports this one.
        from app.sim.recording_upload import from_json

        try:
            return from_json(d, rec_id, period_s, seed, max_s)
        except ValueError as e:
            raise ValueError(f"recording upload: {e}") from None

    def summary(self) -> dict:
        e = self.rows[:, COL["error_m"]]
        return {
            "id": self.id,
            "created": self.created,
            "controller": self.cfg.controller,
            "compare": self.cfg.compare,
            "delay": self.cfg.loop.delay.text,
            "seed": self.seed,
            "steps": self.n,
            "duration_s": self.duration_s,
            "mean_error_m": float(e.mean()) if self.n else None,
            "events": len(self.events),
            "recording": not self.stopped,
            "uploaded": self.stopped == "uploaded",
            "exact_for_eval": self.exact_for_eval,
            "saved": bool(self.file),
            "file": self.file or None,
            "saving": self.saved_event is not None and not self.saved_event.is_set(),
            "save_error": self.save_error,
            "dropped": list(self.dropped),
        }


def row_of(rec, target_m, estimate_q, compare: dict | None, t_s: float, period_s: float):
    """One :data:`COLUMNS` row from the loop's ``StepRecord`` and the runner's extras."""
    nan7, nan3 = np.full(NUM_JOINTS, np.nan), np.full(3, np.nan)
    c = compare or {}
    return np.concatenate([
        [t_s, rec.step, rec.error_m, rec.sample.age_steps * period_s * 1000.0,
         rec.sample.sent_step],
        target_m, rec.leader_q, rec.leader_qd, rec.leader_x_m,
        rec.follower_q, rec.follower_qd, rec.follower_x_m, rec.tau_cmd_nm,
        nan7 if estimate_q is None else estimate_q,
        [c.get("error_m", np.nan)], c.get("q", nan7), c.get("x_m", nan3),
    ])  # fmt: skip


DROPS_LISTED = 50
"""The latest drops :attr:`RecordingStore.drops` remembers (for ``GET
/api/recordings/storage``)."""


class RecordingStore:
    """The recordings in memory: the last :attr:`kept` (:data:`RECORDINGS_KEPT` by default),
    by id, oldest first."""

    def __init__(self, kept: int = RECORDINGS_KEPT):
        self.kept = kept
        self._ids = itertools.count(1)
        self._items: dict[str, Recording] = {}
        self.drops: deque[dict] = deque(maxlen=DROPS_LISTED)
        """The latest recordings the cap dropped: ``{"id", "why", "at"}``, oldest first."""

    def new_id(self) -> str:
        return f"rec-{next(self._ids):04d}"

    def ids_after(self, number: int) -> None:
        """New ids from ``number + 1`` on (those of the files in the data folder are taken)."""
        self._ids = itertools.count(number + 1)

    def add(self, rec: Recording, keep: Recording | None = None) -> list[Recording]:
        """Store ``rec``; the oldest go beyond :attr:`kept`, never ``keep`` (the recording
        still running, when an upload arrives during it) nor ``rec``. Returns those dropped
        (their ids also in ``rec.dropped`` and :attr:`drops`)."""
        self._items[rec.id] = rec
        out = []
        while len(self._items) > self.kept:
            old = next((i for i, r in self._items.items() if r is not keep and r is not rec),
                       None)  # fmt: skip
            if old is None:
                break
            out.append(self._items.pop(old))
            why = f"the oldest beyond the cap of {self.kept} recordings (--max-recordings)"
            self.drops.append({"id": old, "why": why, "at": time.time()})
        rec.dropped = [r.id for r in out]
        return out

    def get(self, rec_id: str) -> Recording:
        try:
            return self._items[rec_id]
        except (KeyError, TypeError):
            raise RecordingNotFound(
                f"no recording {rec_id!r} (kept: {', '.join(self._items) or 'none'})"
            ) from None

    def list(self) -> list[Recording]:
        return list(self._items.values())

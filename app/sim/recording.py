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

Recordings live in memory (no file is written): the last :data:`RECORDINGS_KEPT`, each at
most :data:`MAX_RECORDING_S` long (a recording stops itself there). Ids are made here
(``rec-0001``), never paths. A JSON export loads back (:meth:`Recording.from_json`, ``POST
/api/recordings``) under a new id, to be replayed like a recording of this server.

The CSV export is also a ``csv:`` reference of ``drrl eval`` (its first four columns, t, x,
y, z): x, y, z are the targets of the leader's IK at each step, and t is the ramped time
s(t) of docs/benchmark.md ("References") at each step's time, because ``drrl eval``
evaluates every reference at s(t): so eval's leader is given the very targets the live one
was, and ``drrl eval --trajectory csv:FILE`` with the recording's config and seed
(:func:`eval_command`) reproduces its mean error (tests/test_sim_recording.py).
"""

from __future__ import annotations

import io
import itertools
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from app.sim.config import LiveCfg
from drrl_core.loop import LoopCfg
from drrl_core.panda import NUM_JOINTS
from drrl_core.references import ramped_time

RECORDINGS_KEPT = 8
"""Recordings kept in memory; the oldest goes when a new one is stored."""
MAX_RECORDING_S = 60.0
"""A recording stops itself after this much simulated time (15,000 steps, about 8 MB)."""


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
    """Why it ended ("" while it runs): ``stopped``, ``full`` (MAX_RECORDING_S)."""
    _rows: np.ndarray = field(default_factory=lambda: np.empty((1024, len(COLUMNS))))
    n: int = 0

    @property
    def max_steps(self) -> int:
        return int(round(MAX_RECORDING_S / self.period_s))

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
    def from_json(cls, d, rec_id: str, period_s: float, seed: int = 0) -> Recording:
        """A recording from its JSON export (:func:`to_json`, e.g. a download), validated
        completely: ``ValueError`` names the first bad field. It gets ``rec_id`` (never the
        file's id) and ``stopped = "uploaded"``; ``period_s`` and ``seed`` are this
        playground's, and a recording made with others would not replay the same."""
        try:
            return _from_json(d, rec_id, period_s, seed)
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
            "exact_for_eval": self.exact_for_eval,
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


class RecordingStore:
    """The recordings in memory: the last :data:`RECORDINGS_KEPT`, by id."""

    def __init__(self, kept: int = RECORDINGS_KEPT):
        self.kept = kept
        self._ids = itertools.count(1)
        self._items: dict[str, Recording] = {}

    def new_id(self) -> str:
        return f"rec-{next(self._ids):04d}"

    def add(self, rec: Recording, keep: Recording | None = None) -> None:
        """Store ``rec``; the oldest go beyond :attr:`kept`, never ``keep`` (the recording
        still running, when an upload arrives during it)."""
        self._items[rec.id] = rec
        while len(self._items) > self.kept:
            old = next(i for i, r in self._items.items() if r is not keep)
            self._items.pop(old)

    def get(self, rec_id: str) -> Recording:
        try:
            return self._items[rec_id]
        except (KeyError, TypeError):
            raise RecordingNotFound(
                f"no recording {rec_id!r} (kept: {', '.join(self._items) or 'none'})"
            ) from None

    def list(self) -> list[Recording]:
        return list(self._items.values())


# -- export ----------------------------------------------------------------------------------


def eval_command(rec: Recording, csv_path: str | None = None) -> list[str]:
    """The ``drrl eval`` arguments that rerun ``rec`` from its CSV (same config and seed)."""
    loop = rec.cfg.loop
    cmd = [
        "drrl", "eval", "--controller", rec.cfg.controller, "--delay", loop.delay.text,
        "--seeds", str(rec.seed), "--duration", f"{rec.duration_s:.3f}",
        "--trajectory", f"csv:{csv_path or rec.id + '.csv'}", "--receiver", loop.receiver,
        "--obs-delay", f"{loop.obs_delay_ms:g}", "--action-delay", f"{loop.action_delay_ms:g}",
        "--loss", f"{loop.loss:g}", "--natural-freq", f"{loop.natural_freq_rad_s:g}",
        "--follower-predictor", loop.follower_predictor, "--plant", loop.plant.text,
    ]  # fmt: skip
    for f in loop.faults:
        cmd += ["--fault", f]
    return cmd


def path_parameter(n: int, period_s: float) -> np.ndarray:
    """The CSV's ``t`` column: s(t) at each step's time, exactly as ``drrl eval`` computes it
    (``ik.solve_path`` evaluates the reference at ramped_time(arange(n) * dt))."""
    return ramped_time(np.arange(n) * period_s)


def to_csv(rec: Recording) -> str:
    """t, x, y, z (the ``csv:`` reference) then every column of :data:`COLUMNS`; numbers in
    full precision (repr), so that the reference reads back to the bit."""
    rows = rec.rows
    s = path_parameter(rec.n, rec.period_s)
    tx, ty, tz = (COL[f"target_{a}"] for a in "xyz")
    out = io.StringIO()
    out.write(",".join(("t", "x", "y", "z", *COLUMNS)) + "\n")
    for i in range(rec.n):
        r = rows[i]
        vals = (s[i], r[tx], r[ty], r[tz], *r)
        out.write(",".join("" if math.isnan(v) else repr(float(v)) for v in vals) + "\n")
    return out.getvalue()


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, LiveCfg):
        return _jsonable(v.to_dict())
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def to_json(rec: Recording) -> dict:
    """The summary, the config, the events, how to rerun it in ``drrl eval``, every step's
    columns (NaN as null) and what a replay needs beyond them (``target_calls``, each
    config event's ``cfg``), so that :meth:`Recording.from_json` loads it back."""
    rows = rec.rows
    data = {c: [None if math.isnan(v) else float(v) for v in rows[:, i]]
            for i, c in enumerate(COLUMNS)}  # fmt: skip
    return {
        **rec.summary(),
        "period_s": rec.period_s,
        "start_t_s": rec.start_t_s,
        "lookahead_steps": rec.lookahead_steps,
        "stopped": rec.stopped,
        "config": _jsonable(rec.cfg),
        "events": [_jsonable(e) for e in rec.events],  # a config event's cfg: the whole config
        "targets": len(rec.targets),
        "target_calls": [[t, *x.tolist()] for t, x in rec.targets],
        "eval": {
            "command": " ".join(eval_command(rec)),
            "exact": rec.exact_for_eval,
            "note": "drrl eval on the CSV export reruns this recording (same leader, config "
            "and seed) when exact is true: no change, reset, fault or divergence after "
            "its start",
        },
        "columns": list(COLUMNS),
        "data": data,
    }


# -- upload ----------------------------------------------------------------------------------

UPLOAD_FIELDS = ("seed", "period_s", "start_t_s", "lookahead_steps", "steps", "config",
                 "events", "targets", "target_calls", "columns", "data")  # fmt: skip
"""What :meth:`Recording.from_json` reads; the other keys of the export (summary, ``eval``)
are derived from these and recomputed."""
MAX_UPLOAD_EVENTS = 10_000
"""Events an uploaded recording may hold (with at most :data:`MAX_RECORDING_S` of steps:
the size cap of an upload)."""
EVENT_FIELDS = {"config": ("cfg", "patch", "rebuilt", "compare_changed"), "reset": (),
                "fault": ("spec",), "clear_faults": (), "target": ("position_m",),
                "divergence": ("reason",), "compare_divergence": ("reason",)}  # fmt: skip
"""The events a recording holds and the fields each needs (besides ``step``, ``kind``)."""
REQUIRED_COLUMNS = ("time_s", "step", "sample_age_ms", "sample_sent_step", *_xyz("target"))
"""Columns that are never NaN (null); the others may be (no estimate, no compare follower,
a follower that diverged)."""
_CFG_STR = ("controller", "leader_mode", "delay", "receiver", "follower_predictor", "plant")
_CFG_NUM = ("speed", "sim_speed", "loss", "obs_delay_ms", "action_delay_ms",
            "natural_freq_rad_s")  # fmt: skip
_CFG_DERIVED = ("state_delay_ms", "delay_preset")
"""Keys of ``LiveCfg.to_dict`` that follow from the others (ignored)."""


def _number(v) -> bool:
    """A finite JSON number (not a bool; an int: a browser writes 1.0 as 1)."""
    return type(v) in (int, float) and math.isfinite(v)


def _what(v) -> str:
    return "null" if v is None else type(v).__name__


def _cfg_of(c, period_s: float, where: str) -> LiveCfg:
    """A :class:`LiveCfg` from the flat dict of ``LiveCfg.to_dict`` (the loop at this
    playground's period), validated as ``PUT /api/config`` validates."""
    if not isinstance(c, dict):
        raise ValueError(f"{where}: expected an object of config fields, got {_what(c)}")
    keys = (*_CFG_STR, *_CFG_NUM, "compare", "faults")
    missing = [k for k in keys if k not in c]
    if missing:
        raise ValueError(f"{where}: missing field(s) {', '.join(missing)}")
    unknown = sorted(set(c) - set(keys) - set(_CFG_DERIVED))
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}")
    for k in _CFG_STR:
        if not isinstance(c[k], str):
            raise ValueError(f"{where}.{k}: expected a string, got {_what(c[k])}")
    if c["compare"] is not None and not isinstance(c["compare"], str):
        raise ValueError(f"{where}.compare: expected a controller's name or null")
    for k in _CFG_NUM:
        if not _number(c[k]):
            raise ValueError(f"{where}.{k}: expected a finite number, got {c[k]!r}")
    faults = c["faults"]
    if not (isinstance(faults, list) and all(isinstance(f, str) for f in faults)):
        raise ValueError(f"{where}.faults: expected a list of fault specs (strings)")
    patch = {k: c[k] for k in (*_CFG_STR, "compare")}
    patch.update({k: float(c[k]) for k in _CFG_NUM})
    try:
        base = LiveCfg(loop=LoopCfg(period_s=period_s, faults=tuple(faults)))
        return base.patched(patch)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def _rows_of(data, n: int) -> np.ndarray:
    """The (n, COLUMNS) rows from the export's ``data`` (null as NaN)."""
    if not isinstance(data, dict):
        raise ValueError(f"data: expected an object of columns, got {_what(data)}")
    unknown = sorted(set(data) - set(COLUMNS))
    if unknown:
        raise ValueError(f"data: unknown column(s) {', '.join(unknown[:5])}")
    rows = np.empty((n, len(COLUMNS)))
    for i, c in enumerate(COLUMNS):
        col = data.get(c)
        if not isinstance(col, list):
            raise ValueError(f"data.{c}: missing" if col is None else f"data.{c}: not a list")
        if len(col) != n:
            raise ValueError(f"data.{c} has {len(col)} values, expected {n} (steps)")
        j = next((j for j, v in enumerate(col) if v is not None and type(v) not in (int, float)),
                 None)  # fmt: skip
        if j is not None:
            raise ValueError(f"data.{c}[{j}]: expected a number or null, got {_what(col[j])}")
        try:
            rows[:, i] = np.array(col, dtype=float)  # null -> NaN
        except OverflowError:
            raise ValueError(f"data.{c}: a number out of range") from None
        v = rows[:, i]
        bad = np.isinf(v) | (np.isnan(v) if c in REQUIRED_COLUMNS else False)
        if bad.any():
            j = int(np.argmax(bad))
            got = "null" if col[j] is None else repr(col[j])
            raise ValueError(f"data.{c}[{j}]: {got} where a finite number is needed")
    return rows


def _targets_of(calls, cap: int) -> list[tuple[float, np.ndarray]]:
    if not isinstance(calls, list) or not calls:
        raise ValueError("target_calls: expected a non-empty list of [t_s, x, y, z]")
    if len(calls) > cap:
        raise ValueError(f"target_calls: {len(calls)} entries, more than its steps and events "
                         f"make (at most {cap})")  # fmt: skip
    out = []
    for i, c in enumerate(calls):
        if not (isinstance(c, list) and len(c) == 4 and all(_number(v) for v in c)):
            raise ValueError(f"target_calls[{i}]: not 4 finite numbers [t_s, x, y, z]")
        out.append((float(c[0]), np.array(c[1:], dtype=float)))
    return out


def _events_of(events, n: int, cfg: LiveCfg, period_s: float) -> list[dict]:
    """The events as the runner records them (a config event's ``cfg`` a :class:`LiveCfg`),
    in step order within [0, n]; ``rebuilt`` and ``compare_changed`` must be what the
    change means (a replay rebuilds by them)."""
    from drrl_core.faults import parse_fault

    if not isinstance(events, list):
        raise ValueError(f"events: expected a list, got {_what(events)}")
    if len(events) > MAX_UPLOAD_EVENTS:
        raise ValueError(f"events: {len(events)}, at most {MAX_UPLOAD_EVENTS} are accepted")
    out, last, prev = [], 0, cfg
    for i, e in enumerate(events):
        at = f"events[{i}]"
        if not isinstance(e, dict):
            raise ValueError(f"{at}: expected an object, got {_what(e)}")
        kind, step = e.get("kind"), e.get("step")
        if kind not in EVENT_FIELDS:
            raise ValueError(f"{at}.kind {kind!r} unknown: one of {', '.join(EVENT_FIELDS)}")
        if type(step) is not int or not 0 <= step <= n:
            raise ValueError(f"{at}.step {step!r}: expected a step in [0, {n}] (steps)")
        if step < last:
            raise ValueError(f"{at}.step {step} comes before the previous event's {last} "
                             "(events are in step order)")  # fmt: skip
        last = step
        missing = [k for k in EVENT_FIELDS[kind] if k not in e]
        if missing:
            raise ValueError(f"{at}: missing field(s) {', '.join(missing)} of a {kind} event")
        ev = {"step": step, "t_s": step * period_s, "kind": kind}
        if kind == "config":
            new = _cfg_of(e["cfg"], period_s, f"{at}.cfg")
            if not isinstance(e["patch"], dict):
                raise ValueError(f"{at}.patch: expected an object, got {_what(e['patch'])}")
            want = {"rebuilt": new.needs_new_loop(prev), "compare_changed":
                    new.compare != prev.compare}  # fmt: skip
            for k, v in want.items():
                if e[k] is not v:
                    raise ValueError(f"{at}.{k} is {json.dumps(e[k])}, but the config change "
                                     f"it records gives {json.dumps(v)}")  # fmt: skip
            ev.update(cfg=new, patch=e["patch"], **want)
            prev = new
        elif kind == "fault":
            if not isinstance(e["spec"], str):
                raise ValueError(f"{at}.spec: expected a fault spec (string)")
            try:
                parse_fault(e["spec"])
            except ValueError as err:
                raise ValueError(f"{at}.spec: {err}") from None
            ev["spec"] = e["spec"]
        elif kind == "target":
            p = e["position_m"]
            if not (isinstance(p, list) and len(p) == 3 and all(_number(v) for v in p)):
                raise ValueError(f"{at}.position_m: not 3 finite numbers")
            ev["position_m"] = [float(v) for v in p]
        elif kind in ("divergence", "compare_divergence"):
            if not isinstance(e["reason"], str):
                raise ValueError(f"{at}.reason: expected a string")
            ev["reason"] = e["reason"]
        out.append(ev)
    return out


def _from_json(d, rec_id: str, period_s: float, seed: int) -> Recording:
    if not isinstance(d, dict):
        raise ValueError(f"expected a JSON object (a recording's JSON download), got {_what(d)}")
    missing = [k for k in UPLOAD_FIELDS if k not in d]
    if missing:
        raise ValueError(f"missing field(s) {', '.join(missing)} (a download of "
                         "GET /api/recordings/ID?format=json has them)")  # fmt: skip
    p = d["period_s"]
    if not _number(p) or abs(p - period_s) > 1e-12:
        raise ValueError(f"period_s {p!r} differs from this playground's {period_s:g} s")
    if type(d["seed"]) is not int or d["seed"] != seed:
        raise ValueError(f"seed {d['seed']!r} differs from this playground's {seed} (a reset "
                         "after a divergence draws from it)")  # fmt: skip
    if d["columns"] != list(COLUMNS):
        raise ValueError("columns: not this playground's columns (app/sim/recording.py COLUMNS)")
    max_steps = int(round(MAX_RECORDING_S / period_s))
    n = d["steps"]
    if type(n) is not int or not 1 <= n <= max_steps:
        raise ValueError(f"steps {n!r}: expected 1 to {max_steps} ({MAX_RECORDING_S:g} s, the "
                         "longest recording)")  # fmt: skip
    start = d["start_t_s"]
    if not (_number(start) and start >= 0):
        raise ValueError(f"start_t_s {start!r}: expected a finite time >= 0 s")
    cfg = _cfg_of(d["config"], period_s, "config")
    look = d["lookahead_steps"]
    if type(look) is not int or look != cfg.loop.action_delay_steps:
        raise ValueError(f"lookahead_steps {look!r} is not the config's action delay "
                         f"({cfg.loop.action_delay_steps} steps)")  # fmt: skip
    events = _events_of(d["events"], n, cfg, period_s)
    # The leader asks once a step, and twice more at each (re)build of the loop.
    targets = _targets_of(d["target_calls"], n + 2 * (len(events) + 1))
    if d["targets"] != len(targets):
        raise ValueError(f"targets {d['targets']!r} is not the number of target_calls "
                         f"({len(targets)})")  # fmt: skip
    rows = _rows_of(d["data"], n)
    return Recording(rec_id, cfg, seed, period_s, look, float(start), targets=targets,
                     events=events, stopped="uploaded", _rows=rows, n=n)  # fmt: skip


# -- replay ----------------------------------------------------------------------------------


class Replay:
    """A recording played back: the leader's targets from the recording, the events at
    their steps, and each replayed step checked against the recorded one."""

    def __init__(self, rec: Recording):
        self.rec = rec
        self.rewind()

    def rewind(self) -> None:
        self.i = 0  # steps replayed
        self._target = 0  # targets consumed
        self._event = 0
        self.max_deviation_rad = 0.0
        self.desync = ""

    @property
    def done(self) -> bool:
        return self.i >= self.rec.n

    def next_target(self, t_s: float) -> np.ndarray:
        """The recorded target of this IK call (held past the end)."""
        targets = self.rec.targets
        if self._target >= len(targets):
            self.desync = self.desync or "the leader asked for more targets than recorded"
            return targets[-1][1].copy()
        t, x = targets[self._target]
        if abs(t - t_s) > 1e-9 and not self.desync:
            self.desync = f"target {self._target}: asked at t={t_s:.3f} s, recorded {t:.3f} s"
        self._target += 1
        return x.copy()

    def due_events(self) -> list[dict]:
        """The events to apply before the next step."""
        out = []
        events = self.rec.events
        while self._event < len(events) and events[self._event]["step"] <= self.i:
            e = events[self._event]
            self._event += 1
            if e["kind"] in REPLAYED:
                out.append(e)
        return out

    def check(self, follower_q: np.ndarray) -> None:
        """Compare the step just replayed with the recording's."""
        q0 = COL["follower_q1"]
        recorded = self.rec.rows[self.i, q0 : q0 + NUM_JOINTS]
        self.max_deviation_rad = max(self.max_deviation_rad,
                                     float(np.max(np.abs(follower_q - recorded))))  # fmt: skip
        self.i += 1

    def status(self, paused: bool) -> dict:
        return {
            "id": self.rec.id,
            "t_s": self.i * self.rec.period_s,
            "duration_s": self.rec.duration_s,
            "step": self.i,
            "steps": self.rec.n,
            "done": self.done,
            "paused": paused,
            "max_deviation_rad": self.max_deviation_rad,
            "desync": self.desync,
        }

"""A recording's JSON export loaded back (``POST /api/recordings``), validated completely.

Every field is checked before anything is built: the first bad one raises ``ValueError``
naming it (the API answers 422), so a hand-edited or foreign file never reaches the loop.
:meth:`app.sim.recording.Recording.from_json` is the entry point.
"""

from __future__ import annotations

import json
import math

import numpy as np

from app.sim.config import LiveCfg
from app.sim.recording import COLUMNS, MAX_RECORDING_S, REQUIRED_COLUMNS, Recording
from drrl_core.loop import LoopCfg

UPLOAD_FIELDS = ("seed", "period_s", "start_t_s", "lookahead_steps", "steps", "config",
                 "events", "targets", "target_calls", "columns", "data")  # fmt: skip
"""What :func:`from_json` reads; the other keys of the export (summary, ``eval``)
are derived from these and recomputed."""
MAX_UPLOAD_EVENTS = 10_000
"""Events an uploaded recording may hold (with at most :data:`MAX_RECORDING_S` of steps:
the size cap of an upload)."""
EVENT_FIELDS = {"config": ("cfg", "patch", "rebuilt", "compare_changed"), "reset": (),
                "fault": ("spec",), "clear_faults": (), "target": ("position_m",),
                "divergence": ("reason",), "compare_divergence": ("reason",)}  # fmt: skip
"""The events a recording holds and the fields each needs (besides ``step``, ``kind``)."""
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


def _rows_checked(rows: np.ndarray, n: int) -> np.ndarray:
    """The rows of a recording's file (:mod:`app.sim.recording_files`), checked as
    :func:`_rows_of` checks the JSON's columns."""
    if rows.dtype != np.float64 or rows.shape != (n, len(COLUMNS)):
        raise ValueError(f"data: {rows.dtype} rows of shape {rows.shape}, expected float64 of "
                         f"({n}, {len(COLUMNS)}) (steps, columns)")  # fmt: skip
    for i, c in enumerate(COLUMNS):
        v = rows[:, i]
        bad = np.isinf(v) | (np.isnan(v) if c in REQUIRED_COLUMNS else False)
        if bad.any():
            j = int(np.argmax(bad))
            raise ValueError(f"data.{c}[{j}]: {v[j]!r} where a finite number is needed")
    return rows


def _rows_of(data, n: int) -> np.ndarray:
    """The (n, COLUMNS) rows from the export's ``data`` (null as NaN); an array (never from
    JSON: a file of the data folder) is checked as it is."""
    if isinstance(data, np.ndarray):
        return _rows_checked(data, n)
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
            # A network change rebuilt the loop in recordings made before it was retuned in
            # place: kept as recorded (the replay rebuilds there, as that run did).
            if e["rebuilt"] is True and new.loop != prev.loop:
                want["rebuilt"] = True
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


def from_json(d, rec_id: str, period_s: float, seed: int,
              max_s: float = MAX_RECORDING_S) -> Recording:  # fmt: skip
    """The recording of export ``d`` (see :meth:`Recording.from_json`), at most ``max_s``
    long."""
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
    max_steps = int(round(max_s / period_s))
    n = d["steps"]
    if type(n) is not int or not 1 <= n <= max_steps:
        raise ValueError(f"steps {n!r}: expected 1 to {max_steps} ({max_s:g} s, the "
                         "longest recording here: --max-recording-s)")  # fmt: skip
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
                     events=events, stopped="uploaded", _rows=rows, n=n,
                     max_s=max_s)  # fmt: skip

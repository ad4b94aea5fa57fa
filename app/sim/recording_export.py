"""A recording's exports: the CSV (also a ``csv:`` reference of ``drrl eval``) and the JSON
(everything a replay needs, so that it loads back: :mod:`app.sim.recording_upload`).

See :mod:`app.sim.recording` for why the CSV's ``t`` column is the ramped time s(t).
"""

from __future__ import annotations

import io
import math

import numpy as np

from app.sim.config import LiveCfg
from app.sim.recording import COL, COLUMNS, Recording
from drrl_core.references import ramped_time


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


def to_json(rec: Recording, with_data: bool = True) -> dict:
    """The summary, the config, the events, how to rerun it in ``drrl eval``, every step's
    columns (NaN as null) and what a replay needs beyond them (``target_calls``, each
    config event's ``cfg``), so that :meth:`Recording.from_json` loads it back. Without
    ``with_data``, all but the columns (``data`` is None: a file of the data folder holds
    them as an array)."""
    rows = rec.rows
    data = None
    if with_data:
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

"""``drrl bench``: the cost of one control step, by part, on one thread (docs/benchmark.md)."""

from __future__ import annotations

import numpy as np

from drrl_core import references
from drrl_core.controllers import AgentContext, make_controller
from drrl_core.leader import LiveLeader
from drrl_core.loop import LoopCfg, TeleopLoop
from drrl_core.threads import limit_threads

PARTS = ("leader", "channel", "estimator", "controller", "physics", "total")


def _timed_loop(controller: str, plant: str, seed: int) -> TeleopLoop:
    cfg = LoopCfg(delay="paper-var", receiver="resample", plant=plant)
    ref = references.lissajous()
    leader = LiveLeader(ref.position_m, cfg.period_s, lookahead_steps=cfg.action_delay_steps)
    loop = TeleopLoop(cfg, make_controller(controller, AgentContext.for_loop(cfg)), leader)
    loop.reset(seed)
    return loop


def _step(loop: TeleopLoop, seed: int) -> None:
    if loop.diverged:
        # A diverged arm sits on its stops: time the loop on a live trial instead.
        loop.reset(seed)
    loop.step()


def _parts(samples: dict[str, np.ndarray]) -> dict:
    return {
        p: {"median_ms": float(np.median(v) * 1000), "p99_ms": float(np.percentile(v, 99) * 1000)}
        for p, v in samples.items()
    }


def run_bench(controller: str, steps: int = 2500, warmup: int = 250, seed: int = 0,
              plant: str = "nominal", against: str | None = None) -> dict:  # fmt: skip
    """Time ``steps`` control steps on ``lissajous`` under ``paper-var`` with ``resample``
    after ``warmup`` steps, on the follower ``plant``. The leader is solved live (as the
    server does) and timed apart. With ``against``, that controller's loop is stepped in
    turn with this one, a step each, so that both are timed under the same load: on a
    machine whose speed drifts, the ratio of two separate runs drifts with it."""
    if steps < 1 or warmup < 0:
        raise ValueError(f"steps must be >= 1 and warmup >= 0, got {steps}, {warmup}")
    limit_threads()
    loops = [_timed_loop(controller, plant, seed)]
    if against is not None:
        loops.append(_timed_loop(against, plant, seed))
    for _ in range(warmup):
        for loop in loops:
            _step(loop, seed)
    samples = [{p: np.empty(steps) for p in PARTS} for _ in loops]
    for i in range(steps):
        for loop, sample in zip(loops, samples, strict=True):
            _step(loop, seed)
            for p in PARTS:
                sample[p][i] = loop.timing_s[p]
    parts = _parts(samples[0])
    per_step_ms = parts["total"]["median_ms"] + parts["leader"]["median_ms"]
    out = {
        "controller": controller,
        "plant": loops[0].cfg.plant.text,
        "steps": steps,
        "threads": 1,
        "parts": parts,
        "realtime_factor": float(loops[0].cfg.period_s * 1000 / per_step_ms),
    }
    if against is not None:
        other = _parts(samples[1])
        out["against"] = {"controller": against, "parts": other}
        out["total_ratio"] = parts["total"]["median_ms"] / other["total"]["median_ms"]
    return out

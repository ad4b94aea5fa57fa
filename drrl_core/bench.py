"""``drrl bench``: the cost of one control step, by part, on one thread (docs/benchmark.md)."""

from __future__ import annotations

import numpy as np

from drrl_core import references
from drrl_core.controllers import AgentContext, make_controller
from drrl_core.leader import LiveLeader
from drrl_core.loop import LoopCfg, TeleopLoop
from drrl_core.threads import limit_threads

PARTS = ("leader", "channel", "estimator", "controller", "physics", "total")


def run_bench(controller: str, steps: int = 2500, warmup: int = 250, seed: int = 0,
              plant: str = "nominal") -> dict:  # fmt: skip
    """Time ``steps`` control steps on ``lissajous`` under ``paper-var`` with ``resample``
    after ``warmup`` steps, on the follower ``plant``. The leader is solved live (as the
    server does) and timed apart."""
    if steps < 1 or warmup < 0:
        raise ValueError(f"steps must be >= 1 and warmup >= 0, got {steps}, {warmup}")
    limit_threads()
    cfg = LoopCfg(delay="paper-var", receiver="resample", plant=plant)
    ref = references.lissajous()
    leader = LiveLeader(ref.position_m, cfg.period_s, lookahead_steps=cfg.action_delay_steps)
    loop = TeleopLoop(cfg, make_controller(controller, AgentContext.for_loop(cfg)), leader)
    loop.reset(seed)
    for _ in range(warmup):
        loop.step()
    samples = {p: np.empty(steps) for p in PARTS}
    for i in range(steps):
        if loop.diverged:
            # A diverged arm sits on its stops: time the loop on a live trial instead.
            loop.reset(seed)
        loop.step()
        for p in PARTS:
            samples[p][i] = loop.timing_s[p]
    parts = {
        p: {
            "median_ms": float(np.median(v) * 1000),
            "p99_ms": float(np.percentile(v, 99) * 1000),
        }
        for p, v in samples.items()
    }
    per_step_ms = parts["total"]["median_ms"] + parts["leader"]["median_ms"]
    return {
        "controller": controller,
        "plant": cfg.plant.text,
        "steps": steps,
        "threads": 1,
        "parts": parts,
        "realtime_factor": float(cfg.period_s * 1000 / per_step_ms),
    }

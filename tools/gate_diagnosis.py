"""What tells the two cancels' plants apart, and which joints a plant wants gated.

    python tools/gate_diagnosis.py --out results/residual-gate/diagnosis

Two checks, each ``paper-var``, ``lissajous``, seed 0, 20 s:

- ``weights``: ``drrl-nominal-gated`` on plants the adaptive cancel's basis spans and on
  plants it misreads; per joint J1-J6, the gate's weight w and the mean absolute step from
  the adaptive cancel to the gated one (Nm), after the first 2 s;
- ``shares``: on ``links:0.2:1``, an agent on ``GATE_RESIDUAL`` whose policy holds a fixed
  share per joint (none, all, and joint groups); its mean tracking error (mm).

``DIR`` gets ``results.json`` and ``results.md`` (the tables ``make readme`` pastes).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from drrl_core.controllers.registry import AgentContext, make_controller
from drrl_core.controllers.residual import ResidualAgent, agent_dynamics, make_estimator
from drrl_core.controllers.residual_cfg import GATE_RESIDUAL
from drrl_core.evaluate import EvalCfg, PathCache
from drrl_core.leader import PathLeader
from drrl_core.loop import TeleopLoop

PLANTS = ("nominal", "payload:1.0", "friction:2", "mass:1.2", "torque-lag:5", "damping:3",
          "tilt:3", "links:0.2:1", "gaz-friction", "sim2real-hard",
          "tilt:2:100+links:0.15:3+ripple:0.2:32+joint-friction:0.3:2")  # fmt: skip
"""The last: the room's four kinds at once, as the first gate's family drew them."""
SHARE_PLANT = "links:0.2:1"
SHARES = {"none": [0] * 6, "all": [1] * 6, "J1-J3": [1, 1, 1, 0, 0, 0],
          "J4-J6": [0, 0, 0, 1, 1, 1], "J1-J2": [1, 1, 0, 0, 0, 0],
          "J3-J4": [0, 0, 1, 1, 0, 0], "J5-J6": [0, 0, 0, 0, 1, 1]}  # fmt: skip
DURATION_S, SKIP_S, SEED = 20.0, 2.0, 0


def _loop(plant: str, agent_of):
    ec = EvalCfg(controllers=("drrl",), delays=("paper-var",), plants=(plant,), seeds=(SEED,),
                 duration_s=DURATION_S)  # fmt: skip
    cfg = ec.loop_cfg(ec.delays[0])
    path, _ = PathCache().get(ec.trajectory, SEED, ec.num_steps, cfg.period_s)
    agent = agent_of(AgentContext.for_loop(cfg, None))
    loop = TeleopLoop(cfg, agent, PathLeader(path))
    loop.reset(SEED)
    return loop, agent, ec.num_steps, int(SKIP_S / cfg.period_s)


def weights_row(plant: str) -> dict:
    loop, agent, n, skip = _loop(plant, lambda ctx: make_controller("drrl-nominal-gated", ctx))
    w, step, err = [], [], []
    for k in range(n):
        err.append(loop.step().error_m)
        if k >= skip:
            w.append(agent.gate.weight[:6].copy())
            step.append(np.abs(agent.gate_step_nm()))
    return {"plant": plant, "weight": np.mean(w, axis=0).tolist(),
            "step_nm": np.mean(step, axis=0).tolist(),
            "mean_mm": 1e3 * float(np.mean(err))}  # fmt: skip


def share_row(name: str) -> dict:
    share = np.asarray(SHARES[name], float)

    def agent_of(ctx):
        return ResidualAgent("gate", make_estimator("lstm", ctx), ctx.nominal,
                             agent_dynamics(ctx, GATE_RESIDUAL), GATE_RESIDUAL,
                             lambda _obs: share)  # fmt: skip

    loop, _, n, _ = _loop(SHARE_PLANT, agent_of)
    err = [loop.step().error_m for _ in range(n)]
    return {"plant": SHARE_PLANT, "share_on": name, "mean_mm": 1e3 * float(np.mean(err))}


def markdown(weights: list[dict], shares: list[dict]) -> str:
    head = "| plant | " + " | ".join(f"w J{j}" for j in range(1, 7)) + " | " + " | ".join(
        f"step J{j} (Nm)" for j in range(1, 7)) + " |"  # fmt: skip
    lines = [head, "|" + "---|" * 13]
    for r in weights:
        lines.append(f"| {r['plant']} | " + " | ".join(f"{x:.2f}" for x in r["weight"]) + " | "
                     + " | ".join(f"{x:.2f}" for x in r["step_nm"]) + " |")  # fmt: skip
    lines += ["", "| plant | share 1 on | mean (mm) |", "|---|---|---|"]
    lines += [f"| {r['plant']} | {r['share_on']} | {r['mean_mm']:.2f} |" for r in shares]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as pool:
        weights = list(pool.map(weights_row, PLANTS))
        shares = list(pool.map(share_row, SHARES))
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "results.json").write_text(json.dumps(
        {"seed": SEED, "duration_s": DURATION_S, "skip_s": SKIP_S, "weights": weights,
         "shares": shares}, indent=1) + "\n")  # fmt: skip
    (a.out / "results.md").write_text(markdown(weights, shares))
    print(markdown(weights, shares))
    return 0


if __name__ == "__main__":
    sys.exit(main())

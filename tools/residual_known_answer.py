"""The adaptive cancel's known-answer case: what its least squares reads on plants whose
friction is known, by design of the cancel.

    python tools/residual_known_answer.py [--duration 20] [--out FILE]

FILE defaults to results/residual-known-answer/known-answer.json.

Each arm runs ``drrl-nominal-adapt``'s agent (the fused estimator, the friction feed-forward
law, the adaptive cancel, no policy) with the cancel's basis holding one friction column or
two (Coulomb and viscous apart) and its least squares reading the equations of all seven
joints or of joints 1-6. The plants: the nominal one, doubled friction (Coulomb and viscous
+1.0 each), doubled Coulomb friction alone (the viscous part unchanged) and tripled viscous
friction alone (+2.0). ``lissajous``, ``paper-var``, seed 0; the reading is the mean of
theta and the error the mean TCP error, both after the first 2 s. The four column designs
run without the viscous column's prior (``ResidualCfg.viscous_prior`` off: the ridge of the other
columns' ``RIDGE`` for the arm); the shipped design is two columns on joints 1-6 with it.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from drrl_core.controllers import AgentContext
from drrl_core.controllers.mismatch_basis import plant_sizes
from drrl_core.controllers.residual import (
    LEARNED_RESIDUAL,
    ResidualAgent,
    agent_dynamics,
    make_estimator,
)
from drrl_core.evaluate import EvalCfg, PathCache
from drrl_core.leader import PathLeader
from drrl_core.loop import TeleopLoop
from drrl_core.threads import limit_threads

PLANTS = ("nominal", "friction:2", "friction:2+damping:0.5", "damping:3")
DESIGNS = (
    # (name, viscous column, joints read, the viscous column's prior)
    ("one friction column, 7 joints (the previous cancel)", False, 7, False),
    ("one friction column, joints 1-6", False, 6, False),
    ("Coulomb and viscous columns, 7 joints", True, 7, False),
    ("Coulomb and viscous columns, joints 1-6", True, 6, False),
    ("Coulomb and viscous columns, joints 1-6, viscous prior (shipped)", True, 6, True),
)
SKIP_S = 2.0


def run_arm(plant: str, viscous: bool, joints: int, prior: bool, duration_s: float) -> dict:
    cfg = EvalCfg(controllers=("drrl-nominal-adapt",), delays=("paper-var",), plants=(plant,),
                  duration_s=duration_s)  # fmt: skip
    loop_cfg = cfg.loop_cfg(cfg.delays[0], cfg.plants[0])
    path, _ = PathCache().get(cfg.trajectory, 0, cfg.num_steps, loop_cfg.period_s)
    ctx = AgentContext.for_loop(loop_cfg)
    rcfg = replace(LEARNED_RESIDUAL, viscous_basis=viscous, cancel_joints=joints,
                   viscous_prior=prior)  # fmt: skip
    agent = ResidualAgent("known-answer", make_estimator("lstm", ctx), ctx.nominal,
                          agent_dynamics(ctx, rcfg), rcfg)  # fmt: skip
    loop = TeleopLoop(loop_cfg, agent, PathLeader(path))
    loop.reset(0)
    err, theta = [], []
    skip = int(SKIP_S / loop_cfg.period_s)
    for k in range(cfg.num_steps):
        err.append(loop.step().error_m)
        if k >= skip:
            theta.append(agent.adaptive.theta.copy())
    return {
        "mean_error_mm": 1e3 * float(np.mean(err[skip:])),
        "reading": np.mean(theta, axis=0).round(4).tolist(),
        "truth": plant_sizes(loop.plant_params, viscous).round(4).tolist(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument(
        "--out", type=Path, default=Path("results/residual-known-answer/known-answer.json")
    )
    args = ap.parse_args()
    if not args.duration > SKIP_S:
        ap.error(f"--duration must be more than the {SKIP_S} s skipped, got {args.duration}")
    limit_threads()
    rows = []
    for plant in PLANTS:
        for name, viscous, joints, prior in DESIGNS:
            r = run_arm(plant, viscous, joints, prior, args.duration)
            rows.append({"plant": plant, "design": name, **r})
            print(f"{plant:24s} {name:66s} {r['mean_error_mm']:6.2f} mm  read {r['reading']} "
                  f"(true {r['truth']})", flush=True)  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"trajectory": "lissajous", "delay": "paper-var", "seed": 0,
            "duration_s": args.duration, "skip_s": SKIP_S,
            "theta": "payload kg, mass scale - 1, friction (or Coulomb) scale - 1"
                     "[, viscous scale - 1]"}  # fmt: skip
    args.out.write_text(json.dumps({"settings": meta, "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

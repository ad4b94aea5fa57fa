"""The residual's known-answer case: on a plant whose friction is known, which friction
correction on top of the adaptive cancel tracks best, and where the shipped student lands.

    python tools/residual_known_answer.py [--duration 20] [--out results/residual-known-answer.json]

Each arm runs the agent of ``drrl`` (the fused estimator, the friction feed-forward law, the
adaptive cancel) with the friction size it feeds forward set by a rule instead of the
student: the cancel's own reading ``theta`` plus a constant, the reading times a constant
gain, or the plant's true friction (privileged: the right answer). The payload and link-mass
sizes stay the cancel's. ``lissajous``, ``paper-var``, seed 0, mean TCP error after the first
2 s. The last arm is the shipped ``drrl`` itself.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from drrl_core.controllers import AgentContext, make_controller
from drrl_core.controllers.residual import LEARNED_RESIDUAL, PLANT_ACTION_SPAN
from drrl_core.evaluate import EvalCfg, PathCache
from drrl_core.leader import PathLeader
from drrl_core.loop import TeleopLoop
from drrl_core.threads import limit_threads

PLANTS = ("nominal", "friction:2")
FRICTION = 2  # theta's friction index (friction scale - 1)
SKIP_S = 2.0
# Each rule: (name, total friction size from (reading, truth)).
RULES = (
    ("the cancel's reading alone", lambda th, true: th),
    ("reading - 0.15", lambda th, true: th - 0.15),
    ("reading + 0.15", lambda th, true: th + 0.15),
    ("reading + 0.30", lambda th, true: th + 0.30),
    ("reading x 2.0", lambda th, true: 2.0 * th),
    ("reading x 2.7", lambda th, true: 2.7 * th),
    ("the truth (privileged)", lambda th, true: true),
)


def run_arm(plant: str, duration_s: float, rule=None) -> dict:
    cfg = EvalCfg(controllers=("drrl",), delays=("paper-var",), plants=(plant,),
                  duration_s=duration_s)  # fmt: skip
    loop_cfg = cfg.loop_cfg(cfg.delays[0], cfg.plants[0])
    path, _ = PathCache().get(cfg.trajectory, 0, cfg.num_steps, loop_cfg.period_s)
    agent = make_controller("drrl", AgentContext.for_loop(loop_cfg))
    loop = TeleopLoop(loop_cfg, agent, PathLeader(path))
    loop.reset(0)
    true = loop.plant_params.friction_scale - 1.0
    if rule is not None:
        # The size action of the cancel's correction: what the rule asks minus the reading.
        agent.rcfg = replace(LEARNED_RESIDUAL, action="plant", action_filter_steps=0.0)
        span = PLANT_ACTION_SPAN[FRICTION]

        def policy(_obs):
            th = agent.adaptive.theta[FRICTION]
            return np.array([(rule(th, true) - th) / span])

        agent.policy = policy
    err, read, fed = [], [], []
    skip = int(SKIP_S / loop_cfg.period_s)
    for k in range(cfg.num_steps):
        err.append(loop.step().error_m)
        if k >= skip:
            th = agent.adaptive.theta[FRICTION]
            read.append(th)
            fed.append(np.nan if rule is None else rule(th, true))
    return {"mean_error_mm": 1e3 * float(np.mean(err[skip:])), "reading": float(np.mean(read)),
            "friction_fed_forward": None if rule is None else float(np.mean(fed)),
            "truth": true}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--out", type=Path, default=Path("results/residual-known-answer.json"))
    args = ap.parse_args()
    limit_threads()
    rows = []
    for plant in PLANTS:
        for name, rule in RULES:
            r = run_arm(plant, args.duration, rule)
            rows.append({"plant": plant, "arm": name, **r})
            fed, true = r["friction_fed_forward"], r["truth"]
            print(f"{plant:12s} {name:28s} {r['mean_error_mm']:6.2f} mm "
                  f"(friction fed forward {fed:+.3f}, true {true:+.1f})")  # fmt: skip
        r = run_arm(plant, args.duration)  # (the student's own friction, not logged here)
        rows.append({"plant": plant, "arm": "the shipped drrl", **r})
        print(f"{plant:12s} {'the shipped drrl':28s} {r['mean_error_mm']:6.2f} mm")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"trajectory": "lissajous", "delay": "paper-var", "seed": 0,
            "duration_s": args.duration, "skip_s": SKIP_S}  # fmt: skip
    args.out.write_text(json.dumps({"settings": meta, "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""What a learned residual learned: its torque per joint beside the privileged teacher's.

    python tools/learned_torque.py drrl-paper --plant nominal payload:1.0 friction:2 tilt:3 \
        --out results/paper-row/learned-torque

For each plant and seed, one ``drrl eval``-protocol run (``paper-var``, ``lissajous``, 50 s
by default) of CONTROLLER, recording at every step its learned torque (``info.torque_nm
["learned"]``) and the teacher's correction at the same prepared step (the plant's inverse
dynamics minus the agent's: :class:`~drrl_core.controllers.teacher.MismatchTeacher`), the
first second left out (the start's transient). Per plant and joint J1-J6: both torques'
mean and standard deviation, their correlation, and the learned torque's least-squares share
of the teacher's, <learned, teacher> / <teacher, teacher>. ``DIR`` gets ``results.json`` and
``results.md`` (the table ``make readme`` pastes).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from drrl_core.controllers.registry import AgentContext, make_controller
from drrl_core.controllers.teacher import MismatchTeacher
from drrl_core.evaluate import EvalCfg, PathCache
from drrl_core.leader import PathLeader
from drrl_core.loop import TeleopLoop
from drrl_core.plants import parse_plant

JOINTS = 6
SKIP_S = 1.0


def run(controller: str, plant: str, seed: int, delay: str, duration_s: float) -> dict:
    """One run's learned and teacher torques (steps x joints) after the first second."""
    ec = EvalCfg(controllers=(controller,), delays=(delay,), plants=(plant,), seeds=(seed,),
                 duration_s=duration_s)  # fmt: skip
    cfg = ec.loop_cfg(ec.delays[0])
    path, _ = PathCache().get(ec.trajectory, seed, ec.num_steps, cfg.period_s)
    agent = make_controller(controller, AgentContext.for_loop(cfg, None))
    loop = TeleopLoop(cfg, agent, PathLeader(path))
    loop.reset(seed)
    teacher = MismatchTeacher(loop.plant_params, agent.dyn)
    learned, taught, err = [], [], []
    for k in range(ec.num_steps):
        rec = loop.step()
        if rec.diverged:
            raise ValueError(f"{controller} on {plant}, seed {seed}: diverged at step {k}")
        torque = agent.info.torque_nm
        if "learned" not in torque:
            raise ValueError(f"{controller} has no learned part (info.torque_nm['learned'])")
        if k * cfg.period_s >= SKIP_S:
            learned.append(np.asarray(torque["learned"], float)[:JOINTS])
            taught.append(teacher.for_agent(agent)[:JOINTS])
        err.append(rec.error_m)
    return {"learned": np.array(learned), "teacher": np.array(taught),
            "mean_m": float(np.mean(err))}  # fmt: skip


def rows(plant: str, runs: list[dict]) -> list[dict]:
    lrn = np.concatenate([r["learned"] for r in runs])
    tch = np.concatenate([r["teacher"] for r in runs])
    out = []
    for j in range(JOINTS):
        a, b = lrn[:, j], tch[:, j]
        corr = float(np.corrcoef(a, b)[0, 1]) if a.std() > 1e-9 and b.std() > 1e-9 else None
        power = float(b @ b)
        out.append({
            "plant": plant, "joint": f"J{j + 1}",
            "learned_mean_nm": float(a.mean()), "learned_std_nm": float(a.std()),
            "teacher_mean_nm": float(b.mean()), "teacher_std_nm": float(b.std()),
            "corr": corr, "share": float(a @ b) / power if power > 1e-9 else None,
        })  # fmt: skip
    return out


def markdown(table: list[dict]) -> str:
    head = ("plant", "joint", "learned mean (Nm)", "learned std", "teacher mean (Nm)",
            "teacher std", "corr", "share of the teacher's")  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    fmt = lambda v: "-" if v is None else f"{v:+.2f}"  # noqa: E731
    for r in table:
        lines.append(f"| {r['plant']} | {r['joint']} | {r['learned_mean_nm']:+.2f} | "
                     f"{r['learned_std_nm']:.2f} | {r['teacher_mean_nm']:+.2f} | "
                     f"{r['teacher_std_nm']:.2f} | {fmt(r['corr'])} | "
                     f"{fmt(r['share'])} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("controller")
    ap.add_argument("--plant", nargs="+", required=True)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--delay", default="paper-var")
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    for p in a.plant:
        parse_plant(p)  # a bad spec is refused before any run
    jobs = [(a.controller, p, s, a.delay, a.duration) for p in a.plant for s in a.seeds]
    if a.workers <= 1:
        done = [run(*job) for job in jobs]
    else:
        with ProcessPoolExecutor(max_workers=a.workers) as pool:
            done = list(pool.map(run, *zip(*jobs, strict=True)))
    table = []
    for i, p in enumerate(a.plant):
        table += rows(p, done[i * len(a.seeds) : (i + 1) * len(a.seeds)])
    a.out.mkdir(parents=True, exist_ok=True)
    errors = {f"{j[1]}/{j[2]}": r["mean_m"] for j, r in zip(jobs, done, strict=True)}
    (a.out / "results.json").write_text(json.dumps(
        {"controller": a.controller, "delay": a.delay, "seeds": a.seeds,
         "duration_s": a.duration, "skip_s": SKIP_S, "rows": table, "mean_m": errors},
        indent=1) + "\n")  # fmt: skip
    (a.out / "results.md").write_text(markdown(table))
    print(markdown(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())

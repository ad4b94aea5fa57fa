"""Why the first learned gate under-shared the wrist: which student fits the label off the
plants that move it.

    python tools/gate_student_fit.py --out results/residual-gate/student-fit

Rollouts of the adaptive cancel alone (the zero share: DAgger's round 0) on the gate
student's training family (``drrl train-residual --student gate``'s episodes, 2.4 s after the
2 s warm-up) give observations and teacher labels; each student is fitted on half of them
with the trainer's own fit (:func:`drrl_core.training.supervised.fit`, its defaults) and
scored on the other half and on rollouts of single evaluation plants. The score is the
label's relative error, mean((gain * share - label)^2) / mean(label^2): 0 is the teacher's
torque, 1 the adaptive cancel alone (a share of zero), above 1 worse than it. The students:

- ``mlp``: the dense 64x64 net over the 18 inputs (the first shipped gate's);
- ``per-joint, unscaled``: one 64x64 net shared by the joints, inputs as observed;
- ``per-joint``: the same with the step read at 5 per Nm
  (:data:`~drrl_core.training.per_joint.GATE_INPUT_SCALES`, what the gate now trains).

``DIR`` gets ``results.json`` and ``results.md`` (the table ``make readme`` pastes).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

FAMILY_EPISODES, PLANT_EPISODES, EPISODE_STEPS = 48, 6, 600
PLANTS = ("links:0.2:1", "tilt:3", "ripple:0.3:32", "payload:1.0", "friction:2")
STUDENTS = ("mlp", "per-joint, unscaled", "per-joint")
SEED = 0


def _collect(job: tuple[str, int, int]) -> dict:
    """``(plant or "family", episodes, first seed)``: stacked observations, labels, gains."""
    from drrl_core.training.env import TeleopEnv
    from drrl_core.training.residual import ResidualTrainCfg
    from drrl_core.training.supervised import _Teachers, rollout, zero_policy

    plant, episodes, seed0 = job
    cfg = ResidualTrainCfg.from_preset("cpu", seed=SEED, student="gate")
    ep = cfg.episode if plant == "family" else replace(cfg.episode, plant=plant)
    ep = replace(ep, episode_steps=EPISODE_STEPS)
    env = TeleopEnv(cfg.task, ep, ep.bank_of(ep.bank))
    teachers, zero = _Teachers(), zero_policy(cfg.task.obs_dim, cfg.task.act_dim)
    runs = [rollout(env, zero, seed0 + s, teachers, cfg.supervised.label_limit)
            for s in range(episodes)]  # fmt: skip
    return {k: np.concatenate([r[k] for r in runs]) for k in ("obs", "label", "gain")}


def _student(name: str):
    from drrl_core.training.per_joint import PerJointNet
    from drrl_core.training.supervised import SupervisedCfg, _student

    sup = SupervisedCfg()
    if name == "per-joint, unscaled":
        return PerJointNet(18, 6, sup.net_arch, scales=(1.0, 1.0, 1.0))
    return _student(18, 6, replace(sup, net="per-joint" if name == "per-joint" else "mlp"))


def relative_error(net, d: dict) -> float:
    import torch

    with torch.no_grad():
        share = torch.tanh(net(torch.as_tensor(d["obs"]))).numpy()
    return float(np.mean((d["gain"] * share - d["label"]) ** 2) / np.mean(d["label"] ** 2))


def fit_row(name: str, train: dict, tests: dict[str, dict]) -> dict:
    import torch

    from drrl_core.training.supervised import SupervisedCfg, fit

    torch.manual_seed(SEED)
    net = _student(name)
    fit(net, train["obs"], train["label"], SupervisedCfg(), "cpu",
        np.random.default_rng(SEED), gain=train["gain"])  # fmt: skip
    return {"student": name, **{k: relative_error(net, d) for k, d in tests.items()}}


def markdown(rows: list[dict]) -> str:
    cols = ["held-out family", *PLANTS]
    lines = ["| student | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 1)]
    lines += [f"| {r['student']} | " + " | ".join(f"{r[c]:.2f}" for c in cols) + " |"
              for r in rows]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    half = FAMILY_EPISODES // 2
    jobs = [("family", half, 1000), ("family", half, 2000)]
    jobs += [(p, PLANT_EPISODES, 3000) for p in PLANTS]
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as pool:
        data = list(pool.map(_collect, jobs))
    train, tests = data[0], {"held-out family": data[1], **dict(zip(PLANTS, data[2:], strict=True))}
    rows = [fit_row(s, train, tests) for s in STUDENTS]
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "results.json").write_text(json.dumps(
        {"seed": SEED, "family_episodes": FAMILY_EPISODES, "plant_episodes": PLANT_EPISODES,
         "episode_steps": EPISODE_STEPS, "rows": rows}, indent=1) + "\n")  # fmt: skip
    (a.out / "results.md").write_text(markdown(rows))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

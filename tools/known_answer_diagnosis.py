"""Why SAC missed the known answer: the critic's action gradient against the true slope.

    python tools/known_answer_diagnosis.py RUN_DIR [RUN_DIR ...] --out DIR

Each RUN_DIR is a ``drrl train-residual --known-answer payload`` run (whole or cut short)
with its ``probes.json`` (:func:`drrl_core.training.known_answer.critic_alignment` every
500 decisions: the cosine of the critic's action gradient with the answer J^T m g). The
tool also measures the true slope along the answer by finite differences in the simulation
(:func:`~drrl_core.training.known_answer.pulse_gain`: a pulse of +-0.2 of the answer at one
decision of a held-out episode under the zero correction, the discounted return over the
next 20 decisions), at four decisions of each of two held-out episodes, and the same
pulses' reward decision by decision (:func:`~drrl_core.training.known_answer.pulse_response`:
when a torque's effect shows, what the reward shift rests on). ``DIR`` gets
``results.json`` and ``results.md`` (the table ``make readme`` pastes).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from drrl_core.training import known_answer

PULSE_SEEDS = (500, 501)
PULSE_AT = (20, 50, 80, 110)
PROBE_STEPS = (500, 1000, 2000, 3000)
RESPONSE_LAGS = 12


def run_row(run: Path) -> dict:
    """A run's set-up (from its ``sac_config.json``) and its probes at ``PROBE_STEPS``."""
    sac = json.loads((run / "sac_config.json").read_text())
    probes = {p["step"]: p["critic_cos"] for p in json.loads((run / "probes.json").read_text())}
    return {
        "run": str(run),
        "seed": sac["seed"],
        "warmup": "policy" if sac.get("warmup_from_policy") else "uniform",
        "critic_action_zero_init": bool(sac.get("critic_action_zero_init")),
        "explore_std": round(math.exp(sac["residual_start_log_std"]), 3),
        "reward_shift": int(sac.get("reward_shift_steps", 0)),
        "critic_cos": {str(k): probes.get(k) for k in PROBE_STEPS},
    }


def markdown(res: dict) -> str:
    head = ("| warm-up | critic's start on actions | exploration std | reward shift | seed | "
            + " | ".join(f"critic cos at {k}" for k in PROBE_STEPS) + " |")  # fmt: skip
    lines = [head, "|" + "---|" * (5 + len(PROBE_STEPS))]
    for r in res["runs"]:
        cos = [r["critic_cos"][str(k)] for k in PROBE_STEPS]
        lines.append(
            f"| {r['warmup']} | {'zero' if r['critic_action_zero_init'] else 'random'} | "
            f"{r['explore_std']:g} | {r['reward_shift']} | {r['seed']} | "
            + " | ".join("-" if c is None else f"{c:+.2f}" for c in cos)
            + " |"
        )
    g = res["pulse_gain"]
    n = len(g["values"])
    lines += ["", f"True slope along the answer (finite differences, {n} states of "
              f"{len(PULSE_SEEDS)} held-out episodes): mean {g['mean']:+.2f}, min "
              f"{g['min']:+.2f}, positive at {g['positive']} of {n}."]  # fmt: skip
    resp = res.get("pulse_response")
    if resp:
        lines += ["", "The same pulses' state reward, decision by decision after the pulse "
                  "(mean over the states):", "",
                  "| decisions after | " + " | ".join(str(j) for j in range(len(resp))) + " |",
                  "|" + "---|" * (len(resp) + 1),
                  "| slope | " + " | ".join(f"{x:+.2f}" for x in resp) + " |"]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    args = p.parse_args(argv)
    missing = [str(d) for d in args.runs if not (d / "probes.json").is_file()]
    if missing:
        p.error(f"no probes.json in {', '.join(missing)}")
    cfg = known_answer.KnownAnswerCfg()
    env = cfg.validation_env()
    gains = [known_answer.pulse_gain(cfg, env, s, k) for s in PULSE_SEEDS for k in PULSE_AT]
    responses = [known_answer.pulse_response(cfg, env, s, k, horizon=RESPONSE_LAGS)
                 for s in PULSE_SEEDS for k in PULSE_AT]  # fmt: skip
    res = {
        "runs": [run_row(r) for r in args.runs],
        "pulse_gain": {
            "values": [round(g, 4) for g in gains],
            "mean": float(np.mean(gains)),
            "min": float(np.min(gains)),
            "positive": int(np.sum(np.array(gains) > 0)),
            "seeds": list(PULSE_SEEDS),
            "at_decisions": list(PULSE_AT),
        },  # fmt: skip
        "pulse_response": [round(float(x), 4) for x in np.mean(responses, axis=0)],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    (args.out / "results.md").write_text(markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Prediction error against horizon: the Kalman filter, the network alone and the agent's fused
estimator, open loop on the leader's own path (no follower, so the estimators alone).

    python tools/estimator_horizon_figure.py [--duration 30]

Each estimator reads the leader's samples through the state channel (``resample``, seed 0)
under the paper's three delay settings and answers for the time the torque acts (now + 13
steps): its horizon is the held sample's age plus 13 steps. The error is the tool distance
between the estimate's and the true leader's configuration at the target time (forward
kinematics, every fifth step after the first 2 s), pooled over the three settings and
averaged per 40 ms of horizon. A second table, constant delays of 40 and 120 ms, is in the
JSON only (one horizon each). Writes results/estimator-horizon/horizon.png and .json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from drrl_core import evaluate as ev
from drrl_core.channel import ChannelCfg, StateChannel
from drrl_core.controllers import AgentContext, NominalCfg, learned
from drrl_core.estimators.base import EstimatorInput
from drrl_core.estimators.kalman import KalmanExtrapolator
from drrl_core.kinematics import TcpKinematics
from drrl_core.timing import CONTROL_PERIOD_S

PATHS = {
    "lissajous": ("lissajous", 0),
    "slow figure8 (seed 100)": ("figure8", 100),
    "jumps (seed 0)": ("jumps", 0),
    "dragged path": ("csv:results/references/operator-drag.csv", 0),
}
DELAYS = ("paper-low", "paper-high", "paper-var")
CONSTANT = ("constant:40", "constant:120")
LEAD_STEPS = 13
SKIP_S = 2.0
BIN_MS = 40.0


def estimators(ctx: AgentContext) -> dict:
    return {
        "extrapolate (Kalman)": lambda: KalmanExtrapolator(period_s=ctx.period_s),
        "network alone": lambda: learned.lstm_estimator(ctx, "lstm"),
        "fused (drrl-nominal)": lambda: learned.agent_estimator(ctx, "fused"),
    }


def errors(est, path, steps: int, delay: str, fk: TcpKinematics) -> tuple[list, list]:
    """(horizon ms, tool error mm) of every fifth step after the first 2 s."""
    channel = StateChannel(ChannelCfg(delay=delay))
    channel.reset(path.q[0], seed=0)
    est.reset(path.q[0])
    skip = int(SKIP_S / CONTROL_PERIOD_S)
    hs, errs = [], []
    for k in range(steps):
        sample = channel.step(path.q[k], path.qd[k])
        e = est.estimate(EstimatorInput(k, sample, LEAD_STEPS))
        if k >= skip and k % 5 == 0:  # forward kinematics is the cost here
            t = min(k + LEAD_STEPS, path.num_steps - 1)
            hs.append((sample.age_steps + LEAD_STEPS) * CONTROL_PERIOD_S * 1000)
            errs.append(1000 * np.linalg.norm(fk.tcp_m(e.q) - path.x_m[t]))
    return hs, errs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", type=Path, default=Path("results/estimator-horizon/horizon"))
    args = ap.parse_args()
    steps = int(args.duration / CONTROL_PERIOD_S)
    ctx = AgentContext(NominalCfg())
    fk = TcpKinematics()
    cache = ev.PathCache()
    table: dict = {}
    constant: dict = {}
    for title, (spec, seed) in PATHS.items():
        path, _ = cache.get(spec, seed, steps, CONTROL_PERIOD_S)
        for name, make in estimators(ctx).items():
            hs, es = [], []
            for d in DELAYS:
                h, e = errors(make(), path, steps, d, fk)
                hs += h
                es += e
            b = np.floor(np.asarray(hs) / BIN_MS).astype(int)
            es = np.asarray(es)
            table.setdefault(title, {})[name] = {
                str((i + 0.5) * BIN_MS): float(es[b == i].mean()) for i in sorted(set(b))
            }
            constant.setdefault(title, {})[name] = {
                d: float(np.mean(errors(make(), path, steps, d, fk)[1])) for d in CONSTANT
            }
            row = " ".join(f"{v:7.2f}" for v in table[title][name].values())
            const = " ".join(f"{v:7.2f}" for v in constant[title][name].values())
            print(f"{title:26s} {name:22s} {row} | constant {const}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"delays": DELAYS, "bin_ms": BIN_MS, "duration_s": args.duration,
            "mean_mm_by_horizon_ms": table, "constant_delay_mean_mm": constant}  # fmt: skip
    args.out.with_suffix(".json").write_text(json.dumps(meta, indent=1))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PATHS), figsize=(4 * len(PATHS), 3.4))
    for ax, (title, rows) in zip(axes, table.items(), strict=True):
        for name, row in rows.items():
            ax.plot([float(h) for h in row], list(row.values()), marker="o", label=name)
        ax.set_title(title)
        ax.set_xlabel("horizon (ms)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("mean tool error of the estimate (mm)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out.with_suffix(".png"), dpi=110)
    print(f"wrote {args.out.with_suffix('.png')}, {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()

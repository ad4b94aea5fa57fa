"""The residual's training record as one figure: closed-loop validation error against
environment steps for each stage, beside the zero correction (the hand-written cancel).

    python tools/residual_stages_figure.py results/residual-training/residual-bc \
        results/residual-training/residual-sac --out results/residual-training/stages.png

Reads each run folder's ``log.csv`` and ``summary.json`` (the supervised stage logs mean
validation error in m; a SAC fine-tuning logs minus the mean error in mm).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path


def _series(run: Path) -> tuple[str, list[float], list[float], float | None]:
    rows = list(csv.DictReader((run / "log.csv").open()))
    summary = json.loads((run / "summary.json").read_text())
    if "validation_error_m" in rows[0]:  # the supervised stage: one row per DAgger round
        xs = [float(r["env_steps"]) for r in rows]
        ys = [1e3 * float(r["validation_error_m"]) for r in rows]
        return (
            "supervised (DAgger rounds)",
            xs,
            ys,
            1e3 * summary["zero_residual_validation_error_m"],
        )
    rows = [r for r in rows if r["validation_return"] != ""]
    xs = [float(r["step"]) for r in rows]
    ys = [-float(r["validation_return"]) for r in rows]
    student = summary.get("student_validation_score")
    return "SAC from the student", xs, ys, None if student is None else -student


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+", help="run folders (log.csv, summary.json)")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(args.runs), figsize=(5.5 * len(args.runs), 3.6), squeeze=False)
    for ax, run in zip(axes[0], args.runs, strict=True):
        label, xs, ys, ref = _series(run)
        ax.plot(xs, ys, "o-", label=label)
        if ref is not None:
            name = "zero correction" if label.startswith("supervised") else "the student"
            ax.axhline(ref, color="k", ls="--", lw=1, label=f"{name} ({ref:.2f} mm)")
        ax.set_xlabel("environment steps")
        ax.set_ylabel("validation mean TCP error (mm)")
        ax.set_title(run.name)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

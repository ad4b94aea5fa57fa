"""The known-answer benchmark's report: the seeds' runs of
:func:`drrl_core.training.known_answer.train` gathered into a table and a learning-curve
figure (``drrl train-residual --known-answer CASE --seeds ...``, ``tools/known_answer_report.py``).
"""

from __future__ import annotations

import json
from pathlib import Path

from drrl_core.training.known_answer import TARGET_GAP_CLOSED


def report(run_dirs: list[Path], dest: Path, replayed: dict[str, float] | None = None) -> dict:
    """Gather the seeds' ``known_answer.json`` into ``dest/results.json``, ``results.md``
    and the learning-curve figure ``curves.png`` (with ``replayed``:
    :func:`replayed_answer_mm`'s references, recorded beside them)."""
    runs = [json.loads((Path(d) / "known_answer.json").read_text()) for d in run_dirs]
    if not runs:
        raise ValueError("no known_answer.json among the run folders")
    dest.mkdir(parents=True, exist_ok=True)
    met = sum(r["best_gap_closed"] >= TARGET_GAP_CLOSED for r in runs)
    configs = [json.loads((Path(d) / "known_answer_config.json").read_text()) for d in run_dirs]
    res = {"case": runs[0]["case"], "plant": runs[0]["plant"], "runs": runs,
           "seeds_meeting_target": met, "target_gap_closed": TARGET_GAP_CLOSED,
           "actor_lr": sorted({c["sac"]["actor_lr"] for c in configs}),
           "replayed_mm": replayed}  # fmt: skip
    (dest / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    (dest / "results.md").write_text(markdown(res))
    _figure(runs, dest / "curves.png")
    return res


def markdown(res: dict) -> str:
    """One row a seed: the references and SAC's best validation error (mm)."""
    lines = ["| seed | zero | exact J^T m g | teacher | wrong sign | SAC (best) | gap closed "
             "| training wall s |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in res["runs"]:
        ref = r["references_mm"]
        cells = [r["seed"], *(f"{ref[k]:.1f}" for k in ("zero", "exact", "teacher", "wrong-sign")),
                 f"{r['best_error_mm']:.1f}", f"{100 * r['best_gap_closed']:.0f} %",
                 f"{r['train_wall_s']:.0f}"]  # fmt: skip
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    rep = res.get("replayed_mm")
    if rep:
        lines += ["", f"With the follower-side predictor replaying the residual: zero "
                  f"{rep['zero']:.1f} mm, the exact J^T m g {rep['exact']:.1f} mm."]  # fmt: skip
    return "\n".join(lines) + "\n"


def _figure(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for r in runs:
        c = r["curve"]
        ax.plot([p["train_wall_s"] / 60 for p in c], [p["error_mm"] for p in c],
                marker=".", label=f"SAC seed {r['seed']}")  # fmt: skip
    ref = runs[0]["references_mm"]
    for name, style in (("zero", "k--"), ("exact", "g--"), ("teacher", "b:")):
        ax.axhline(ref[name], color=style[0], ls=style[1:], lw=1, label=name)
    target = ref["zero"] - TARGET_GAP_CLOSED * (ref["zero"] - ref["exact"])
    ax.axhline(target, color="r", lw=0.8, label="80 % of the gap")
    ax.set_xlabel("training wall time (min, one core)")
    ax.set_ylabel("validation mean TCP error (mm)")
    ax.set_title(f"known answer: {runs[0]['plant']}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

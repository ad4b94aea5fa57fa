"""Paste the generated tables into README.md and every docs/*.md page, between their markers.

    python tools/readme_tables.py          # rewrite every page whose marked blocks are stale
    python tools/readme_tables.py --check  # exit 1, naming the pages, if any is stale

The markers: ``<!-- table:DIR -->`` (DIR/results.md as ``drrl eval`` wrote it),
``<!-- headline:DIR -->`` and ``<!-- sim2real:DIR -->`` (computed from DIR/results.json,
beside the paper's quoted rows), ``<!-- known-answer:DIR -->`` (DIR/known-answer.json of
tools/residual_known_answer.py), ``<!-- bench -->`` (one row per results/bench/*.json of
``drrl bench --json``) and ``<!-- loadtest:DIR -->`` (one row per DIR/*.json of ``drrl
loadtest --json``); each block ends at its closing marker. The numbers are never typed by
hand: each block is what the command shown beside it wrote. ``render`` computes a page's text
without writing it (tests/test_docs.py compares it with the file).
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- table:(?P<dir>[^ ]+) -->\n)(.*?)(<!-- /table -->)", re.S)
BENCH = re.compile(r"(<!-- bench -->\n)(.*?)(<!-- /bench -->)", re.S)
PARTS = ("leader", "channel", "estimator", "controller", "physics", "total")
HEADLINE = re.compile(r"(<!-- headline:(?P<dir>[^ ]+) -->\n)(.*?)(<!-- /headline -->)", re.S)
SIM2REAL = re.compile(r"(<!-- sim2real:(?P<dir>[^ ]+) -->\n)(.*?)(<!-- /sim2real -->)", re.S)
LOADTEST = re.compile(r"(<!-- loadtest:(?P<dir>[^ ]+) -->\n)(.*?)(<!-- /loadtest -->)", re.S)
KNOWN = re.compile(r"(<!-- known-answer:(?P<dir>[^ ]+) -->\n)(.*?)(<!-- /known-answer -->)", re.S)
# The paper's Table "Sim-to-real tracking error comparison of DR-RL" (90-290 ms, m): quoted.
PAPER_SIM2REAL = {"mean": (0.037, 0.045), "max": (0.063, 0.078)}
DELAYS = ("paper-low", "paper-high", "paper-var")
# The paper's Table "Tracking error metrics in simulation" (mean / P95 / max, m): quoted, not
# measured here.
PAPER_ROWS = {
    "paper: DR-RL": ("0.036 / 0.059 / 0.062", "0.050 / 0.079 / 0.083", "0.037 / 0.060 / 0.063"),
    "paper: PMDC": ("0.099 / 0.139 / 0.142", "0.119 / 0.168 / 0.172", "0.100 / 0.140 / 0.142"),
    "paper: PD": ("0.24 / 0.371 / 0.509", "0.618 / 1.091 / 1.409", "0.671 / 1.098 / 1.346"),
}


def headline_table(results_dir: Path) -> str:
    """Ours (from results.json) beside the paper's rows: mean / P95 / max per delay."""
    res = json.loads((results_dir / "results.json").read_text())
    rows = {(r["controller"], r["delay"]): r for r in res["summary"]}
    ctrls = list(dict.fromkeys(r["controller"] for r in res["summary"]))
    lines = ["| controller | " + " | ".join(DELAYS) + " |", "|---|---|---|---|"]
    for c in ctrls:
        cells = []
        for d in DELAYS:
            r = rows.get((c, d))
            if r is None:
                cells.append("-")
                continue
            txt = f"{r['mean_m']:.4f} / {r['p95_m']:.4f} / {r['max_m']:.4f}"
            if r["diverged_runs"]:
                txt += f" (diverged {r['diverged_runs']}/{r['runs']})"
            cells.append(txt)
        lines.append(f"| `{c}` | " + " | ".join(cells) + " |")
    for name, cells in PAPER_ROWS.items():
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def sim2real_table(results_dir: Path) -> str:
    """Sim (nominal plant) / Real (the ``sim2real`` plant) / Ratio per controller, mean and
    max error (means over seeds), beside the paper's real robot."""
    res = json.loads((results_dir / "results.json").read_text())
    rows = {(r["controller"], r.get("plant", "nominal")): r for r in res["summary"]}
    ctrls = list(dict.fromkeys(r["controller"] for r in res["summary"]))
    lines = [
        "| controller | metric | sim (nominal) | sim2real plant | ratio |",
        "|---|---|---|---|---|",
    ]
    for c in ctrls:
        sim, real = rows.get((c, "nominal")), rows.get((c, "sim2real"))
        if sim is None or real is None:
            continue
        for label, key in (("mean", "mean_m"), ("max", "max_m")):
            ratio = real[key] / sim[key]
            lines.append(
                f"| `{c}` | {label} (m) | {sim[key]:.4f} | {real[key]:.4f} | {ratio:.2f}x |"
            )
    for label, (sim, real) in PAPER_SIM2REAL.items():
        lines.append(f"| paper: DR-RL, real Panda | {label} (m) | {sim:.3f} | {real:.3f} | "
                     f"{real / sim:.2f}x |")  # fmt: skip
    return "\n".join(lines) + "\n"


def known_answer_table(results_dir: Path) -> str:
    """The adaptive cancel's friction reading and mean error per design and plant, from the
    ``known-answer.json`` of ``tools/residual_known_answer.py``: the Coulomb (or single
    friction) reading, then the viscous one where the design has that column, each as
    scale - 1."""
    rows = json.loads((results_dir / "known-answer.json").read_text())["rows"]
    plants = list(dict.fromkeys(r["plant"] for r in rows))
    truth = {r["plant"]: r["truth"][2:] for r in rows if len(r["truth"]) == 4}
    designs = list(dict.fromkeys(r["design"] for r in rows))
    cell = {(r["design"], r["plant"]): r for r in rows}

    def head(p: str) -> str:
        t = truth.get(p)
        return f"`{p}` (true {t[0]:+.0f} / {t[1]:+.0f})" if t else f"`{p}`"

    lines = ["| design | " + " | ".join(head(p) for p in plants) + " |",
             "|---" * (len(plants) + 1) + "|"]  # fmt: skip
    for d in designs:
        cells = []
        for p in plants:
            r = cell.get((d, p))
            if r is None:
                cells.append("-")
                continue
            reading = " / ".join(f"{v:+.2f}" for v in r["reading"][2:])
            cells.append(f"{reading}, {r['mean_error_mm']:.2f} mm")
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def bench_table() -> str:
    """One row per ``results/bench/*.json`` written by ``drrl bench --json``."""
    head = "| controller | " + " | ".join(PARTS) + " | realtime_factor |"
    lines = [head, "|" + "---|" * (len(PARTS) + 2)]
    for f in sorted((ROOT / "results" / "bench").glob("*.json")):
        b = json.loads(f.read_text())
        cells = [f"{b['parts'][p]['median_ms']:.3f}" for p in PARTS]
        lines.append(
            f"| {b['controller']} | " + " | ".join(cells) + f" | {b['realtime_factor']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def loadtest_table(folder: Path) -> str:
    """One row per ``drrl loadtest --json`` report in ``folder``."""
    lines = ["| file | controller | pollers / streams / spectators | answers (all 2xx) "
             "| state p99 (ms) | config p50 / p99 (ms) | streams delivered "
             "| spectators' view (messages/s, fewest) | spectator's change refused "
             "| real time unloaded / loaded | `ok` |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for f in sorted(folder.glob("*.json")):
        r = json.loads(f.read_text())
        cfg, spec = r["cfg"], r.get("spectators")
        answers = sum(r["status"].values())
        all_2xx = r["status"].get("2xx", 0) == answers
        cells = [
            f"`{f.name}`",
            f"`{cfg['controller']}`",
            f"{cfg['clients']} / {cfg['streams']} / {cfg.get('spectators', 0)}",
            f"{answers:,}" + ("" if all_2xx else " (not all 2xx)"),
            f"{r['state_latency']['p99_ms']:.0f}",
            f"{r['config_latency']['p50_ms']:.0f} / {r['config_latency']['p99_ms']:.0f}",
            f"{100 * r['stream_delivery']:.1f} %",
            "-" if not spec else f"{spec['view_frames_per_s']['min']:.1f}",
            "-" if not spec else ("yes" if spec["change_refused"] else "**no**"),
            f"{r['rtf_unloaded']:.3f} / {r['rtf_loaded']:.3f}",
            str(r["ok"]).lower(),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def pages() -> list[Path]:
    """Every page the markers may appear in: the README and the documentation site's."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def render(text: str) -> tuple[str, list[str]]:
    """``text`` with every marked block filled from results/; and the sources that are missing
    (their blocks are left as they are)."""
    missing: list[str] = []

    def fill(m: re.Match) -> str:
        src = ROOT / m.group("dir") / "results.md"
        if not src.is_file():
            missing.append(str(src))
            return m.group(0)
        return m.group(1) + src.read_text() + m.group(4)

    text = BLOCK.sub(fill, text)
    text = BENCH.sub(lambda m: m.group(1) + bench_table() + m.group(3), text)

    def from_json(table, name="results.json"):
        """A block filled by ``table(dir)`` from the JSON file its marker's folder holds
        (``name`` None: any JSON file of it)."""

        def fill_block(m: re.Match) -> str:
            src = ROOT / m.group("dir")
            if not (any(src.glob("*.json")) if name is None else (src / name).is_file()):
                missing.append(str(src / (name or "*.json")))
                return m.group(0)
            return m.group(1) + table(src) + m.group(4)

        return fill_block

    text = HEADLINE.sub(from_json(headline_table), text)
    text = SIM2REAL.sub(from_json(sim2real_table), text)
    text = KNOWN.sub(from_json(known_answer_table, "known-answer.json"), text)
    text = LOADTEST.sub(from_json(loadtest_table, None), text)
    return text, missing


def main(argv: list[str] | None = None) -> int:
    check = "--check" in (sys.argv[1:] if argv is None else argv)
    missing: list[str] = []
    stale: list[str] = []
    for page in pages():
        text = page.read_text()
        new, miss = render(text)
        missing += miss
        if new != text:
            stale.append(str(page.relative_to(ROOT)))
            if not check:
                page.write_text(new)
    if stale:
        print(("stale: " if check else "rewrote: ") + " ".join(stale), file=sys.stderr)
    if missing:
        print("missing:", *missing, file=sys.stderr)
    return 1 if missing or (check and stale) else 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Paste ``drrl eval`` tables into README.md between ``<!-- table:DIR -->`` markers.

    python tools/readme_tables.py        # every marked block, from DIR/results.md

The numbers are never typed by hand: each block is the ``results.md`` that the command shown
above it in the README wrote.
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


def bench_table() -> str:
    """One row per ``results/bench_*.json`` written by ``drrl bench --json``."""
    head = "| controller | " + " | ".join(PARTS) + " | realtime_factor |"
    lines = [head, "|" + "---|" * (len(PARTS) + 2)]
    for f in sorted((ROOT / "results").glob("bench_*.json")):
        b = json.loads(f.read_text())
        cells = [f"{b['parts'][p]['median_ms']:.3f}" for p in PARTS]
        lines.append(
            f"| {b['controller']} | " + " | ".join(cells) + f" | {b['realtime_factor']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    readme = ROOT / "README.md"
    text = readme.read_text()
    missing = []

    def fill(m: re.Match) -> str:
        src = ROOT / m.group("dir") / "results.md"
        if not src.is_file():
            missing.append(str(src))
            return m.group(0)
        return m.group(1) + src.read_text() + m.group(4)

    text = BLOCK.sub(fill, text)
    text = BENCH.sub(lambda m: m.group(1) + bench_table() + m.group(3), text)
    readme.write_text(text)
    if missing:
        print("missing:", *missing, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

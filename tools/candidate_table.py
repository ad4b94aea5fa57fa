"""A candidate controller's runs beside the shipped tables' rows, as one markdown table.

    python tools/candidate_table.py drrl-nominal-select results/fusion-select \
        resample jumps oof-figure8 oof-circle-fast oof-circle-slow oof-operator newest \
        constant-delay

Each TABLE names a folder of ``results/`` whose ``results.json`` the shipped ``make eval``
wrote, and ``DIR/TABLE/results.json`` the candidate's ``drrl eval`` on the same settings
(its command is in DIR's README). Writes ``DIR/results.md``: per table and setting the mean
tracking error (mm) of the candidate, ``drrl-nominal``, ``drrl-nominal-lstm`` and
``extrapolate`` (as each table has them), the candidate over ``drrl-nominal`` and over the
better of the network alone and the Kalman filter alone.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RIVALS = ("drrl-nominal", "drrl-nominal-lstm", "extrapolate")


def _rows(path: Path) -> dict[tuple, dict[str, float]]:
    out: dict[tuple, dict[str, float]] = {}
    for r in json.loads(path.read_text())["summary"]:
        key = (r["delay"], r["trajectory"], r.get("receiver"), r.get("plant", "nominal"))
        out.setdefault(key, {})[r["controller"]] = 1e3 * r["mean_m"]
    return out


def table(candidate: str, folder: Path, tables: list[str]) -> str:
    head = ["table", "delay", candidate, *RIVALS, f"{candidate} / drrl-nominal",
            f"{candidate} / better of lstm, extrapolate"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in tables:
        for f in (folder / name / "results.json", ROOT / "results" / name / "results.json"):
            if not f.is_file():
                raise ValueError(f"{f}: no such results file (a table name of results/?)")
        mine = _rows(folder / name / "results.json")
        shipped = _rows(ROOT / "results" / name / "results.json")
        for key, got in mine.items():
            if candidate not in got:
                raise ValueError(f"{folder / name}: no {candidate} row for {key}")
            c, rivals = got[candidate], shipped.get(key, {})
            if "drrl-nominal" not in rivals:
                raise ValueError(f"results/{name}: no drrl-nominal row for {key}")
            parts = [rivals[r] for r in RIVALS[1:] if r in rivals]
            better = f"{c / min(parts):.3f}" if parts else "-"
            cells = [f"`{name}`", key[0], f"{c:.2f}",
                     *(f"{rivals[r]:.2f}" if r in rivals else "-" for r in RIVALS),
                     f"{c / rivals['drrl-nominal']:.3f}", better]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        sys.exit(__doc__.strip().splitlines()[2].strip())
    candidate, folder, tables = argv[0], Path(argv[1]), argv[2:]
    (folder / "results.md").write_text(table(candidate, folder, tables))
    print(f"wrote {folder / 'results.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

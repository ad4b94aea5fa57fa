"""Paste ``drrl eval`` tables into README.md between ``<!-- table:DIR -->`` markers.

    python tools/readme_tables.py        # every marked block, from DIR/results.md

The numbers are never typed by hand: each block is the ``results.md`` that the command shown
above it in the README wrote.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- table:(?P<dir>[^ ]+) -->\n)(.*?)(<!-- /table -->)", re.S)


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

    readme.write_text(BLOCK.sub(fill, text))
    if missing:
        print("missing:", *missing, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

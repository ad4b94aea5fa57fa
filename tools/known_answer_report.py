"""Gather the seeds of ``drrl train-residual --known-answer`` into one result folder.

    python tools/known_answer_report.py runs/known-answer/seed0 runs/known-answer/seed1 \
        runs/known-answer/seed2 --out results/known-answer-sac [--replayed]

Each run folder holds the ``known_answer.json`` its training wrote (the references, the
learning curve on the held-out validation episodes, the best policy's gap closed); the
folder gets ``results.json``, ``results.md`` (the table ``make readme`` pastes) and
``curves.png`` (:func:`drrl_core.training.known_answer_report.report`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from drrl_core.training import known_answer
from drrl_core.training.known_answer_report import report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--replayed", action="store_true",
                   help="also measure the zero and the exact answer with the follower-side "
                   "predictor replaying the residual (about a minute)")  # fmt: skip
    args = p.parse_args(argv)
    missing = [str(d) for d in args.runs if not (d / "known_answer.json").is_file()]
    if missing:
        p.error(f"no known_answer.json in {', '.join(missing)} (has its training finished?)")
    replayed = None
    if args.replayed:
        saved = json.loads((args.runs[0] / "known_answer_config.json").read_text())
        keep = (
            "case",
            "estimator",
            "episode_steps",
            "validation_episodes",
            "validation_seed",
            "validation_bank_seed",
        )  # (the validation set-up; the residual is the default's)
        cfg = known_answer.KnownAnswerCfg(**{k: saved[k] for k in keep})
        replayed = known_answer.replayed_answer_mm(cfg)
    res = report(args.runs, args.out, replayed)
    print(f"{res['seeds_meeting_target']} of {len(args.runs)} seeds closed at least "
          f"{100 * res['target_gap_closed']:.0f} % of the gap: {args.out}/results.md",
          file=sys.stderr)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The closed-loop validation over several fast draws: how a shipping decision ranks two
estimators without an evaluation seed.

    python tools/estimator_fast_draws.py CANDIDATE.pt [--draws N]

Prints ``drrl-nominal``'s mean error (mm, the three paper delays, 8 s, the training
validation's channel seeds) for the shipped estimator and the candidate on the training
validation's three references and on N (default 6) draws of the fast edge reference, the
references of ``drrl train-estimator --val-edge --val-edge-draws N``
(:func:`drrl_core.training.estimator_validation.edge_lissajous`, numpy seeds 300 to 300 + N - 1: the
evaluation curve's speed, a centre and phases drawn, never its path): one drawn edge
reference ranked a seed 2 % ahead that read 51-56 % worse on the evaluation curve
(docs/changelog.md, "The estimator"), so the decision reads the mean over the draws.
"""

import argparse
from pathlib import Path

import numpy as np

from drrl_core.controllers.weights import WEIGHTS_DIR
from drrl_core.estimators.lstm import FastARLSTM
from drrl_core.estimators.lstm_net import load_weights
from drrl_core.training import estimator as te
from drrl_core.training import estimator_validation as tv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("candidate", type=Path)
    ap.add_argument("--draws", type=int, default=6)
    args = ap.parse_args()
    if args.draws < 1:
        ap.error(f"--draws must be >= 1, got {args.draws}")
    cfg = te.TrainCfg(val_edge=True, val_edge_draws=args.draws)
    paths = tv.validation_paths(cfg, None)
    nets = {
        "shipped": FastARLSTM(*load_weights(WEIGHTS_DIR / "estimator.pt")[:2]),
        "candidate": FastARLSTM(*load_weights(args.candidate)[:2]),
    }
    for name, net in nets.items():
        v = tv.validate(net, paths, cfg)["val_by_ref_m"]
        three = np.mean([v[k] for k in tv.VALIDATION_REFS]) * 1000
        edges = [v[tv.edge_ref(i)] * 1000 for i in range(args.draws)]
        print(f"{name}: three refs {three:.2f} mm, edge draws mean {np.mean(edges):.2f} mm "
              f"({' '.join(f'{e:.2f}' for e in edges)})", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()

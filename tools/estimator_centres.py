"""The evaluation curve at its own centre with other phases, and at other centres with its
own phases: which of the two separates two estimators (``drrl-nominal``, closed loop).

    python tools/estimator_centres.py CANDIDATE.pt

Prints ``drrl-nominal``'s mean error (mm; paper-low / paper-high / paper-var, 10 s, channel
seeds 4000-4002) for the shipped estimator and the candidate on five curves of the
evaluation Lissajous's amplitudes and frequencies (docs/benchmark.md): the evaluation curve
itself, two draws of its phases at its centre, and its phases at two centres drawn from the
training Lissajous family's range (numpy seed 77). A diagnostic, not a table.
"""

import math
import sys
from pathlib import Path

import numpy as np

from drrl_core import ik, references
from drrl_core.channel import PAPER_DELAYS
from drrl_core.controllers import learned
from drrl_core.controllers.weights import WEIGHTS_DIR
from drrl_core.estimators.lstm import FastARLSTM
from drrl_core.estimators.lstm_net import load_weights
from drrl_core.evaluate import simulate
from drrl_core.loop import LoopCfg
from drrl_core.references import LISSAJOUS_CENTRE_M
from drrl_core.timing import CONTROL_PERIOD_S

DURATION_S = 10.0
AMPLITUDE_M = np.array([0.2, 0.2, 0.02])
W_RAD_S = np.array([3.0, 4.0, 1.0])
PHASE_RAD = np.array([0.0, math.pi / 2, 0.0])


def curve(centre_m: np.ndarray, phase_rad: np.ndarray) -> references.Reference:
    def path(s):
        s = np.asarray(s, dtype=float)[..., None]
        return centre_m + AMPLITUDE_M * np.sin(W_RAD_S * s + phase_rad)

    return references.Reference("lissajous-variant", path, {"centre_m": centre_m.tolist()})


def variants() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(77)
    c0 = np.asarray(LISSAJOUS_CENTRE_M, float)
    out = {"evaluation": (c0, PHASE_RAD)}
    for i in range(2):
        out[f"its centre, phases {i}"] = (c0, rng.uniform(0, 2 * math.pi, 3))
    for i in range(2):
        c = np.array([rng.uniform(0.33, 0.47), rng.uniform(-0.08, 0.08), rng.uniform(0.35, 0.5)])
        out[f"its phases, centre {i}"] = (c, PHASE_RAD)
    return out


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit("usage: python tools/estimator_centres.py CANDIDATE.pt")
    steps = int(round(DURATION_S / CONTROL_PERIOD_S))
    solver = ik.LeaderIK()
    paths = {k: ik.solve_path(curve(*v), steps + 200, CONTROL_PERIOD_S, solver)
             for k, v in variants().items()}  # fmt: skip
    nets = {"shipped": WEIGHTS_DIR / "estimator.pt", "candidate": Path(sys.argv[1])}
    for name, f in nets.items():
        net = FastARLSTM(*load_weights(f)[:2])
        row = []
        with learned.using_net(net):
            for k, path in paths.items():
                e = [simulate("drrl-nominal", LoopCfg(delay=d), path, steps, 4000 + j)
                     .metrics["mean_m"] * 1000 for j, d in enumerate(PAPER_DELAYS)]  # fmt: skip
                row.append(f"{k} " + "/".join(f"{v:.1f}" for v in e))
        print(name, " | ".join(row), flush=True)


if __name__ == "__main__":
    main()

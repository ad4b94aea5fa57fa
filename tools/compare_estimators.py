"""Compare the shipped estimator with a candidate weights file, closed loop (drrl-nominal).

    python tools/compare_estimators.py runs/estimator-ops/best.pt [--validation-only]

Prints, for each network: the training's closed-loop validation (TrainCfg's validation
references, never an evaluation seed: the mean of the three of the shipped weights'
protocol, then the fast edge reference ``--val-edge`` adds), then drrl-nominal's mean error
(mm; paper-low / paper-high / paper-var, 20 s, one seed) on lissajous (seed 0), slow
figure8 (seed 100), jumps (seed 0) and the dragged-gizmo csv path (not with
``--validation-only``: what a shipping decision may read). A quick look; the tables come
from ``make eval``.
"""

import sys
from pathlib import Path

from drrl_core import evaluate as ev
from drrl_core.channel import parse_delay
from drrl_core.controllers import learned
from drrl_core.controllers.weights import WEIGHTS_DIR
from drrl_core.estimators.lstm import FastARLSTM
from drrl_core.estimators.lstm_net import load_weights
from drrl_core.loop import LoopCfg
from drrl_core.training import estimator as te
from drrl_core.training import estimator_validation as tv

args = [a for a in sys.argv[1:] if a != "--validation-only"]
if len(args) != 1:
    sys.exit("usage: python tools/compare_estimators.py WEIGHTS.pt [--validation-only]")
validation_only = len(args) < len(sys.argv) - 1
cfg = te.TrainCfg(val_edge=True)
paths = tv.validation_paths(cfg, None)
nets = {
    "shipped": FastARLSTM(*load_weights(WEIGHTS_DIR / "estimator.pt")[:2]),
    "candidate": FastARLSTM(*load_weights(Path(args[0]))[:2]),
}
pc = ev.PathCache()
refs = [
    ("lissajous", 0),
    ("figure8", 100),
    ("jumps", 0),
    ("csv:results/references/operator-drag.csv", 0),
]
for name, net in nets.items():
    v = tv.validate(net, paths, cfg)["val_by_ref_m"]
    three = sum(v[k] for k in tv.VALIDATION_REFS) / len(tv.VALIDATION_REFS)
    row = [f"val {three * 1000:.2f} mm (edge {v[tv.EDGE_REF] * 1000:.2f} mm)"]
    with learned.using_net(net):
        for spec, seed in [] if validation_only else refs:
            n = 5000
            path = pc.get(spec, seed, n, 0.004)[0]
            errs = []
            for d in ("paper-low", "paper-high", "paper-var"):
                r = ev.simulate("drrl-nominal", LoopCfg(delay=parse_delay(d)), path, n, seed)
                errs.append(r.metrics["mean_m"] * 1000)
            row.append(f"{spec.split('/')[-1][:14]} " + "/".join(f"{e:.1f}" for e in errs))
    print(name, " | ".join(row), flush=True)

"""Every caller of the Ray backend (``ray=""``: a local instance) on one instance, started
once in a fresh interpreter: the task pool, ``drrl eval`` and the seed sweep give what they
give without Ray. (A fresh interpreter because Ray leaves threads behind, and a process that
forks after them, the local pool of every later test, may lose its children; one start
because each costs about 6 s of the suite's two cores.)"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from drrl_core.evaluate import EvalCfg, run_eval
from tests.test_runs import GRID, _metrics
from tests.test_training_sweep import _check

LEARNED = EvalCfg(controllers=("drrl-nominal",), delays=("paper-var",), seeds=(0,),
                  duration_s=0.6)  # fmt: skip
SWEEP_SEEDS = [5, 6]

ON_RAY = """
import json, sys
from pathlib import Path
import ray
from drrl_core.parallel import Task, run_tasks
from drrl_core.evaluate import run_eval
from drrl_core.training import residual
from drrl_core.training.sweep import train_seeds
from tests.test_ray import GRID, LEARNED, SWEEP_SEEDS, _metrics
from tests.test_training_sweep import _tiny

tmp = Path(sys.argv[1])
ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
try:
    # Builtins: a Ray worker imports a task's function by name, and a test module is not
    # importable there.
    tasks = [o.value for o in run_tasks([Task(str(i), pow, (i, 2)) for i in range(5)], ray="")]
    bad = run_tasks([Task("x", int, ("not a number",))], ray="")[0]
    grid = _metrics(run_eval(GRID, ray=""))
    learned = _metrics(run_eval(LEARNED, ray=""))  # its weights travel with the task
    sweep = train_seeds(residual.TRAINER, _tiny(tmp), SWEEP_SEEDS, tmp / "sweep", ray="")
finally:
    ray.shutdown()
print(json.dumps({"tasks": tasks, "bad": [bad.error, bad.value], "grid": grid,
                  "learned": learned, "sweep": sweep}))
"""


def test_one_local_ray_instance_gives_what_each_caller_gives_without_it(tmp_path):
    pytest.importorskip("ray")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", ON_RAY, str(tmp_path)], capture_output=True,
                          text=True, timeout=600, cwd=root)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["tasks"] == [0, 1, 4, 9, 16]
    assert "invalid literal" in got["bad"][0] and got["bad"][1] is None
    # (through JSON, as the metrics of a results.json are)
    assert got["grid"] == json.loads(json.dumps(_metrics(run_eval(GRID, workers=1))))
    assert got["learned"] == json.loads(json.dumps(_metrics(run_eval(LEARNED, workers=1))))
    _check(got["sweep"], tmp_path / "sweep", SWEEP_SEEDS)  # files written from what tasks sent

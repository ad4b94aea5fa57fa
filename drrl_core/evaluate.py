"""The benchmark of docs/benchmark.md: controllers x delays x seeds on one reference.

``run_eval`` is what ``drrl eval`` calls; ``simulate`` runs one trial and is reused by the
training code and the tests.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

import drrl_core
from drrl_core import ik, parallel, references, runs
from drrl_core.channel import PAPER_DELAYS, DelaySpec, parse_delay
from drrl_core.controllers import (
    AgentContext,
    get_spec,
    make_controller,
    probe_controllers,
    weights,
)
from drrl_core.controllers.weights import WEIGHTS_DIR
from drrl_core.dynamics import ArmDynamics
from drrl_core.faults import recovery_time_s
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, TeleopLoop
from drrl_core.metrics import estimate_rmse_rad, summarise, tracking_metrics
from drrl_core.plants import PlantSpec, parse_plant
from drrl_core.timing import steps_of

EVAL_SEEDS = (0, 1, 2)
PAPER_SETTINGS = tuple(PAPER_DELAYS)
LOOKAHEAD_STEPS = 64
"""Leader path past a trial's end, so that look-ahead oracles have a truth there."""


@dataclass(frozen=True)
class EvalCfg:
    """One ``drrl eval`` invocation: a grid of controllers x delays x seeds on one reference,
    every run in the loop setting ``loop`` with its delay replaced."""

    controllers: tuple[str, ...] = ("pd", "oracle", "oracle-ahead", "extrapolate")
    delays: tuple[DelaySpec | str, ...] = PAPER_SETTINGS
    """State-delay specs, parsed once here."""
    trajectory: str = "lissajous"
    seeds: tuple[int, ...] = EVAL_SEEDS
    duration_s: float = 50.0
    """Trial length: 50 s, 12,500 control steps (docs/benchmark.md)."""
    loop: LoopCfg = field(default_factory=LoopCfg)
    """Receiver, loss, observation and action delays, predictor, gains, faults."""
    plants: tuple[PlantSpec | str, ...] = ("nominal",)
    """Follower plants (:mod:`drrl_core.plants`), parsed once here; the loop's own is
    replaced by each in turn."""

    def __post_init__(self) -> None:
        if not self.controllers:
            raise ValueError("give at least one controller")
        if not self.delays:
            raise ValueError("give at least one delay spec")
        if not self.seeds:
            raise ValueError("give at least one seed")
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= 3600):
            raise ValueError(f"duration must be in (0, 3600] s, got {self.duration_s}")
        object.__setattr__(self, "delays", tuple(parse_delay(d) for d in self.delays))
        if not self.plants:
            raise ValueError("give at least one plant")
        object.__setattr__(self, "plants", tuple(parse_plant(p) for p in self.plants))

    def loop_cfg(self, delay: DelaySpec, plant: PlantSpec | None = None) -> LoopCfg:
        return replace(self.loop, delay=delay, plant=plant or self.plants[0])

    @property
    def num_steps(self) -> int:
        return steps_of(self.duration_s, self.loop.period_s)

    def check(self) -> None:
        """Refuse the grid before any run: an unknown controller, one that cannot be built
        (its weights file named) or a trajectory spec that does not parse."""
        _, failed = probe_controllers(list(self.controllers))  # unknown names raise here
        if failed:
            raise ValueError("cannot build " + "; ".join(f"{n}: {e}" for n, e in failed.items()))
        references.parse_trajectory(self.trajectory, self.seeds[0])

    def to_dict(self) -> dict:
        """The protocol fields of ``results.json`` (docs/benchmark.md)."""
        loop = self.loop.to_dict()
        keep = ("receiver", "follower_predictor", "obs_delay_ms", "action_delay_ms", "loss",
                "natural_freq_rad_s", "faults")  # fmt: skip
        return {
            "controllers": list(self.controllers),
            "delays": [d.text for d in self.delays],
            "trajectory": self.trajectory,
            "seeds": list(self.seeds),
            "duration_s": self.duration_s,
            **{k: loop[k] for k in keep},
            "plants": [p.text for p in self.plants],
        }


@dataclass
class Trace:
    """Per-step signals of one trial, for plots."""

    t_s: np.ndarray
    error_m: np.ndarray
    sent_step: np.ndarray
    age_steps: np.ndarray
    leader_x_m: np.ndarray
    follower_x_m: np.ndarray


@dataclass
class TrialResult:
    metrics: dict
    wall_s: float
    ms_per_step: float
    trace: Trace
    diverged_reason: str = ""
    extra: dict = field(default_factory=dict)


def simulate(
    controller_name: str,
    cfg: LoopCfg,
    path: ik.LeaderPath,
    num_steps: int,
    seed: int,
    dyn: ArmDynamics | None = None,
) -> TrialResult:
    """One trial: ``num_steps`` control steps from rest, stopped early if it diverges."""
    controller = make_controller(controller_name, AgentContext.for_loop(cfg, dyn))
    leader = PathLeader(path)
    loop = TeleopLoop(cfg, controller, leader)
    loop.reset(seed)
    n, dof = num_steps, path.q.shape[1]
    err = np.empty(n)
    lq, fq, tau, est_q, true_q = (np.empty((n, dof)) for _ in range(5))
    lx, fx = np.empty((n, 3)), np.empty((n, 3))
    sent, age = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    track_est = not get_spec(controller_name).privileged
    t0 = time.perf_counter()
    k = 0
    for k in range(n):
        r = loop.step()
        err[k], lq[k], fq[k], tau[k] = r.error_m, r.leader_q, r.follower_q, r.tau_cmd_nm
        lx[k], fx[k] = r.leader_x_m, r.follower_x_m
        sent[k], age[k] = r.sample.sent_step, r.sample.age_steps
        if track_est:
            info = controller.info
            est_q[k] = info.leader.q
            true_q[k] = leader.state(info.target_step)[0]
        if r.diverged:
            break
    steps = k + 1
    wall = time.perf_counter() - t0
    m = tracking_metrics(err[:steps], lq[:steps], fq[:steps], tau[:steps], loop.diverged)
    if track_est:
        m["est_rmse_rad"] = estimate_rmse_rad(est_q[:steps], true_q[:steps])
    m["steps"] = steps
    windows = loop.channel.faults.windows_s()
    if cfg.faults:
        # Recovery counts only for a run that stayed stable through the faults.
        rec = None if loop.diverged else recovery_time_s(err[:steps], cfg.period_s, windows)
        m["recovery_s"] = rec
    trace = Trace(
        np.arange(steps) * cfg.period_s,
        err[:steps],
        sent[:steps],
        age[:steps],
        lx[:steps],
        fx[:steps],
    )
    return TrialResult(m, wall, 1000 * wall / steps, trace, loop.diverged_reason)


class PathCache:
    """Leader IK paths, solved once per (trajectory, seed, length)."""

    def __init__(self):
        self._paths: dict[tuple, tuple[ik.LeaderPath, references.Reference]] = {}
        self._ik = None

    def get(self, spec: str, seed: int, num_steps: int, period_s: float):
        # Only the drawn references depend on the seed.
        key = (spec, seed if spec in references.SEEDED else 0, num_steps)
        if key not in self._paths:
            ref = references.parse_trajectory(spec, seed)
            self._ik = self._ik or ik.LeaderIK()
            # Extra steps so that look-ahead oracles have a truth past the end.
            path = ik.solve_path(ref, num_steps + LOOKAHEAD_STEPS, period_s, self._ik)
            self._paths[key] = (path, ref)
        return self._paths[key]


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def trial(controller: str, loop: LoopCfg, path: ik.LeaderPath, num_steps: int, seed: int,
          weights_files: dict[str, bytes] | None = None):  # fmt: skip
    """One run, as a task: the :class:`TrialResult`. A remote worker gets the weights files'
    bytes with the task and loads them from a temporary folder."""
    if not weights_files:
        return simulate(controller, loop, path, num_steps, seed)
    with tempfile.TemporaryDirectory(prefix="drrl-weights-") as d:
        for name, data in weights_files.items():
            (Path(d) / name).write_bytes(data)
        with weights.use_dir(Path(d)):
            return simulate(controller, loop, path, num_steps, seed)


def weights_hashes() -> dict[str, str]:
    """SHA-256 of every weights file the controllers load, by its shipped name: the package's
    (``drrl_core/weights``), or the file of the ``--weights`` folder that replaces it
    (:func:`drrl_core.controllers.weights.use_set`)."""
    wdir = WEIGHTS_DIR
    names = sorted({p.name for p in wdir.glob("*.pt")} if wdir.is_dir() else set())
    ws = weights.current_set()
    names = sorted(set(names) | (set(ws.files) if ws is not None else set()))
    return {n: file_sha256(weights.shipped(n)) for n in names if weights.shipped(n).is_file()}


@dataclass
class EvalOutput:
    """What :func:`run_eval` produced: ``results.json``'s object, the traces keyed by
    (controller, delay, seed), and how many runs were skipped (already in ``--out``) or
    failed (their worker died twice, or they raised)."""

    results: dict
    traces: dict[tuple, Trace]
    skipped: int = 0
    failed: list[dict] = field(default_factory=list)


def run_eval(
    cfg: EvalCfg,
    on_trial: Callable[[dict], None] | None = None,
    paths: PathCache | None = None,
    workers: int = 1,
    ray: str | None = None,
    out_dir: Path | None = None,
) -> EvalOutput:
    """Run the grid (delay-major, then controller, then seed: the order of ``results.json``)
    on ``workers`` local processes or on Ray (``ray``: an address, or "" for a local
    instance); runs already finished in ``out_dir`` are reused (:mod:`drrl_core.runs`).
    ``on_trial(run)`` is called as each run ends (also for skipped ones)."""
    paths = paths or PathCache()
    period = cfg.loop.period_s
    protocol_refs = {}
    for seed in cfg.seeds:  # solved here, once: forked workers share them, Ray gets a copy
        path, ref = paths.get(cfg.trajectory, seed, cfg.num_steps, period)
        protocol_refs[f"{cfg.trajectory}/seed{seed}"] = {
            **ref.params,
            "leader_peak_speed_rad_s": np.round(path.peak_speed_rad_s(), 4).tolist(),
        }
    cache = runs.RunCache(out_dir, Trace)
    grid = [(p, d, c, s) for p in cfg.plants for d in cfg.delays for c in cfg.controllers
            for s in cfg.seeds]  # fmt: skip
    specs = [runs.RunSpec(c, d, s) for _, d, c, s in grid]
    plant_of = [p for p, _, _, _ in grid]
    done: dict[int, tuple[dict, Trace]] = {}
    tasks, keys = [], {}
    payload = {}  # weights files per controller, only for Ray
    for i, spec in enumerate(specs):
        loop_cfg = cfg.loop_cfg(spec.delay, plant_of[i])
        path = paths.get(cfg.trajectory, spec.seed, cfg.num_steps, period)[0]
        keys[i] = runs.run_key(spec, loop_cfg, path, cfg.trajectory, cfg.num_steps)
        hit = cache.load(keys[i])
        if hit is not None:
            done[i] = hit
            if on_trial:
                on_trial(hit[0])
            continue
        if ray is not None and spec.controller not in payload:
            payload[spec.controller] = weights.file_bytes(list(get_spec(spec.controller).weights))
        extra = (payload[spec.controller],) if ray is not None else ()
        args = (spec.controller, loop_cfg, path, cfg.num_steps, spec.seed, *extra)
        # Keyed by grid position: a grid may repeat a controller, delay or seed.
        tasks.append(parallel.Task(str(i), trial, args))
    skipped = len(done)
    failed: list[dict] = []

    def finished(outcome: parallel.Outcome) -> None:
        i = int(outcome.key)
        spec = specs[i]
        if not outcome.ok:
            failed.append({"controller": spec.controller, "delay": spec.delay.text,
                           "seed": spec.seed, "error": outcome.error,
                           "attempts": outcome.attempts})  # fmt: skip
            return
        res: TrialResult = outcome.value
        run = {
            "controller": spec.controller,
            "delay": spec.delay.text,
            "trajectory": cfg.trajectory,
            "receiver": cfg.loop.receiver,
            "plant": plant_of[i].text,
            "seed": spec.seed,
            "metrics": res.metrics,
            "wall_s": round(res.wall_s, 4),
            "ms_per_step": round(res.ms_per_step, 5),
        }
        if res.diverged_reason:
            run["diverged_reason"] = res.diverged_reason
        cache.save(keys[i], run, res.trace)
        done[i] = (run, res.trace)
        if on_trial:
            on_trial(run)

    parallel.run_tasks(tasks, workers=workers, ray=ray, on_done=finished)
    order = sorted(done)
    run_list = [done[i][0] for i in order]
    # The figures show the first plant's runs.
    traces = {(specs[i].controller, specs[i].delay.text, specs[i].seed): done[i][1]
              for i in order if plant_of[i] is cfg.plants[0]}  # fmt: skip
    lc = cfg.loop_cfg(cfg.delays[0])
    protocol = {
        **cfg.to_dict(),
        "period_s": lc.period_s,
        "physics_dt_s": lc.physics_dt_s,
        "obs_delay_steps": lc.obs_delay_steps,
        "action_delay_steps": lc.action_delay_steps,
        "steps": cfg.num_steps,
        "gains": {"kp": lc.natural_freq_rad_s**2, "kd": 2 * lc.natural_freq_rad_s},
        "references": protocol_refs,
        "ramp_s": references.RAMP_S,
        "weights_sha256": weights_hashes(),
        # --weights DIR: the folder, and for each weights file the file loaded (yours or
        # shipped); None with the shipped weights.
        "weights": None if weights.current_set() is None else weights.current_set().listing(),
        "versions": {
            "drrl": drrl_core.__version__,
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }
    results = {"protocol": protocol, "runs": run_list, "summary": summarise(run_list)}
    if failed:
        results["failed"] = failed
    return EvalOutput(results, traces, skipped, failed)


def results_markdown(results: dict) -> str:
    """The summary table (means over seeds)."""
    rows = results["summary"]
    has_est = any("est_rmse_rad" in r for r in rows)
    has_rec = any("recovery_s" in r for r in rows)
    has_plant = any(r.get("plant", "nominal") != "nominal" for r in rows)
    head = ["controller", "delay", *(["plant"] if has_plant else []), "receiver"]
    head += ["mean_m", "p95_m", "max_m", "std_m", "chatter_nm"]
    head += ["est_rmse_rad"] if has_est else []
    head += ["recovery_s", "recovered_runs"] if has_rec else []
    head += ["mean_m_seed_std", "diverged_runs"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["controller"], r["delay"], *([r["plant"]] if has_plant else []), r["receiver"]]
        for k in ("mean_m", "p95_m", "max_m", "std_m"):
            cells.append(f"{r[k]:.4f}")
        cells.append(f"{r['chatter_nm']:.3f}")
        if has_est:
            cells.append(f"{r['est_rmse_rad']:.4f}" if "est_rmse_rad" in r else "-")
        if has_rec:
            rec = r.get("recovery_s")
            cells.append("-" if rec is None else f"{rec:.2f}")
            cells.append(f"{r.get('recovered_runs', 0)}/{r['runs']}")
        cells.append(f"{r['mean_m_seed_std']:.4f}")
        cells.append(f"{r['diverged_runs']}/{r['runs']}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_results(results: dict, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out_dir / "results.md").write_text(results_markdown(results))

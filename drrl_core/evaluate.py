"""The benchmark of BENCHMARK.md: controllers x delays x seeds on one reference.

``run_eval`` is what ``drrl eval`` calls; ``simulate`` runs one trial and is reused by the
training code and the tests.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

import drrl_core
from drrl_core import ik, references
from drrl_core.channel import parse_delay
from drrl_core.controllers import AgentContext, NominalCfg, get_spec, make_controller
from drrl_core.controllers.registry import probe_controllers
from drrl_core.dynamics import ArmDynamics
from drrl_core.faults import recovery_time_s
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, TeleopLoop
from drrl_core.metrics import estimate_rmse_rad, summarise, tracking_metrics

EVAL_SEEDS = (0, 1, 2)


@dataclass(frozen=True)
class EvalCfg:
    """One ``drrl eval`` invocation."""

    controllers: tuple[str, ...] = ("pd", "oracle", "oracle-ahead", "extrapolate")
    delays: tuple[str, ...] = ("paper-low", "paper-high", "paper-var")
    trajectory: str = "lissajous"
    seeds: tuple[int, ...] = EVAL_SEEDS
    duration_s: float = 50.0
    """Trial length: 50 s, 12,500 control steps (BENCHMARK.md)."""
    receiver: str = "resample"
    follower_predictor: str = "model"
    obs_delay_ms: float = 50.0
    action_delay_ms: float = 50.0
    loss: float = 0.0
    natural_freq_rad_s: float = 30.0
    faults: tuple[str, ...] = ()
    """Network faults (``--fault``, repeatable): outage:T:D, burst:T:D:P, spike:P:MS."""

    def __post_init__(self) -> None:
        if not self.controllers:
            raise ValueError("give at least one controller")
        if not self.delays:
            raise ValueError("give at least one delay spec")
        if not self.seeds:
            raise ValueError("give at least one seed")
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= 3600):
            raise ValueError(f"duration must be in (0, 3600] s, got {self.duration_s}")
        _, failed = probe_controllers(list(self.controllers))  # unknown names raise here
        if failed:
            raise ValueError("cannot build " + "; ".join(f"{n}: {e}" for n, e in failed.items()))
        for d in self.delays:
            parse_delay(d)
        self.loop_cfg(self.delays[0])  # validates the rest

    def loop_cfg(self, delay: str) -> LoopCfg:
        return LoopCfg(
            delay=delay,
            receiver=self.receiver,
            loss=self.loss,
            obs_delay_ms=self.obs_delay_ms,
            action_delay_ms=self.action_delay_ms,
            follower_predictor=self.follower_predictor,
            natural_freq_rad_s=self.natural_freq_rad_s,
            faults=tuple(self.faults),
        )

    @property
    def num_steps(self) -> int:
        return int(round(self.duration_s / LoopCfg().period_s))


def agent_context(cfg: LoopCfg, dyn: ArmDynamics | None = None) -> AgentContext:
    nominal = NominalCfg(
        natural_freq_rad_s=cfg.natural_freq_rad_s,
        obs_delay_steps=cfg.obs_delay_steps,
        action_delay_steps=cfg.action_delay_steps,
        follower_predictor=cfg.follower_predictor == "model",
    )
    return AgentContext(nominal, cfg.period_s, dyn)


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
    controller = make_controller(controller_name, agent_context(cfg, dyn))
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
        # Only figure8 depends on the seed.
        key = (spec, seed if spec.startswith("figure8") else 0, num_steps)
        if key not in self._paths:
            ref = references.parse_trajectory(spec, seed)
            self._ik = self._ik or ik.LeaderIK()
            # Extra steps so that look-ahead oracles have a truth past the end.
            path = ik.solve_path(ref, num_steps + 64, period_s, self._ik)
            self._paths[key] = (path, ref)
        return self._paths[key]


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def weights_hashes() -> dict[str, str]:
    """SHA-256 of every shipped weights file (``drrl_core/weights``)."""
    wdir = Path(drrl_core.__file__).parent / "weights"
    if not wdir.is_dir():
        return {}
    return {p.name: file_sha256(p) for p in sorted(wdir.glob("*.pt"))}


def run_eval(
    cfg: EvalCfg,
    on_trial: Callable[[dict], None] | None = None,
    paths: PathCache | None = None,
) -> tuple[dict, dict[tuple, Trace]]:
    """Run the grid; return ``results.json``'s object and the traces keyed by
    (controller, delay, seed)."""
    paths = paths or PathCache()
    dyn = ArmDynamics()
    period = LoopCfg().period_s
    runs, traces, protocol_refs = [], {}, {}
    for delay in cfg.delays:
        loop_cfg = cfg.loop_cfg(delay)
        for ctrl in cfg.controllers:
            for seed in cfg.seeds:
                path, ref = paths.get(cfg.trajectory, seed, cfg.num_steps, period)
                protocol_refs[f"{cfg.trajectory}/seed{seed}"] = {
                    **ref.params,
                    "leader_peak_speed_rad_s": np.round(path.peak_speed_rad_s(), 4).tolist(),
                }
                res = simulate(ctrl, loop_cfg, path, cfg.num_steps, seed, dyn)
                run = {
                    "controller": ctrl,
                    "delay": delay,
                    "trajectory": cfg.trajectory,
                    "receiver": cfg.receiver,
                    "seed": seed,
                    "metrics": res.metrics,
                    "wall_s": round(res.wall_s, 4),
                    "ms_per_step": round(res.ms_per_step, 5),
                }
                if res.diverged_reason:
                    run["diverged_reason"] = res.diverged_reason
                runs.append(run)
                traces[(ctrl, delay, seed)] = res.trace
                if on_trial:
                    on_trial(run)
    lc = cfg.loop_cfg(cfg.delays[0])
    protocol = {
        **{k: v for k, v in asdict(cfg).items()},
        "period_s": lc.period_s,
        "physics_dt_s": lc.physics_dt_s,
        "obs_delay_steps": lc.obs_delay_steps,
        "action_delay_steps": lc.action_delay_steps,
        "steps": cfg.num_steps,
        "gains": {"kp": lc.natural_freq_rad_s**2, "kd": 2 * lc.natural_freq_rad_s},
        "references": protocol_refs,
        "ramp_s": references.RAMP_S,
        "weights_sha256": weights_hashes(),
        "versions": {
            "drrl": drrl_core.__version__,
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }
    return {"protocol": protocol, "runs": runs, "summary": summarise(runs)}, traces


def results_markdown(results: dict) -> str:
    """The summary table (means over seeds)."""
    rows = results["summary"]
    has_est = any("est_rmse_rad" in r for r in rows)
    has_rec = any("recovery_s" in r for r in rows)
    head = ["controller", "delay", "receiver", "mean_m", "p95_m", "max_m", "std_m", "chatter_nm"]
    head += ["est_rmse_rad"] if has_est else []
    head += ["recovery_s", "recovered_runs"] if has_rec else []
    head += ["mean_m_seed_std", "diverged_runs"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["controller"], r["delay"], r["receiver"]]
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

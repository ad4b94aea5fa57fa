"""Training of the LSTM estimator (DR-RL Appendix A, first stage), scaled to a CPU.

Data. The leader simulator (IK of :mod:`drrl_core.ik`) solves a bank of references once and
caches it (:mod:`drrl_core.training.banks`): the paper's randomized figure-8s, randomized
Lissajous-type curves whose speeds cover the evaluation ``lissajous`` and beyond, and what
operators do (circles, minimum-jerk reaches with pauses, splines; near rest to 1 m/s). Delay
realisations over it are drawn afresh into a replay buffer
(:mod:`drrl_core.training.estimator_data`).

Loss and schedule. MSE between the autoregressive rollout and the truth, in normalised
units, part over the whole horizon and part (``read_weight``) over the steps deployment reads
(the ticks until the next newer sample, plus the lead: the horizons the deployed delays
draw); scheduled sampling from full teacher forcing, the ground-truth probability
decaying geometrically per update (Appendix A); Adam, cosine learning rate. The checkpoint
kept is the best on a closed-loop validation: ``drrl-nominal`` with the current network in
the simulated loop (:func:`drrl_core.evaluate.simulate`) on references and seeds that the
evaluation never uses.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from drrl_core.controllers.nominal import NominalCfg
from drrl_core.controllers.weights import ESTIMATOR_FILE
from drrl_core.estimators.lstm import FastARLSTM
from drrl_core.estimators.lstm_net import (
    LSTMNetCfg,
    Normaliser,
    WeightsError,
    build_torch_net,
    load_weights,
    save_weights,
)
from drrl_core.timing import CONTROL_PERIOD_S, steps_of
from drrl_core.training import run
from drrl_core.training.banks import FAMILIES, BankCfg, PathBank
from drrl_core.training.estimator_data import StreamBuffer, normaliser_from_bank
from drrl_core.training.estimator_validation import (
    validate,
    validation_paths,
    validation_protocol,
    validation_refs,
)
from drrl_core.training.sweep import Trainer

BANK_FIELDS = tuple(f"bank_{k}" for k in FAMILIES)
"""TrainCfg's count per bank family (``bank_<family>``)."""


@dataclass(frozen=True)
class TrainCfg:
    """One ``drrl train-estimator`` run."""

    net: LSTMNetCfg = field(default_factory=LSTMNetCfg)
    """Network shape."""
    rollout_steps: int = 80
    """Autoregressive horizon trained (paper: 245); covers the estimator's cap of 73."""
    read_weight: float = 0.0
    """Share of the loss on the rollout steps the deployed estimator reads from each anchor
    (the rest is spread over the whole horizon, which keeps the early steps the later ones
    roll out from); 0, the default, is the paper's uniform loss. 0.5 over two seeds
    (``--read-weight``) validated 2.5 % better and read 22-37 % worse on the main table
    (docs/changelog.md), so the shipped weights keep the uniform loss."""
    lead_steps: int = NominalCfg().action_delay_steps
    """Lead of the deployed estimate past now (control periods): the torque's action delay."""
    batch: int = 64
    """Items per update (paper: 256)."""
    lr: float = 1e-3
    """Adam learning rate at the start (paper: 5e-4); cosine-decayed to 5 % of it."""
    updates: int = 16_500
    """Planned updates (paper: 500,000); sets the cosine schedule. The shipped weights are
    this preset's best validation checkpoint (update 15,000)."""
    teacher_decay: float = 0.9997
    """Per-update factor of the teacher-forcing probability (paper: 0.99995)."""
    max_wall_min: float = 55.0
    """Stop (and keep the best checkpoint) after this much wall time."""
    bank_figure8: int = 24
    """Figure-8 references in the IK bank (the paper's training distribution)."""
    bank_lissajous: int = 48
    """Randomized Lissajous-type references in the IK bank."""
    bank_circle: int = 12
    """Tilted circles, near rest to 0.9 m/s (what operators do; the estimator issue)."""
    bank_reaches: int = 24
    """Minimum-jerk reaches between workspace points with pauses (slow drifts and stops)."""
    bank_spline: int = 12
    """Random smooth splines through workspace points."""
    bank_drag: int = 0
    """A hand dragging the gizmo (``--bank-drag``; :mod:`drrl_core.hand`). The shipped
    weights were trained without it."""
    bank_duration_s: float = 30.0
    """Length of each bank path."""
    streams: int = 96
    """Delay realisations held in the replay buffer."""
    refresh_every: int = 20
    """Updates between replacing the oldest stream with a new realisation."""
    val_every: int = 3000
    """Updates between closed-loop validations (and checkpoints)."""
    val_duration_s: float = 8.0
    """Length of each validation trial."""
    grad_clip: float = 1.0
    """Gradient-norm clip."""
    seed: int = 7
    """Seed of the bank, the streams, the batches and the initial weights."""
    device: str = "auto"
    """Where torch trains (``--device``: auto, cpu, cuda); validation runs on the CPU."""
    val_edge: bool = False
    """Validate on :data:`~drrl_core.training.estimator_validation.EDGE_REF` too (``--val-edge``),
    and keep the best checkpoint by the mean over all four references. The three alone never
    reach the evaluation curve's speed: they ranked the read-loss network 2.5 % better, the main
    table 22-37 % worse; the edge reference ranks those two as the table does, but a seed level
    with the shipped weights on all four read 51-56 % worse on the evaluation curve
    (docs/changelog.md): a help, not yet a predictor. Off by default: the shipped weights were
    chosen without it, and their command still reproduces them."""
    val_edge_draws: int = 1
    """Edge references drawn with ``val_edge`` (``--val-edge-draws``; numpy seeds 300 to
    300 + N - 1). One draw ranked a seed 2 % ahead that read 51-56 % worse on the evaluation
    curve; six ranked it, and the read-loss network, 12-14 % behind, the table's way
    (``tools/estimator_fast_draws.py``; docs/changelog.md)."""
    init: str | None = None
    """Fine-tune from this weights file (``--init``): its network (shape and normaliser,
    which then replaces the bank's) is the starting point; None: fresh weights from ``seed``.
    Its own command and budget are recorded in its .json; the run's adds to them."""

    def __post_init__(self) -> None:
        ints = ("rollout_steps", "batch", "updates", "streams", "refresh_every")
        for k in ints + ("val_every",) + BANK_FIELDS:
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= (0 if k.startswith("bank") else 1)):
                raise ValueError(f"TrainCfg.{k} must be a positive integer, got {v!r}")
        if sum(getattr(self, k) for k in BANK_FIELDS) < 1:
            raise ValueError("TrainCfg needs at least one bank reference")
        for k in ("lr", "max_wall_min", "bank_duration_s", "val_duration_s", "grad_clip"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"TrainCfg.{k} must be > 0, got {v}")
        if self.device not in run.DEVICES:
            raise ValueError(f"TrainCfg.device must be one of {run.DEVICES}: {self.device!r}")
        if not (math.isfinite(self.read_weight) and 0.0 <= self.read_weight <= 1.0):
            raise ValueError(f"TrainCfg.read_weight must be in [0, 1], got {self.read_weight}")
        if not (isinstance(self.lead_steps, int) and self.lead_steps >= 0):
            raise ValueError(
                f"TrainCfg.lead_steps must be an integer >= 0, got {self.lead_steps!r}"
            )
        if not (isinstance(self.val_edge_draws, int) and self.val_edge_draws >= 1):
            raise ValueError(
                f"TrainCfg.val_edge_draws must be an integer >= 1, got {self.val_edge_draws!r}"
            )
        if self.init is not None and not isinstance(self.init, str):
            raise ValueError(f"TrainCfg.init must be a weights file path, got {self.init!r}")
        if not (0 < self.teacher_decay <= 1):
            raise ValueError(f"TrainCfg.teacher_decay must be in (0, 1], got {self.teacher_decay}")
        min_steps = self.net.window_steps + self.net.window_jitter_steps + self.rollout_steps + 80
        if self.bank_duration_s / CONTROL_PERIOD_S < min_steps:
            raise ValueError(f"bank_duration_s too short for window + rollout ({min_steps} steps)")
        if self.net.period_s != CONTROL_PERIOD_S:
            raise ValueError(f"the network must run at the control period {CONTROL_PERIOD_S} s")

    @property
    def bank(self) -> BankCfg:
        """The IK bank: drawn from the run's seed."""
        counts = {k.removeprefix("bank_"): getattr(self, k) for k in BANK_FIELDS}
        return BankCfg(self.seed, **counts, cache_dir=None)

    @property
    def bank_steps(self) -> int:
        return steps_of(self.bank_duration_s)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainCfg:
        d = dict(d)
        net = dict(d["net"])
        if "window_steps" in d:  # configs written before the window moved into the net
            net["window_steps"] = d.pop("window_steps")
        d["net"] = LSTMNetCfg(**net)
        for k in BANK_FIELDS[2:]:  # configs written before the operator families: none
            d.setdefault(k, 0)
        d.setdefault("read_weight", 0.0)  # configs written before the read loss: uniform
        d.setdefault("val_edge_draws", 1)  # configs written before several draws: one
        d.setdefault("init", None)  # configs written before fine-tuning: fresh weights
        return cls(**d)


PRESETS = {
    # ``cpu``: hidden 96 x 1 layer, head 96, windows of 64-67 ticks, rollout 80 (a uniform
    # loss), batch 64, lr 1e-3, 16,500 updates, teacher decay 0.9997 (teacher probability
    # 0.01 at update 15,000). About 100 ms an update on an idle core here, 130 ms with two
    # seeds side by side on this 2-core machine, more on a shared one. The size is what real
    # time allows with a re-anchor at every newer sample (``drrl bench``: 0.13 ms median for
    # the estimator) and what a CPU trains in an hour; the paper's 256 x 3 costs about 2 ms a
    # step.
    "cpu": TrainCfg(),
    # ``paper``: Table 1 (256 x 3, window 150, rollout 245, batch 256, lr 5e-4, 500k updates,
    # decay 0.99995; days on a CPU).
    "paper": TrainCfg(
        net=LSTMNetCfg(hidden=256, layers=3, head_hidden=256, window_steps=150),
        rollout_steps=245,
        batch=256,
        lr=5e-4,
        updates=500_000,
        teacher_decay=0.99995,
        max_wall_min=1e6,
        val_every=10_000,
    ),
}


def solve_bank(cfg: TrainCfg, cache_dir: Path | None, progress=None) -> dict:
    """IK paths of the bank as float32 arrays: {"q": (P, T, 7), "qd": (P, T, 7), "kind": [...]}."""
    bank = PathBank(replace(cfg.bank, cache_dir=None if cache_dir is None else str(cache_dir)),
                    cfg.bank_steps, progress)  # fmt: skip
    return {"q": bank.stacked("q"), "qd": bank.stacked("qd"), "kind": list(bank.kinds)}


# ---------------------------------------------------------------------------------------
# Training


def _lr(cfg: TrainCfg, update: int) -> float:
    u = min(update / cfg.updates, 1.0)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * u)))


def train(cfg: TrainCfg, out: Path, resume: bool = False, cache_dir: Path | None = None,
          log=lambda msg: None, bar=None) -> dict:  # fmt: skip
    """Train, writing ``out/{last.pt, best.pt + best.json, config.json, log.csv}``; returns
    the summary (also written to ``out/summary.json``). ``log`` gets one line per validation."""
    import torch

    torch.set_num_threads(1)
    rd = run.RunDir(out, resume, checkpoint="last.pt")
    cache_dir = cache_dir or rd.path.parent / "cache"
    ckpt_file = rd / "last.pt"
    if resume:
        # The run's config is kept; only the budget may be extended on resume.
        saved = TrainCfg.from_dict(rd.read_json("config.json"))
        budget = {"updates": cfg.updates, "max_wall_min": cfg.max_wall_min}
        cfg = TrainCfg.from_dict({**saved.to_dict(), **budget})
    rd.write_json("config.json", cfg.to_dict())

    init_sd, init_norm = _initial_weights(cfg)  # first: a bad --init fails before the bank
    bank = solve_bank(
        cfg, cache_dir, progress=lambda i, n: log(f"IK bank {i}/{n}") if i % 12 == 0 else None
    )
    norm = init_norm or normaliser_from_bank(bank, cfg.net.kalman_inputs)
    torch.manual_seed(cfg.seed)
    device = run.pick_device(cfg.device)
    net = build_torch_net(cfg.net, norm).to(device)
    if init_sd is not None:
        net.load_state_dict(init_sd)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    rng = np.random.default_rng([cfg.seed, 0x7A1])
    update, prior_s, validated = 0, 0.0, -1
    best = run.Best(higher=False)
    if resume:
        ck = torch.load(ckpt_file, map_location=device, weights_only=False)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        update, prior_s = ck["update"], ck["wall_s"]
        if ck.get("val_protocol") == validation_protocol(cfg):  # else scored by another one
            best.offer(ck["best"], **ck.get("best_info", {}))
        rng = np.random.default_rng([cfg.seed, 0x7A1, update])
        torch.manual_seed(cfg.seed + update)
    buf = StreamBuffer(bank, norm, cfg, rng)
    vpaths = validation_paths(cfg, cache_dir)
    logf = rd.log("log.csv", ["update", "loss", "teacher_prob", "lr", "alpha", "wall_s",
                              "val_mean_m", "val_est_rmse_rad"])  # fmt: skip
    clock = run.WallClock(prior_s, cfg.max_wall_min * 60)

    def checkpoint() -> None:
        tmp = ckpt_file.with_suffix(".tmp")
        torch.save({"model": net.state_dict(), "opt": opt.state_dict(), "update": update,
                    "best": best.value, "best_info": best.info, "wall_s": clock.elapsed_s,
                    "val_protocol": validation_protocol(cfg)}, tmp)  # fmt: skip
        tmp.replace(ckpt_file)

    def run_validation() -> None:
        nonlocal validated
        validated = update
        net.eval()
        cpu_state = {k: t.detach().cpu() for k, t in net.state_dict().items()}
        v = validate(FastARLSTM(cpu_state, cfg.net), vpaths, cfg)
        net.train()
        wall = clock.elapsed_s
        logf.row([update, "", "", "", "", round(wall, 1), v["val_mean_m"],
                  v["val_est_rmse_rad"]])  # fmt: skip
        refs = ", ".join(f"{k.split('/')[0]} {e * 1000:.2f}" for k, e in v["val_by_ref_m"].items())
        log(f"update {update}: validation mean {v['val_mean_m']:.4f} m ({refs} mm), "
            f"est RMSE {v['val_est_rmse_rad']:.4f} rad")  # fmt: skip
        if best.offer(v["val_mean_m"], update=update, **v):
            save_weights(net, norm, cfg.net, rd / "best.pt", _meta(cfg, best.info, update, wall))

    loss_acc, n_acc = 0.0, 0
    stop_reason = "budget"
    while update < cfg.updates:
        if clock.expired:
            stop_reason = "wall time"
            break
        for g in opt.param_groups:
            g["lr"] = _lr(cfg, update)
        p_tf = cfg.teacher_decay**update
        # Window lengths jitter as the run-time staggered encoders' do.
        w_len = cfg.net.window_steps + int(rng.integers(cfg.net.window_jitter_steps))
        win, om, tgt, read = (torch.from_numpy(a).to(device) for a in buf.sample(cfg.batch, w_len))
        pred = net(win, om, tgt, p_tf)
        per_step = torch.mean((pred - tgt) ** 2, dim=-1)  # (B, H)
        wr = cfg.read_weight
        step_w = (1 - wr) / per_step.shape[1] + wr * read / read.sum(1, keepdim=True).clamp(min=1)
        loss = torch.mean(torch.sum(step_w * per_step, dim=1))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
        opt.step()
        update += 1
        loss_acc += float(loss.detach())
        n_acc += 1
        if bar is not None:
            bar.update()
        if update % cfg.refresh_every == 0:
            buf.refresh()
        if update % 50 == 0:
            logf.row([update, loss_acc / n_acc, round(p_tf, 5), _lr(cfg, update),
                      net.alpha.item(), round(clock.elapsed_s, 1), "", ""])  # fmt: skip
            if bar is not None:
                bar.set_postfix_str(f"loss {loss_acc / n_acc:.2e} tf {p_tf:.2f}")
            loss_acc, n_acc = 0.0, 0
        if update % cfg.val_every == 0:
            run_validation()
            checkpoint()
    if validated != update:
        run_validation()
    checkpoint()
    logf.close()
    wall = round(clock.elapsed_s, 1)
    summary = {"updates": update, "stop_reason": stop_reason, "wall_s": wall,
               "best": best.info, "seed": cfg.seed}  # fmt: skip
    rd.write_json("summary.json", summary)
    return summary


def _initial_weights(cfg: TrainCfg) -> tuple[dict | None, Normaliser | None]:
    """(state dict, normaliser) to start from: ``cfg.init``'s, or (None, None). The
    init's network must have ``cfg.net``'s shape (a ``ValueError`` names what differs)."""
    if cfg.init is None:
        return None, None
    try:
        sd, net_cfg, meta = load_weights(Path(cfg.init))
    except WeightsError as e:
        raise ValueError(f"--init: {e}") from None
    if net_cfg != cfg.net:
        diff = {k: (v, getattr(cfg.net, k)) for k, v in asdict(net_cfg).items()
                if getattr(cfg.net, k) != v}  # fmt: skip
        raise ValueError(f"--init: {cfg.init} is a different network (its, this run's): {diff}")
    return sd, Normaliser(**meta["normaliser"])


def _meta(cfg: TrainCfg, best_info: dict, update: int, wall_s: float) -> dict:
    return {
        "training": {
            "config": cfg.to_dict(),
            "seed": cfg.seed,
            "updates_done": update,
            "wall_s": round(wall_s, 1),
            "validation": best_info,
            "validation_refs": list(validation_refs(cfg)),
        }
    }


def train_seed(cfg: TrainCfg, seed: int, out: Path) -> dict:
    """One seed of a sweep (:mod:`drrl_core.training.sweep`)."""
    return train(replace(cfg, seed=seed), out)


TRAINER = Trainer("estimator", train_seed, lambda s: s["best"]["val_mean_m"],
                  higher_is_better=False)  # fmt: skip


def ship(run_dir: Path, dest: Path = ESTIMATOR_FILE) -> Path:
    """Copy ``run_dir/best.pt`` (+ .json, with the run's summary and the sweep's scores when
    it was one seed of a sweep) into the package; a file that does not load is refused."""
    attach = {"run_summary": "summary.json", "sweep": "sweep.json"}
    return run.ship(run_dir, {"best.pt": dest}, attach, check=load_weights)[0]

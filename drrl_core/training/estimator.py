"""Training of the LSTM estimator (DR-RL Appendix A, first stage), scaled to a CPU.

Data. The leader simulator (IK of :mod:`drrl_core.ik`) solves a bank of references once and
caches it (``runs/``): the paper's randomized figure-8s (:func:`references.figure8`) and
randomized Lissajous-type curves (:func:`references.random_lissajous`) whose speeds cover the
evaluation ``lissajous`` and beyond. IK costs about 0.2 ms a step, so the bank is solved
once; the delay realisations are cheap and drawn afresh: each stream pairs a bank path with
one of the paper's three delay settings under one of the two receivers and a new channel
seed, run through the project's own :class:`~drrl_core.channel.StateChannel`.

Replay buffer. A circular buffer of such streams; one stream is replaced every
``refresh_every`` updates (the paper's on-the-fly collection at constant memory). An item is
an anchor event (a tick at which a newer sample arrived): the window of ``window_steps``
stream inputs ending there and the true leader states of the ``rollout_steps`` steps after
the anchor's send time, the autoregressive targets.

Loss and schedule. MSE between the autoregressive rollout and the truth over the horizon, in
normalised units; scheduled sampling from full teacher forcing, the ground-truth probability
decaying geometrically per update (Appendix A); Adam, cosine learning rate. The checkpoint
kept is the best on a closed-loop validation: ``drrl-nominal`` with the current network in
the simulated loop (:func:`drrl_core.evaluate.simulate`) on references and seeds that the
evaluation never uses.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from drrl_core import ik, references
from drrl_core.channel import PAPER_DELAYS, RECEIVERS, ChannelCfg, StateChannel
from drrl_core.estimators.lstm import (
    INPUT_DIM,
    STATE_DIM,
    FastARLSTM,
    LSTMNetCfg,
    Normaliser,
    build_torch_net,
    save_weights,
)

PERIOD_S = 0.004
VALIDATION_SEEDS = (100, 101)  # never the evaluation seeds 0, 1, 2
VALIDATION_PROTOCOL = 2  # bumped when the validation's meaning changes (resume resets best)


@dataclass(frozen=True)
class TrainCfg:
    """One ``drrl train-estimator`` run."""

    net: LSTMNetCfg = field(default_factory=LSTMNetCfg)
    """Network shape."""
    rollout_steps: int = 80
    """Autoregressive horizon trained (paper: 245); covers the estimator's cap of 73."""
    batch: int = 64
    """Items per update (paper: 256)."""
    lr: float = 1e-3
    """Adam learning rate at the start (paper: 5e-4); cosine-decayed to 5 % of it."""
    updates: int = 16_500
    """Planned updates (paper: 500,000); sets the cosine schedule. The shipped weights are
    this preset's best validation checkpoint (update 12,000)."""
    teacher_decay: float = 0.9997
    """Per-update factor of the teacher-forcing probability (paper: 0.99995)."""
    max_wall_min: float = 55.0
    """Stop (and keep the best checkpoint) after this much wall time."""
    bank_figure8: int = 24
    """Figure-8 references in the IK bank (the paper's training distribution)."""
    bank_lissajous: int = 48
    """Randomized Lissajous-type references in the IK bank."""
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

    def __post_init__(self) -> None:
        ints = ("rollout_steps", "batch", "updates", "streams", "refresh_every")
        for k in ints + ("val_every", "bank_figure8", "bank_lissajous"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= (0 if k.startswith("bank") else 1)):
                raise ValueError(f"TrainCfg.{k} must be a positive integer, got {v!r}")
        if self.bank_figure8 + self.bank_lissajous < 1:
            raise ValueError("TrainCfg needs at least one bank reference")
        for k in ("lr", "max_wall_min", "bank_duration_s", "val_duration_s", "grad_clip"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"TrainCfg.{k} must be > 0, got {v}")
        if not (0 < self.teacher_decay <= 1):
            raise ValueError(f"TrainCfg.teacher_decay must be in (0, 1], got {self.teacher_decay}")
        min_steps = self.net.window_steps + self.net.window_jitter_steps + self.rollout_steps + 80
        if self.bank_duration_s / PERIOD_S < min_steps:
            raise ValueError(f"bank_duration_s too short for window + rollout ({min_steps} steps)")
        if self.net.period_s != PERIOD_S:
            raise ValueError(f"the network must run at the control period {PERIOD_S} s")

    @classmethod
    def preset(cls, name: str, **overrides) -> TrainCfg:
        """``cpu`` (default) or ``paper``.

        ``cpu``: hidden 96 x 1 layer, head 96, windows of 64-67 ticks, rollout 80, batch 64,
        lr 1e-3, 16,500 updates, teacher decay 0.9997 (teacher probability 0.01 at update
        15,000). Measured here on one thread: about 70 ms an update on an idle core, several
        times that on a shared machine; the 55-minute wall guard ends it in time. The size is
        what real time allows with a re-anchor at every newer sample (``drrl bench``: 0.13 ms
        median for the estimator) and what a CPU can train in an hour; the paper's 256 x 3
        costs about 2 ms a step (DESIGN.md).

        ``paper``
        (Table 1: 256 x 3, window 150, rollout 245, batch 256, lr 5e-4, 500k updates,
        decay 0.99995; days on a CPU)."""
        if name == "paper":
            base = dict(
                net=LSTMNetCfg(hidden=256, layers=3, head_hidden=256, window_steps=150),
                rollout_steps=245,
                batch=256,
                lr=5e-4,
                updates=500_000,
                teacher_decay=0.99995,
                max_wall_min=1e6,
                val_every=10_000,
            )
        elif name == "cpu":
            base = {}
        else:
            raise ValueError(f"unknown preset {name!r}: use cpu or paper")
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainCfg:
        d = dict(d)
        net = dict(d["net"])
        if "window_steps" in d:  # configs written before the window moved into the net
            net["window_steps"] = d.pop("window_steps")
        d["net"] = LSTMNetCfg(**net)
        return cls(**d)


# The Lissajous-type family of the bank, shared with the policies' training banks.
random_lissajous = references.random_lissajous


# ---------------------------------------------------------------------------------------
# The IK bank


def _solve(ref: references.Reference, steps: int, solver: ik.LeaderIK) -> ik.LeaderPath | None:
    try:
        return ik.solve_path(ref, steps, PERIOD_S, solver)
    except references.ReferenceError:
        return None


def build_bank(cfg: TrainCfg, cache_dir: Path | None, progress=None) -> dict:
    """IK paths of the bank: {"q": (P, T, 7), "qd": (P, T, 7), "kind": [...]}, cached."""
    steps = int(round(cfg.bank_duration_s / PERIOD_S))
    key = f"bank_s{cfg.seed}_f{cfg.bank_figure8}_l{cfg.bank_lissajous}_T{steps}.npz"
    if cache_dir is not None and (cache_dir / key).is_file():
        z = np.load(cache_dir / key)
        return {"q": z["q"], "qd": z["qd"], "kind": list(z["kind"])}
    rng = np.random.default_rng([cfg.seed, 0xBA4C])
    solver = ik.LeaderIK()
    qs, qds, kinds = [], [], []
    plan = ["figure8"] * cfg.bank_figure8 + ["lissajous"] * cfg.bank_lissajous
    for kind in plan:
        while True:
            ref = references.figure8(rng) if kind == "figure8" else random_lissajous(rng)
            p = _solve(ref, steps, solver)
            if p is not None:
                break
        qs.append(p.q.astype(np.float32))
        qds.append(p.qd.astype(np.float32))
        kinds.append(kind)
        if progress:
            progress(len(qs), len(plan))
    bank = {"q": np.stack(qs), "qd": np.stack(qds), "kind": kinds}
    if cache_dir is not None:
        cache_dir.mkdir(parents=True, exist_ok=True)
        np.savez(cache_dir / key, q=bank["q"], qd=bank["qd"], kind=np.array(kinds))
    return bank


def normaliser_from_bank(bank: dict) -> Normaliser:
    s = np.concatenate([bank["q"], bank["qd"]], axis=-1).astype(np.float64)
    d = np.diff(s, axis=1).reshape(-1, STATE_DIM)
    s = s.reshape(-1, STATE_DIM)
    return Normaliser(s.mean(0), s.std(0) + 1e-6, d.std(0) + 1e-9)


def anchor_stream(q: np.ndarray, qd: np.ndarray, delay: str, receiver: str, seed: int):
    """Send step of the newest sample received by each tick (the estimator's anchor)."""
    ch = StateChannel(ChannelCfg(delay, receiver, 0.0, PERIOD_S), dim=q.shape[1])
    ch.reset(q[0], seed)
    newest = np.empty(len(q), dtype=np.int64)
    best = -1
    for k in range(len(q)):
        best = max(best, ch.step(q[k], qd[k]).sent_step)
        newest[k] = best
    return newest


class StreamBuffer:
    """Circular replay buffer of delay realisations over the bank (see the module doc)."""

    def __init__(self, bank: dict, norm: Normaliser, cfg: TrainCfg, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.q, self.qd = bank["q"], bank["qd"]
        s = np.concatenate([self.q, self.qd], axis=-1).astype(np.float64)
        self.s = ((s - norm.state_mean) / norm.state_std).astype(np.float32)  # (P, T, 14)
        self.T = self.s.shape[1]
        self.w = cfg.net.omega_per_step
        self.items: list[tuple[int, np.ndarray, np.ndarray]] = []
        self._next = 0
        self._count = 0
        for _ in range(cfg.streams):
            self.refresh()

    def refresh(self) -> None:
        """Replace the oldest stream (or add one) with a fresh realisation."""
        p = int(self.rng.integers(len(self.s)))
        delay = list(PAPER_DELAYS)[int(self.rng.integers(len(PAPER_DELAYS)))]
        receiver = RECEIVERS[int(self.rng.integers(len(RECEIVERS)))]
        seed = 10_000 + self.cfg.seed * 1_000_003 + self._count  # never an evaluation seed
        self._count += 1
        newest = anchor_stream(self.q[p], self.qd[p], delay, receiver, seed)
        k = np.arange(self.T)
        lo = self.cfg.net.window_steps + self.cfg.net.window_jitter_steps - 2
        hi = self.T - self.cfg.rollout_steps - 1
        event = np.nonzero((np.diff(newest, prepend=-2) > 0) & (k >= lo) & (k < hi))[0]
        item = (p, newest, event)
        if len(self.items) < self.cfg.streams:
            self.items.append(item)
        else:
            self.items[self._next] = item
            self._next = (self._next + 1) % self.cfg.streams

    def sample(self, batch: int, window_steps: int):
        """(window (B, W, 15), omega_roll (B, H), target (B, H, 14)) as float32 arrays."""
        W, H = window_steps, self.cfg.rollout_steps
        idx = self.rng.integers(len(self.items), size=batch)
        win = np.empty((batch, W, INPUT_DIM), np.float32)
        omega = np.empty((batch, H), np.float32)
        tgt = np.empty((batch, H, STATE_DIM), np.float32)
        for b, i in enumerate(idx):
            p, newest, event = self.items[i]
            k = int(event[self.rng.integers(len(event))])
            ticks = np.arange(k - W + 1, k + 1)
            j = newest[ticks]
            win[b, :, :STATE_DIM] = self.s[p, np.maximum(j, 0)]
            win[b, :, STATE_DIM] = (ticks - j) * self.w
            a = int(newest[k])
            age = k - a
            omega[b] = (age - 1 - np.arange(H)) * self.w
            tgt[b] = self.s[p, a + 1 : a + 1 + H]
        return win, omega, tgt


# ---------------------------------------------------------------------------------------
# Validation and training


def validation_paths(cfg: TrainCfg, cache_dir: Path | None) -> list[tuple[str, ik.LeaderPath]]:
    """A figure-8 and a randomized Lissajous curve from seeds the evaluation never uses."""
    steps = int(round(cfg.val_duration_s / PERIOD_S)) + 64
    key = f"val_T{steps}.npz"
    names = [f"figure8/seed{VALIDATION_SEEDS[0]}", f"random-lissajous/seed{VALIDATION_SEEDS[1]}"]
    if cache_dir is not None and (cache_dir / key).is_file():
        z = np.load(cache_dir / key, allow_pickle=False)
        return [(n, _path_from(z, i)) for i, n in enumerate(names)]
    solver = ik.LeaderIK()
    refs = [
        references.parse_trajectory("figure8", VALIDATION_SEEDS[0]),
        random_lissajous(np.random.default_rng([VALIDATION_SEEDS[1], 0x11])),
    ]
    paths = [ik.solve_path(r, steps, PERIOD_S, solver) for r in refs]
    if cache_dir is not None:
        cache_dir.mkdir(parents=True, exist_ok=True)
        arrays = {}
        for i, p in enumerate(paths):
            for f in ("q", "qd", "qdd", "x_m", "x_ref_m"):
                arrays[f"{f}{i}"] = getattr(p, f)
        np.savez(cache_dir / key, **arrays)
    return list(zip(names, paths, strict=True))


def _path_from(z, i: int) -> ik.LeaderPath:
    return ik.LeaderPath(PERIOD_S, *(z[f"{f}{i}"] for f in ("q", "qd", "qdd", "x_m", "x_ref_m")))


def validate(fast: FastARLSTM, paths, cfg: TrainCfg, dyn=None) -> dict:
    """Closed-loop validation: ``drrl-nominal`` with ``fast`` in the simulated loop, the three
    paper delays under ``resample``; returns the mean tracking error and estimate RMSE."""
    from drrl_core.controllers import learned
    from drrl_core.evaluate import simulate
    from drrl_core.loop import LoopCfg

    steps = int(round(cfg.val_duration_s / PERIOD_S))
    errs, est = [], []
    with learned.using_net(fast):
        for n, (_, path) in enumerate(paths):
            for d, delay in enumerate(PAPER_DELAYS):
                res = simulate(
                    "drrl-nominal", LoopCfg(delay=delay), path, steps, 1000 + 10 * n + d, dyn
                )
                m = res.metrics
                errs.append(m["mean_m"] if not m["diverged"] else 1.0)
                est.append(m["est_rmse_rad"])
    return {"val_mean_m": float(np.mean(errs)), "val_est_rmse_rad": float(np.mean(est))}


def _lr(cfg: TrainCfg, update: int) -> float:
    u = min(update / cfg.updates, 1.0)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * u)))


def train(cfg: TrainCfg, out: Path, resume: bool = False, cache_dir: Path | None = None,
          log=print, bar=None) -> dict:  # fmt: skip
    """Train, writing ``out/{last.pt, best.pt + best.json, config.json, log.csv}``; returns
    the summary (also written to ``out/summary.json``)."""
    import torch

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache_dir = cache_dir or out.parent / "cache"
    t_start = time.perf_counter()
    cfg_file = out / "config.json"
    ckpt_file = out / "last.pt"
    if resume:
        if not ckpt_file.is_file():
            raise FileNotFoundError(f"--resume: no checkpoint {ckpt_file}")
        # The run's config is kept; only the budget may be extended on resume.
        saved = TrainCfg.from_dict(json.loads(cfg_file.read_text()))
        budget = {"updates": cfg.updates, "max_wall_min": cfg.max_wall_min}
        cfg = TrainCfg.from_dict({**saved.to_dict(), **budget})
    cfg_file.write_text(json.dumps(cfg.to_dict(), indent=1) + "\n")

    bank = build_bank(
        cfg, cache_dir, progress=lambda i, n: log(f"IK bank {i}/{n}") if i % 12 == 0 else None
    )
    norm = normaliser_from_bank(bank)
    torch.manual_seed(cfg.seed)
    net = build_torch_net(cfg.net, norm)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    rng = np.random.default_rng([cfg.seed, 0x7A1])
    update, best, wall_prev, validated = 0, math.inf, 0.0, -1
    best_info: dict = {}
    if resume:
        ck = torch.load(ckpt_file, map_location="cpu", weights_only=False)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        update, best, wall_prev = ck["update"], ck["best"], ck["wall_s"]
        best_info = ck.get("best_info", {})
        if ck.get("val_protocol") != VALIDATION_PROTOCOL:
            best, best_info = math.inf, {}  # scored by an older validation: not comparable
        rng = np.random.default_rng([cfg.seed, 0x7A1, update])
        torch.manual_seed(cfg.seed + update)
    buf = StreamBuffer(bank, norm, cfg, rng)
    vpaths = validation_paths(cfg, cache_dir)
    log_file = out / "log.csv"
    new_log = not (resume and log_file.is_file())
    logf = log_file.open("w" if new_log else "a", newline="")
    writer = csv.writer(logf)
    if new_log:
        writer.writerow(["update", "loss", "teacher_prob", "lr", "alpha", "wall_s",
                         "val_mean_m", "val_est_rmse_rad"])  # fmt: skip

    def wall() -> float:
        return wall_prev + time.perf_counter() - t_start

    def checkpoint() -> None:
        tmp = ckpt_file.with_suffix(".tmp")
        torch.save({"model": net.state_dict(), "opt": opt.state_dict(), "update": update,
                    "best": best, "best_info": best_info, "wall_s": wall(),
                    "val_protocol": VALIDATION_PROTOCOL}, tmp)  # fmt: skip
        tmp.replace(ckpt_file)

    def run_validation() -> None:
        nonlocal best, best_info, validated
        validated = update
        net.eval()
        v = validate(FastARLSTM(net.state_dict(), cfg.net), vpaths, cfg)
        net.train()
        writer.writerow([update, "", "", "", "", round(wall(), 1), v["val_mean_m"],
                         v["val_est_rmse_rad"]])  # fmt: skip
        logf.flush()
        log(f"update {update}: validation mean {v['val_mean_m']:.4f} m, "
            f"est RMSE {v['val_est_rmse_rad']:.4f} rad")  # fmt: skip
        if v["val_mean_m"] < best:
            best = v["val_mean_m"]
            best_info = {"update": update, **v}
            save_weights(net, norm, cfg.net, out / "best.pt", _meta(cfg, best_info, update, wall()))

    loss_acc, n_acc = 0.0, 0
    stop_reason = "budget"
    while update < cfg.updates:
        if wall() > cfg.max_wall_min * 60:
            stop_reason = "wall time"
            break
        for g in opt.param_groups:
            g["lr"] = _lr(cfg, update)
        p_tf = cfg.teacher_decay**update
        # Window lengths jitter as the run-time staggered encoders' do.
        w_len = cfg.net.window_steps + int(rng.integers(cfg.net.window_jitter_steps))
        win, om, tgt = (torch.from_numpy(a) for a in buf.sample(cfg.batch, w_len))
        pred = net(win, om, tgt, p_tf)
        loss = torch.mean((pred - tgt) ** 2)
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
            writer.writerow([update, loss_acc / n_acc, round(p_tf, 5), _lr(cfg, update),
                             net.alpha.item(), round(wall(), 1), "", ""])  # fmt: skip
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
    summary = {"updates": update, "stop_reason": stop_reason, "wall_s": round(wall(), 1),
               "best": best_info, "seed": cfg.seed}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def _meta(cfg: TrainCfg, best_info: dict, update: int, wall_s: float) -> dict:
    return {
        "training": {
            "config": cfg.to_dict(),
            "seed": cfg.seed,
            "updates_done": update,
            "wall_s": round(wall_s, 1),
            "validation": best_info,
            "validation_refs": [
                f"figure8/seed{VALIDATION_SEEDS[0]}",
                f"random-lissajous/seed{VALIDATION_SEEDS[1]}",
            ],  # fmt: skip
        }
    }


def ship(run_dir: Path, weights_dir: Path | None = None) -> Path:
    """Copy ``run_dir/best.pt`` (+ .json, with the run's summary) into the package."""
    import shutil

    from drrl_core.estimators.lstm import WEIGHTS_DIR, load_weights

    weights_dir = weights_dir or WEIGHTS_DIR
    src = Path(run_dir) / "best.pt"
    load_weights(src)  # refuse to ship a file that does not load
    weights_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, weights_dir / "estimator.pt")
    meta = json.loads(src.with_suffix(".json").read_text())
    summary_file = Path(run_dir) / "summary.json"
    if summary_file.is_file():
        meta["training"]["run_summary"] = json.loads(summary_file.read_text())
    (weights_dir / "estimator.json").write_text(json.dumps(meta, indent=1) + "\n")
    return weights_dir / "estimator.pt"


def cli_train(args) -> int:
    """``drrl train-estimator`` (see ``app/cli.py``)."""
    import sys

    from tqdm import tqdm

    overrides = {}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.updates is not None:
        overrides["updates"] = args.updates
    if args.max_wall_min is not None:
        overrides["max_wall_min"] = args.max_wall_min
    cfg = TrainCfg.preset(args.preset, **overrides)
    bar = tqdm(total=cfg.updates, desc="train-estimator", unit="upd", file=sys.stderr)
    if args.resume and (Path(args.out) / "last.pt").is_file():
        import torch

        bar.update(torch.load(Path(args.out) / "last.pt", weights_only=False)["update"])
    summary = train(cfg, args.out, resume=args.resume, log=bar.write, bar=bar)
    bar.close()
    print(json.dumps(summary, indent=1))
    if args.ship:
        print(f"shipped {ship(args.out)}", file=sys.stderr)
    return 0

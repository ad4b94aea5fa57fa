"""Training of PMDC (``drrl train-pmdc``): the SBSP predictor first, then the SAC gain policy.

1. The predictor. The one-step ensemble of :mod:`drrl_core.estimators.sbsp` is fit in torch
   on the true leader states of the training bank (:class:`~drrl_core.training.banks.PathBank`:
   the paper's figure-8s and the randomized Lissajous family, the same bank DR-RL's residual
   trains on): input windows of ``window_steps`` consecutive states, target the next one,
   Huber loss in normalised units, Adam with a cosine schedule. Every member draws its own
   mini-batches (a bootstrap of the data) from its own initialisation. PMDC trains one-step
   models; the state buffer then rolls them forward.
2. The gains. SAC (:func:`~drrl_core.training.sac.train_sac`) on
   :class:`~drrl_core.training.env.TeleopEnv` with the PMDC agent over the trained
   predictor: the same environment, references and delay settings as DR-RL's residual.
   Validation: deterministic episodes on a bank of other references (bank seed 4000) with
   channel seeds 100-102, never the evaluation's lissajous with seeds 0-2; the best policy by
   mean validation return is kept.

Budget (measured on the shared 2-core CPU, one torch thread): the environment step costs
about 0.75 ms and SAC with [256, 256] nets ran at 23 to 68 steps/s (40 on average, the CPU
being shared); the predictor fit (3,000 updates) takes about 20 s. The default, 50,000 SAC
steps, is about 21 minutes at 40 steps/s, with a 40-minute safety stop (``max_wall_s``), so
the whole run stays under an hour. The shipped run: seed 10, 40,000 steps asked, stopped by
``--max-wall-min 15`` at 39,960 (900 s of SAC, 920 s in all); the validation-best policy
came at step 5,000. Both stages are deterministic for a seed (up to torch's CPU kernels);
the wall-time stop is not, which is why the budget is a step count.

Reward. r = clip(1 - ||x_l - x_f|| / e0, -1, 1) - lambda_da mean((a - a_prev)^2), e0 =
0.05 m: the negative task-space tracking error (``record.error_m``) scaled, plus a constant 1
so that every step the arm stays on the track is worth more than ending the episode, minus a
small price on switching gains from one step to the next; a diverged step (which ends it)
costs ``diverge_penalty``. The true leader is known in simulation, so the error is the true
one. The smoothness term and the filter are ours (see Action).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from drrl_core.channel import ChannelCfg, StateChannel
from drrl_core.controllers.pmdc import PMDCAgent, PMDCCfg
from drrl_core.controllers.registry import AgentContext
from drrl_core.controllers.weights import PMDC_POLICY_FILE, PMDC_SBSP_FILE
from drrl_core.estimators.base import EstimatorInput
from drrl_core.estimators.sbsp import (
    STATE_DIM,
    FastSBSP,
    SBSPEstimator,
    SBSPNetCfg,
    load_sbsp,
    save_sbsp,
    window_features,
)
from drrl_core.loop import StepRecord
from drrl_core.policy_io import NumpyPolicy, save_policy
from drrl_core.training import run
from drrl_core.training.banks import BankCfg, PathBank
from drrl_core.training.env import EpisodeCfg, TeleopEnv, mean_return
from drrl_core.training.sac import SACCfg, train_sac
from drrl_core.training.sweep import Trainer

VALIDATION_SEEDS = (100, 101, 102)  # never the evaluation seeds 0, 1, 2
VALIDATION_BANK_SEED = 4000


@dataclass(frozen=True)
class SBSPTrainCfg:
    """Fit of the one-step ensemble."""

    updates: int = 3000
    """Adam updates (every member one per update)."""
    batch: int = 256
    """Windows per member per update."""
    lr: float = 1e-3
    """Initial learning rate, cosine-decayed to 5 % of it."""
    huber_delta: float = 1.0
    """Huber loss threshold, in normalised units of the one-step difference."""

    def __post_init__(self) -> None:
        if self.updates < 1 or self.batch < 1:
            raise ValueError("SBSPTrainCfg.updates and .batch must be >= 1")
        if not (self.lr > 0 and self.huber_delta > 0):
            raise ValueError("SBSPTrainCfg.lr and .huber_delta must be > 0")


PRESETS = {
    # The shipped run's settings (module docstring); the paper gives no PMDC budget.
    "cpu": SACCfg(total_steps=50_000, validate_every=5_000, checkpoint_every=5_000,
                  learning_starts=2_000, max_wall_s=2400.0),
}  # fmt: skip


@dataclass(frozen=True)
class RewardCfg:
    """PMDC's reward (module docstring)."""

    error_scale_m: float = 0.05
    """e0 of the reward's tracking term clip(1 - error / e0, -1, 1)."""
    smooth_penalty: float = 0.25
    """lambda_da: price of mean((a - a_prev)^2), the step-to-step change of the action."""
    diverge_penalty: float = -100.0
    """Reward of the step at which the arm diverges (the episode ends there)."""

    def __post_init__(self) -> None:
        if not self.error_scale_m > 0:
            raise ValueError(f"RewardCfg.error_scale_m must be > 0, got {self.error_scale_m}")
        if self.smooth_penalty < 0:
            raise ValueError("RewardCfg.smooth_penalty must be >= 0")
        if self.diverge_penalty > 0:
            raise ValueError("RewardCfg.diverge_penalty must be <= 0")


def pmdc_reward(rcfg: RewardCfg, record: StepRecord, da: np.ndarray) -> float:
    """The reward of the step ``record`` describes, ``da`` the action's change."""
    if record.diverged or not np.isfinite(record.error_m):
        return rcfg.diverge_penalty
    track = float(np.clip(1.0 - record.error_m / rcfg.error_scale_m, -1.0, 1.0))
    return track - rcfg.smooth_penalty * float(np.mean(np.square(da)))


@dataclass(frozen=True)
class PMDCTask:
    """The PMDC agent over a trained predictor in the training environment."""

    model: FastSBSP
    pmdc: PMDCCfg = field(default_factory=PMDCCfg)
    reward_cfg: RewardCfg = field(default_factory=RewardCfg)

    @property
    def obs_dim(self) -> int:
        return self.pmdc.obs_dim

    @property
    def act_dim(self) -> int:
        return self.pmdc.act_dim

    def make_agent(self, ctx: AgentContext) -> PMDCAgent:
        return PMDCAgent(SBSPEstimator(self.model), ctx.nominal, ctx.dyn(), self.pmdc)

    def reward(self, agent: PMDCAgent, record: StepRecord, action, leader) -> float:
        return pmdc_reward(self.reward_cfg, record, agent.action_change)

    def divergence_reward(self) -> float:
        return 0.0  # as before: PMDC's episode simply ends

    def own_reward(self, agent: PMDCAgent) -> float:
        return 0.0  # PMDC's rewards are not shifted


@dataclass(frozen=True)
class PMDCTrainCfg:
    """One ``drrl train-pmdc`` run: predictor then gains."""

    seed: int = 0
    """Seed of both stages (the SAC seed is ``sac.seed``, set from this)."""
    net: SBSPNetCfg = field(default_factory=SBSPNetCfg)
    sbsp: SBSPTrainCfg = field(default_factory=SBSPTrainCfg)
    pmdc: PMDCCfg = field(default_factory=PMDCCfg)
    reward: RewardCfg = field(default_factory=RewardCfg)
    sac: SACCfg = field(default_factory=lambda: PRESETS["cpu"])
    episode: EpisodeCfg = field(default_factory=EpisodeCfg)
    validation_episodes: int = 3
    """Deterministic validation episodes per validation (seeds from ``VALIDATION_SEEDS``)."""

    def __post_init__(self) -> None:
        if not (1 <= self.validation_episodes <= len(VALIDATION_SEEDS)):
            raise ValueError(f"validation_episodes must be in 1..{len(VALIDATION_SEEDS)}")
        if self.sac.seed != self.seed:
            raise ValueError("sac.seed must equal seed (build with PMDCTrainCfg.make)")

    @classmethod
    def make(cls, seed: int = 0, **kw) -> PMDCTrainCfg:
        sac = kw.pop("sac", PRESETS["cpu"])
        return cls(seed=seed, sac=replace(sac, seed=seed), **kw)

    def to_dict(self) -> dict:
        return asdict(self)

    def task(self, model: FastSBSP) -> PMDCTask:
        return PMDCTask(model, self.pmdc, self.reward)


# ---------------------------------------------------------------------------------------
# Stage 1: the one-step ensemble


def one_step_data(paths, window: int) -> tuple[np.ndarray, np.ndarray]:
    """All (window, next state) pairs of the leader paths: (n, L, 14) and (n, 14)."""
    wins, nxt = [], []
    for p in paths:
        x = np.concatenate([p.q, p.qd], axis=1)
        idx = np.arange(window - 1, len(x) - 1)
        wins.append(np.stack([x[idx - window + 1 + i] for i in range(window)], axis=1))
        nxt.append(x[idx + 1])
    return np.concatenate(wins), np.concatenate(nxt)


def train_sbsp(paths, net: SBSPNetCfg, cfg: SBSPTrainCfg, seed: int, progress: bool = True):
    """Fit the ensemble; returns its numpy state (the weights file's content) and the loss."""
    import torch
    from tqdm import tqdm

    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 0x5B5B])
    wins, nxt = one_step_data(paths, net.window_steps)
    x_all = np.concatenate([np.concatenate([p.q, p.qd], axis=1) for p in paths])
    x_mean, x_std = x_all.mean(0), np.maximum(x_all.std(0), 1e-3)
    d_std = np.maximum(np.diff(wins, axis=1).reshape(-1, STATE_DIM).std(0), 1e-6)
    if net.window_steps == 1:
        d_std = np.maximum((nxt - wins[:, -1]).std(0), 1e-6)
    feats = torch.from_numpy(window_features(wins, x_mean, x_std, d_std).astype(np.float32))
    target = torch.from_numpy(((nxt - wins[:, -1]) / d_std).astype(np.float32))
    m, dims = net.members, [net.input_dim, *net.hidden, STATE_DIM]
    params = []
    for i in range(len(dims) - 1):
        bound = 1.0 / math.sqrt(dims[i])
        params.append(torch.empty(m, dims[i + 1], dims[i]).uniform_(-bound, bound))
        params.append(torch.empty(m, dims[i + 1]).uniform_(-bound, bound))
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=cfg.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda u: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(u / cfg.updates, 1.0)))
    )
    huber = torch.nn.HuberLoss(delta=cfg.huber_delta)
    n = len(feats)
    bar = tqdm(range(cfg.updates), desc="SBSP", unit="upd", disable=not progress)
    loss_v = float("nan")
    for u in bar:
        idx = torch.from_numpy(rng.integers(0, n, size=(m, cfg.batch)))  # per member
        h = feats[idx]  # (M, B, in)
        for i in range(0, len(params), 2):
            h = torch.baddbmm(params[i + 1][:, None, :], h, params[i].transpose(1, 2))
            if i + 2 < len(params):
                h = torch.relu(h)
        loss = huber(h, target[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        loss_v = float(loss.detach())
        if u % 100 == 0:
            bar.set_postfix_str(f"huber {loss_v:.4f}")
    bar.close()
    state = {"x_mean": x_mean, "x_std": x_std, "d_std": d_std}
    for i in range(0, len(params), 2):
        state[f"w{i // 2}"] = params[i].detach().double().numpy()
        state[f"b{i // 2}"] = params[i + 1].detach().double().numpy()
    return state, loss_v


def validate_sbsp(model: FastSBSP, paths, seeds=VALIDATION_SEEDS, lead: int = 13) -> dict:
    """Open-loop RMS joint error (rad) of the SBSP output against the true leader at now +
    lead, through the real channel, under each paper delay with ``resample``."""
    out = {}
    for delay in ("paper-low", "paper-high", "paper-var"):
        errs = []
        for p, seed in zip(paths, seeds, strict=False):
            ch = StateChannel(ChannelCfg(delay=delay, receiver="resample"))
            ch.reset(p.q[0], seed)
            est = SBSPEstimator(model)
            est.reset(p.q[0])
            steps = len(p.q) - lead
            skip = min(500, steps // 2)  # the ramp-in
            for k in range(steps):
                s = ch.step(p.q[k], p.qd[k])
                e = est.estimate(EstimatorInput(k, s, lead))
                if k >= skip:
                    errs.append(np.sum((e.q - p.q[k + lead]) ** 2))
        out[delay] = float(np.sqrt(np.mean(errs)))
    return out


# ---------------------------------------------------------------------------------------
# Stage 2: the SAC gain policy


def validation_bank(cfg: PMDCTrainCfg) -> PathBank:
    vbank = BankCfg(VALIDATION_BANK_SEED, 1, 3, cache_dir=cfg.episode.bank.cache_dir)
    return cfg.episode.bank_of(vbank)


def validate_policy(env: TeleopEnv, policy: NumpyPolicy, episodes: int) -> float:
    """Mean return of deterministic episodes on the validation bank."""
    return mean_return(env, policy, VALIDATION_SEEDS[:episodes])


def train_pmdc(cfg: PMDCTrainCfg, out: Path, resume: bool = False, progress: bool = True) -> dict:
    import torch

    torch.set_num_threads(cfg.sac.threads)
    rd = run.RunDir(out, resume, checkpoint="checkpoint.zip")
    rd.write_json("config.json", cfg.to_dict())
    t0 = time.perf_counter()
    bank = cfg.episode.bank_of(cfg.episode.bank)
    vbank = validation_bank(cfg)
    sbsp_f = rd / "pmdc_sbsp.pt"
    if resume and sbsp_f.is_file():
        model, sbsp_meta = load_sbsp(sbsp_f)
    else:
        state, loss = train_sbsp(bank.paths, cfg.net, cfg.sbsp, cfg.seed, progress)
        model = FastSBSP(state, cfg.net)
        val = validate_sbsp(model, vbank.paths)
        sbsp_meta = {
            "train": asdict(cfg.sbsp),
            "seed": cfg.seed,
            "final_huber": loss,
            "validation_rmse_rad": val,
            "train_wall_s": time.perf_counter() - t0,
        }
        save_sbsp(state, cfg.net, sbsp_f, sbsp_meta)
    t_sbsp = time.perf_counter() - t0
    task = cfg.task(model)
    venv = TeleopEnv(task, cfg.episode, vbank)

    def on_best(policy: NumpyPolicy, info: dict) -> None:
        meta = {"pmdc": asdict(cfg.pmdc), "reward": asdict(cfg.reward), "sac": asdict(cfg.sac),
                "seed": cfg.seed, "sbsp_file": sbsp_f.name, **info}  # fmt: skip
        save_policy(policy, rd / "pmdc_policy.pt", meta)

    summary = train_sac(
        lambda: TeleopEnv(task, cfg.episode, bank),
        cfg.sac,
        rd.path,
        lambda pol: validate_policy(venv, pol, cfg.validation_episodes),
        on_best,
        resume=resume,
        progress=progress,
    )
    summary = {**summary, "sbsp_wall_s": t_sbsp, "sbsp": sbsp_meta,
               "total_wall_s_this_session": time.perf_counter() - t0}  # fmt: skip
    rd.write_json("summary.json", summary)
    return summary


def train_seed(cfg: PMDCTrainCfg, seed: int, out: Path) -> dict:
    """One seed of a sweep (:mod:`drrl_core.training.sweep`): both stages."""
    cfg = replace(cfg, seed=seed, sac=replace(cfg.sac, seed=seed))
    return train_pmdc(cfg, out, progress=False)


TRAINER = Trainer("pmdc", train_seed, lambda s: s["best_return"], higher_is_better=True)


def ship(run_dir: Path, sbsp_dest: Path = PMDC_SBSP_FILE,
         policy_dest: Path = PMDC_POLICY_FILE) -> list[Path]:  # fmt: skip
    """Copy the run's predictor and best policy (with their .json, and the sweep's scores
    when it was one seed of a sweep) into the package."""
    files = {"pmdc_sbsp.pt": sbsp_dest, "pmdc_policy.pt": policy_dest}
    return run.ship(run_dir, files, {"sweep": "sweep.json"})

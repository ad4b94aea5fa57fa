"""The residual's first stage: a student on the deployable observation regresses the
privileged teacher (:mod:`drrl_core.controllers.teacher`), DAgger-style.

Why not SAC from scratch: one 4 ms action changes the discounted return by 0.01-0.5 while
the critic's errors are 10-30, and every SAC run left the zero correction for its bounds
(docs/training.md). Here the right answer is known in simulation, so the policy learns it
by regression, and closed-loop validation decides whether it ships.

Each round rolls episodes out on randomised training plants
(:data:`~drrl_core.training.residual.TRAINING_PLANTS`) with the current policy (round 0: a
zero correction, the hand-written cancel alone; later rounds: the student itself, with a
little exploration noise, so that it sees the states it causes), labels every step with the
teacher's torque minus the cancel (what the learned correction should add, as a fraction of
its bound), aggregates the data and refits. After each round the student runs closed loop on
the validation bank; the best of the students and the zero correction by mean TCP error
ships (a student that does not beat the cancel on validation does not ship).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from drrl_core.controllers.mismatch_basis import plant_sizes
from drrl_core.controllers.residual import PLANT_ACTION_SPAN, PLANT_ACTIONS
from drrl_core.controllers.teacher import MismatchTeacher
from drrl_core.policy_io import NumpyPolicy, save_policy
from drrl_core.threads import limit_threads
from drrl_core.training import run
from drrl_core.training.env import TeleopEnv
from drrl_core.training.run import DEVICES, pick_device

STUDENT_NETS = ("mlp", "per-joint")


@dataclass(frozen=True)
class SupervisedCfg:
    """DAgger rounds, the student's network and its fit."""

    rounds: int = 8
    episodes_per_round: int = 32
    episode_steps: int | None = 600
    """Policy steps of a training rollout (None: the episode config's). Short rollouts
    give more plants for the same budget: the student must learn across plants, and one
    plant's episode is a single value of what it has to infer."""
    epochs: int = 20
    """Passes over the aggregated data after each round."""
    batch_size: int = 512
    lr: float = 1e-3
    weight_decay: float = 1e-3
    """AdamW's decay: a few hundred plants are few for 125 inputs."""
    net_arch: tuple[int, ...] = (64, 64)
    net: str = "mlp"
    """``mlp``: one dense net over the whole observation; ``per-joint``: one net shared by
    the joints, each reading its own features (:mod:`drrl_core.training.per_joint`; needs
    the gate observation)."""
    explore_std: float = 0.05
    """Gaussian noise on the student's action in its own rollouts (fraction of the bound)."""
    label_limit: float = 0.95
    """Labels are clipped here: the policy's tanh reaches +-1 only at infinity."""
    validation_episodes: int = 6
    seed: int = 0
    device: str = "auto"
    threads: int = 1
    max_wall_s: float = 3600.0

    def __post_init__(self) -> None:
        for k in ("rounds", "episodes_per_round", "epochs", "batch_size",
                  "validation_episodes", "threads"):  # fmt: skip
            if getattr(self, k) < 1:
                raise ValueError(f"SupervisedCfg.{k} must be >= 1, got {getattr(self, k)}")
        if not (self.lr > 0 and self.max_wall_s > 0 and self.explore_std >= 0):
            raise ValueError("SupervisedCfg: lr and max_wall_s must be > 0, explore_std >= 0")
        if self.episode_steps is not None and self.episode_steps < 1:
            raise ValueError(f"SupervisedCfg.episode_steps must be >= 1: {self.episode_steps}")
        if self.weight_decay < 0:
            raise ValueError(f"SupervisedCfg.weight_decay must be >= 0: {self.weight_decay}")
        if not 0 < self.label_limit <= 1:
            raise ValueError(f"SupervisedCfg.label_limit must be in (0, 1]: {self.label_limit}")
        if self.device not in DEVICES:
            raise ValueError(f"SupervisedCfg.device must be one of {DEVICES}: {self.device!r}")
        if self.net not in STUDENT_NETS:
            raise ValueError(f"SupervisedCfg.net must be one of {STUDENT_NETS}: {self.net!r}")


def zero_policy(obs_dim: int, act_dim: int) -> NumpyPolicy:
    return NumpyPolicy([np.zeros((act_dim, obs_dim))], [np.zeros(act_dim)], obs_dim, act_dim)


def teacher_label(env: TeleopEnv, teacher: MismatchTeacher, limit: float):
    """What the learned action should do at the prepared step, as ``(label, gain)``: the
    student is fitted so that ``gain * tanh(net(obs))`` matches ``label``. For a ``torque``
    action, the teacher's torque minus the hand-written cancel as a fraction of the bound
    (gain 1, within +-``limit``); for a ``plant`` action, the true plant's sizes minus the
    cancel's estimate as a fraction of their span (gain 1); for ``plant-scale``, that error
    in the sizes' own units, and the gain is what an action of 1 adds (the span times the
    cancel's reading: where nothing is read, the label has no weight); for ``gate``, the
    teacher's torque minus the cancel, and the gain the step to the gated cancel."""
    agent = env.agent
    rcfg = agent.rcfg
    act_dim = rcfg.act_dim
    if rcfg.action in PLANT_ACTIONS:
        terms = list(rcfg.plant_terms)
        theta = agent.adaptive.theta
        err = (plant_sizes(env.loop.plant_params, rcfg.viscous_basis) - theta)[terms]
        if rcfg.action == "plant-scale":
            gain = rcfg.plant_correction(np.ones(act_dim), theta)
            reach = limit * np.abs(gain)
            return np.clip(err, -reach, reach), gain
        return np.clip(err / PLANT_ACTION_SPAN[terms], -limit, limit), np.ones(act_dim)
    want = teacher.for_agent(agent) - agent.cancel_nm()
    if rcfg.action == "gate":
        # The share times the step to the gated cancel should be what the teacher adds:
        # fitted in torque, so a joint where the two cancels agree carries no weight.
        step = agent.gate_step_nm()
        reach = limit * np.abs(step)
        return np.clip(want[:6], -reach, reach), step
    label = np.clip(want[:act_dim] / np.asarray(rcfg.bound_nm), -limit, limit)
    return label, np.ones(act_dim)


class _Teachers:
    """One teacher per plant structure (building the plant's model takes milliseconds)."""

    def __init__(self):
        self._by_structure: dict = {}

    def __call__(self, env: TeleopEnv) -> MismatchTeacher:
        loop = env.loop
        params = loop.plant_params.at(loop.step_index * loop.cfg.period_s)
        key = params.structural
        if key not in self._by_structure:
            self._by_structure[key] = MismatchTeacher(params, env.agent.dyn)
        t = self._by_structure[key]
        t.agent_dyn = env.agent.dyn
        t.params = params  # (the run's own state torques: its ripple's phases)
        return t


def rollout(env: TeleopEnv, policy, seed: int, teachers: _Teachers, limit: float,
            noise_std: float = 0.0, rng: np.random.Generator | None = None) -> dict:  # fmt: skip
    """One episode of ``policy`` (plus Gaussian noise): observations, teacher labels, the
    mean TCP error and whether it diverged."""
    obs, _ = env.reset(seed=seed)
    teacher = teachers(env)
    xs, ys, gains, errs, done, diverged = [], [], [], [], False, False
    while not done:
        xs.append(obs)
        label, gain = teacher_label(env, teacher, limit)
        ys.append(label)
        gains.append(gain)
        a = np.asarray(policy(obs), dtype=np.float64)
        if noise_std > 0:
            a = np.clip(a + rng.normal(0.0, noise_std, a.shape), -1.0, 1.0)
        obs, _, term, trunc, info = env.step(a)
        errs.append(info["error_m"])
        diverged = diverged or term
        done = term or trunc
    return {"obs": np.asarray(xs, np.float32), "label": np.asarray(ys, np.float32),
            "gain": np.asarray(gains, np.float32), "mean_error_m": float(np.mean(errs)),
            "diverged": diverged}  # fmt: skip


DIVERGED_ERROR_M = 1.0
"""A diverged validation episode scores as this mean error (m): never a candidate."""


def validation_error_m(env: TeleopEnv, policy, seeds, teachers: _Teachers) -> float:
    """Mean TCP error (m) of deterministic episodes of ``policy`` over ``seeds``."""
    scores = []
    for s in seeds:
        r = rollout(env, policy, int(s), teachers, 1.0)
        scores.append(DIVERGED_ERROR_M if r["diverged"] else r["mean_error_m"])
    return float(np.mean(scores))


def _student(obs_dim: int, act_dim: int, sup: SupervisedCfg):
    import torch

    if sup.net == "per-joint":
        from drrl_core.training.per_joint import PerJointNet

        return PerJointNet(obs_dim, act_dim, sup.net_arch)
    arch = sup.net_arch
    layers, n = [], obs_dim
    for h in arch:
        layers += [torch.nn.Linear(n, h), torch.nn.ReLU()]
        n = h
    head = torch.nn.Linear(n, act_dim)
    torch.nn.init.zeros_(head.weight)  # the first student is the zero correction
    torch.nn.init.zeros_(head.bias)
    return torch.nn.Sequential(*layers, head)


def to_numpy_policy(net, obs_dim: int, act_dim: int) -> NumpyPolicy:
    """The student as the deployed numpy MLP (ReLU layers, tanh on the output)."""
    import torch

    if not isinstance(net, torch.nn.Sequential):
        from drrl_core.training import per_joint

        return per_joint.to_numpy_policy(net)
    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    ws = [m.weight.detach().cpu().double().numpy().copy() for m in lin]
    bs = [m.bias.detach().cpu().double().numpy().copy() for m in lin]
    return NumpyPolicy(ws, bs, obs_dim, act_dim)


def fit(net, x: np.ndarray, y: np.ndarray, cfg: SupervisedCfg, device: str,
        rng: np.random.Generator, opt=None, gain: np.ndarray | None = None):  # fmt: skip
    """``cfg.epochs`` passes of MSE between gain * tanh(net(x)) and the labels (``gain``:
    :func:`teacher_label`'s, ones when None); returns the last epoch's mean loss and the
    optimiser (kept across rounds)."""
    import torch

    net.to(device).train()
    opt = opt or torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    xt = torch.as_tensor(x, device=device)
    yt = torch.as_tensor(y, device=device)
    gt = torch.as_tensor(np.ones_like(y) if gain is None else gain, device=device)
    loss_sum = 0.0
    for _ in range(cfg.epochs):
        order = torch.as_tensor(rng.permutation(len(x)), device=device)
        loss_sum, batches = 0.0, 0
        for i in range(0, len(x), cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            loss = torch.mean((gt[idx] * torch.tanh(net(xt[idx])) - yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_sum += float(loss.detach())
            batches += 1
        loss_sum /= max(batches, 1)
    net.to("cpu").eval()
    return loss_sum, opt


def train_student(cfg, out: Path, progress=print) -> dict:
    """The supervised stage of a :class:`~drrl_core.training.residual.ResidualTrainCfg`
    (``cfg.supervised``): DAgger rounds, validation after each, the best policy by mean
    validation error in ``out/best_policy.pt`` (the zero correction when no student beats
    it). Returns the run's summary."""
    import torch

    sup: SupervisedCfg = cfg.supervised
    device = pick_device(sup.device)
    limit_threads()  # the rollouts' small matrices: one BLAS thread (several only spin)
    torch.set_num_threads(sup.threads)
    torch.manual_seed(sup.seed)
    rng = np.random.default_rng(sup.seed)
    rd = run.RunDir(out)
    rd.write_json("train_config.json", asdict(cfg))
    clock = run.WallClock(0.0, sup.max_wall_s)
    t0 = time.perf_counter()
    task = cfg.task
    n_obs, n_act = task.obs_dim, task.act_dim
    short = (
        cfg.episode
        if sup.episode_steps is None
        else replace(cfg.episode, episode_steps=sup.episode_steps)
    )
    env = TeleopEnv(task, short, cfg.episode.bank_of(cfg.episode.bank))  # (paths to spare)
    val_env = TeleopEnv(task, cfg.episode, cfg.episode.bank_of(cfg.validation_bank))
    teachers = _Teachers()
    val_seeds = range(cfg.validation_seed, cfg.validation_seed + sup.validation_episodes)
    zero = zero_policy(n_obs, n_act)
    zero_err = validation_error_m(val_env, zero, val_seeds, teachers)
    best = run.Best(higher=False)

    def offer(policy: NumpyPolicy, err: float, info: dict) -> None:
        if best.offer(err, **info):
            meta = {"what": "DR-RL residual: supervised student of the privileged teacher",
                    "stage": "bc", "design": cfg.design, "seed": sup.seed,
                    "estimator": cfg.estimator, "residual": asdict(cfg.residual),
                    "supervised": asdict(sup), "validation_error_m": err,
                    "zero_residual_validation_error_m": zero_err, **info}  # fmt: skip
            save_policy(policy, rd / "best_policy.pt", meta)

    offer(zero, zero_err, {"round": -1, "baseline": True, "wall_s": 0.0})
    log = rd.log("log.csv", ["round", "env_steps", "wall_s", "samples", "fit_loss",
                             "train_error_m", "validation_error_m", "best_error_m"])  # fmt: skip
    progress(f"round -1 (zero correction): validation {1e3 * zero_err:.2f} mm")
    net = _student(n_obs, n_act, sup)
    policy, opt = zero, None
    xs, ys, gs, env_steps, seed = [], [], [], 0, sup.seed * 100_003 + 17
    for k in range(sup.rounds):
        errs = []
        for _ in range(sup.episodes_per_round):
            seed += 1
            noise = sup.explore_std if k > 0 else 0.0
            r = rollout(env, policy, seed, teachers, sup.label_limit, noise, rng)
            xs.append(r["obs"])
            ys.append(r["label"])
            gs.append(r["gain"])
            errs.append(r["mean_error_m"])
            env_steps += len(r["obs"])
        x, y, g = np.concatenate(xs), np.concatenate(ys), np.concatenate(gs)
        loss, opt = fit(net, x, y, sup, device, rng, opt, g)
        policy = to_numpy_policy(net, n_obs, n_act)
        err = validation_error_m(val_env, policy, val_seeds, teachers)
        wall = clock.elapsed_s
        offer(policy, err, {"round": k, "env_steps": env_steps, "wall_s": wall})
        log.row([k, env_steps, round(wall, 1), len(x), round(loss, 5),
                 round(float(np.mean(errs)), 6), round(err, 6), round(best.value, 6)])  # fmt: skip
        progress(f"round {k}: {len(x)} samples, loss {loss:.4f}, validation {1e3 * err:.2f} "
                 f"mm (zero {1e3 * zero_err:.2f}, best {1e3 * best.value:.2f})")  # fmt: skip
        if clock.expired:
            break
    log.close()
    summary = {"best_error_m": best.value, "best_round": best.info.get("round"),
               "zero_residual_validation_error_m": zero_err, "env_steps": env_steps,
               "device": device, "total_wall_s": time.perf_counter() - t0}  # fmt: skip
    rd.write_json("summary.json", summary)
    return summary

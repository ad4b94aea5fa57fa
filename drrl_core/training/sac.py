"""Soft Actor-Critic training shared by the residual policy (DR-RL) and PMDC's adaptive gains.

Stable-Baselines3's SAC over a :class:`~drrl_core.training.env.TeleopEnv`, with what a long
CPU run needs (the folder, log and clock of :mod:`drrl_core.training.run`): a progress bar, a
CSV log, checkpoints of the model and its replay buffer every
``checkpoint_every`` steps (``--resume`` continues from the last), deterministic validation
rollouts on non-evaluation seeds every ``validate_every`` steps, and the best policy by mean
validation return exported as a numpy MLP (:mod:`drrl_core.policy_io`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from drrl_core.policy_io import NumpyPolicy, from_sb3_actor
from drrl_core.threads import limit_threads
from drrl_core.training.run import DEVICES, Best, RunDir, WallClock, pick_device


@dataclass(frozen=True)
class SACCfg:
    """SAC hyperparameters and the run's budget."""

    total_steps: int = 60_000
    """Environment steps (the budget; the paper used 3,000,000)."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden sizes of actor and critics (the paper: [512, 256])."""
    lr: float = 3e-4
    """Actor and critic learning rate (the paper: 3e-5)."""
    actor_lr: float | None = None
    """The actor's own learning rate (None: ``lr``). A residual's critic needs many updates
    before its action gradient points at the answer; an actor as fast as it follows the
    critic's early errors to a bound (:mod:`drrl_core.training.known_answer`)."""
    normalize_obs: bool = False
    """Normalise observations by their running mean and standard deviation (SB3's
    ``VecNormalize``); the exported policy has them folded into its first layer, so it reads
    raw observations as every deployed policy does."""
    normalize_freeze_steps: int | None = None
    """Stop updating the running statistics after this many steps (None: they follow every
    step). SB3 stores raw observations and normalises each batch with the statistics of the
    moment, so every shift of them moves the inputs of every stored transition, of the
    critic's target and of the actor at once, most when a diverging episode's states come
    in. (Frozen after the burn-in, the known answer's failing seed failed the same way; its
    cause was the divergence's penalty: docs/residual.md.)"""
    alpha_lr: float = 3e-4
    """Entropy-temperature learning rate (the paper: 3e-4)."""
    alpha_init: float = 1.0
    """Initial entropy temperature (then tuned automatically toward -dim(action)); SB3's
    default is 1."""
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 128
    buffer_size: int = 1_000_000
    learning_starts: int = 2_000
    """Steps before the first update (random actions, unless ``warmup_from_policy``)."""
    warmup_from_policy: bool = False
    """Act with the policy (its mean and exploration) before the first update instead of
    SB3's uniform actions over the whole box. A residual's uniform warm-up plays torques up
    to its bound, three times the exploration's spread, and those samples stay in the buffer:
    on the known answer they set the critic's action gradient against the answer for
    thousands of updates (docs/residual.md)."""
    train_freq: int = 1
    gradient_steps: int = 1
    validate_every: int = 10_000
    checkpoint_every: int = 10_000
    seed: int = 0
    max_wall_s: float = 5400.0
    """A safety stop: training ends (keeping the best policy) once this much time passed."""
    threads: int = 1
    """Torch threads."""
    device: str = "cpu"
    """Where torch trains (:data:`~drrl_core.training.run.DEVICES`; ``--device``)."""
    residual_start_log_std: float | None = None
    """Start the actor at a zero action with this log standard deviation of its exploration
    (residual RL: the first policy is the agent without its learned part, explored gently;
    SB3's random initial actor applies a random correction from the start). None: SB3's
    initialisation."""
    freeze_log_std: bool = False
    """Keep the exploration at ``residual_start_log_std`` (SB3 would learn it: its log std
    grew from -2 to -0.8 within 1,000 updates even at a temperature of 0.01)."""
    actor_burn_in_steps: int = 0
    """Steps during which only the critics learn (the actor's learning rate is zero): a
    critic fitted to the starting policy's data before it steers the actor."""
    fixed_alpha: float | None = None
    """A fixed entropy temperature instead of SB3's automatic one."""
    critic_action_zero_init: bool = False
    """Start the critics with zero weights on every action they read: the action itself and
    the observation's entries that are earlier actions (the one in flight; ``train_sac``'s
    ``action_obs_columns``). A critic's random start on the actions in flight is a random
    opinion on the action: the next state's value depends on them, the target carries that
    back to the action, and the action gradient points one way across all states (cosine
    -0.7 with the known answer at the first probe, -0.2 at the end of the burn-in:
    docs/residual.md) for a slow actor to climb. Zeroed, only the data sets dQ/da."""
    reward_shift_steps: int = 0
    """Store each transition with the reward this many steps later
    (:mod:`drrl_core.training.shifted_buffer`): a torque that acts only after the action
    delay is scored by what it reached. 0: as the environment gave it."""

    def __post_init__(self) -> None:
        for k in ("total_steps", "batch_size", "buffer_size", "validate_every",
                  "checkpoint_every", "train_freq", "gradient_steps", "threads"):  # fmt: skip
            if getattr(self, k) < 1:
                raise ValueError(f"SACCfg.{k} must be >= 1, got {getattr(self, k)}")
        for k in ("lr", "alpha_lr", "alpha_init", "max_wall_s"):
            if not getattr(self, k) > 0:
                raise ValueError(f"SACCfg.{k} must be > 0, got {getattr(self, k)}")
        if self.device not in DEVICES:
            raise ValueError(f"SACCfg.device must be one of {DEVICES}, got {self.device!r}")
        if self.actor_lr is not None and not self.actor_lr > 0:
            raise ValueError(f"SACCfg.actor_lr must be > 0: {self.actor_lr}")
        if self.actor_burn_in_steps < 0:
            raise ValueError(f"SACCfg.actor_burn_in_steps must be >= 0: {self.actor_burn_in_steps}")
        if self.fixed_alpha is not None and not self.fixed_alpha >= 0:
            raise ValueError(f"SACCfg.fixed_alpha must be >= 0: {self.fixed_alpha}")
        if self.freeze_log_std and self.residual_start_log_std is None:
            raise ValueError("SACCfg.freeze_log_std needs residual_start_log_std")
        if self.normalize_freeze_steps is not None and (
            not self.normalize_obs or self.normalize_freeze_steps < 1
        ):
            raise ValueError("SACCfg.normalize_freeze_steps needs normalize_obs and must be "
                             f">= 1: {self.normalize_freeze_steps}")  # fmt: skip
        if self.reward_shift_steps < 0:
            raise ValueError(f"SACCfg.reward_shift_steps must be >= 0: {self.reward_shift_steps}")
        if not (0 < self.gamma < 1 and 0 < self.tau <= 1):
            raise ValueError("gamma must be in (0, 1) and tau in (0, 1]")
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError(f"net_arch needs positive sizes, got {self.net_arch}")


def _sac_class():
    from stable_baselines3 import SAC

    class SplitLRSAC(SAC):
        """SAC with its own learning rate for the entropy temperature (Table 1 of DR-RL
        sets 3e-5 for actor and critic but 3e-4 for alpha; SB3 uses one schedule)."""

        alpha_lr: float | None = None
        actor_lr: float | None = None
        actor_burn_in_steps: int = 0
        warmup_from_policy: bool = False

        def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
            if self.warmup_from_policy:
                learning_starts = 0  # SB3's warm-up draws uniform actions before it
            return super()._sample_action(learning_starts, action_noise, n_envs)

        def _update_learning_rate(self, optimizers) -> None:
            super()._update_learning_rate(optimizers)
            if self.alpha_lr is not None and self.ent_coef_optimizer is not None:
                for group in self.ent_coef_optimizer.param_groups:
                    group["lr"] = self.alpha_lr
            if self.actor_lr is not None:
                for group in self.actor.optimizer.param_groups:
                    group["lr"] = self.actor_lr
            if self.num_timesteps < self.actor_burn_in_steps:
                for group in self.actor.optimizer.param_groups:
                    group["lr"] = 0.0

    return SplitLRSAC


def fold_normalisation(policy: NumpyPolicy, mean: np.ndarray, std: np.ndarray) -> NumpyPolicy:
    """``policy`` of normalised observations, (x - mean) / std, as a policy of raw ones: the
    first layer W x + b becomes (W / std) x + (b - W mean / std)."""
    w0, b0 = policy.weights[0], policy.biases[0]
    w = w0 / std[None, :]
    b = b0 - w0 @ (mean / std)
    return NumpyPolicy([w, *policy.weights[1:]], [b, *policy.biases[1:]],
                       policy.obs_dim, policy.act_dim)  # fmt: skip


def zero_action_columns(model, act_dim: int, obs_columns: tuple[int, ...] = ()) -> None:
    """Zero the weights by which each critic (and its target) reads the action and the
    observation's ``obs_columns``: SB3's critic feeds ``cat([flattened observation, action])``
    to its first layer, so the action is its last ``act_dim`` input columns."""
    import torch

    cols = [*obs_columns]
    with torch.no_grad():
        for critic in (model.critic, model.critic_target):
            for q_net in critic.q_networks:
                first = next(m for m in q_net if isinstance(m, torch.nn.Linear))
                first.weight[:, -act_dim:] = 0.0
                if cols:
                    first.weight[:, cols] = 0.0


def load_actor_mean(actor, policy: NumpyPolicy) -> None:
    """Set an SB3 actor's deterministic action to ``policy``'s (the inverse of
    :func:`~drrl_core.policy_io.from_sb3_actor`; the sizes must match)."""
    import torch

    layers = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)] + [actor.mu]
    shapes = [tuple(m.weight.shape) for m in layers]
    if shapes != [w.shape for w in policy.weights]:
        raise ValueError(f"the initial policy's layers {[w.shape for w in policy.weights]} "
                         f"do not fit the actor's {shapes}: use the same net_arch")  # fmt: skip
    with torch.no_grad():
        for m, w, b in zip(layers, policy.weights, policy.biases, strict=True):
            m.weight.copy_(torch.as_tensor(w))
            m.bias.copy_(torch.as_tensor(b))


def train_sac(
    make_env: Callable[[], gym.Env],
    cfg: SACCfg,
    out: Path,
    validate: Callable[[NumpyPolicy], float],
    on_best: Callable[[NumpyPolicy, dict], None],
    resume: bool = False,
    progress: bool = True,
    baseline: tuple[NumpyPolicy, float] | None = None,
    init_policy: NumpyPolicy | None = None,
    probe: Callable[[object, Callable[[np.ndarray], np.ndarray]], None] | None = None,
    probe_every: int = 1000,
    action_obs_columns: tuple[int, ...] = (),
) -> dict:
    """Train; ``validate(policy)`` returns the mean deterministic validation return and
    ``on_best(policy, info)`` ships a new best. ``baseline`` (a policy and its validation
    return) is the first candidate: a checkpoint ships only if it beats it. ``init_policy``
    (an exported MLP of the actor's sizes) is where the actor's mean starts. ``probe(model,
    normalise)`` is called every ``probe_every`` steps with the SB3 model and the map from raw
    to the critic's observations (a diagnostic: it must not change the model).
    ``action_obs_columns``: the observation's entries that are earlier actions
    (``critic_action_zero_init``). Returns the run's summary."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from tqdm import tqdm

    from drrl_core.training.shifted_buffer import ShiftedRewardBuffer

    limit_threads()  # one BLAS thread: the environment's small matrices (drrl_core.threads)
    torch.set_num_threads(cfg.threads)
    device = pick_device(cfg.device)
    run = RunDir(out, resume, checkpoint="checkpoint.zip")
    run.write_json("sac_config.json", asdict(cfg))
    ckpt, buf = run / "checkpoint.zip", run / "replay_buffer.pkl"
    env = Monitor(make_env())
    norm = run / "obs_normalisation.pkl"
    if cfg.normalize_obs:
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        venv = DummyVecEnv([lambda: env])
        # (no clip: the folded policy could not clip, and must act as the trained one did)
        env = (
            VecNormalize.load(str(norm), venv)
            if resume and norm.is_file()
            else VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=1e9, gamma=cfg.gamma)
        )
    sac_cls = _sac_class()
    best, prior_s = Best(higher=True), 0.0
    if resume:
        model = sac_cls.load(ckpt, env=env, device=device)
        if buf.is_file():
            model.load_replay_buffer(buf)
        saved = run.read_json("state.json")
        best.offer(saved["best_return"], step=saved["best_step"])
        prior_s = saved["wall_s"]
    else:
        model = sac_cls(
            "MlpPolicy",
            env,
            learning_rate=cfg.lr,
            buffer_size=cfg.buffer_size,
            learning_starts=cfg.learning_starts,
            batch_size=cfg.batch_size,
            tau=cfg.tau,
            gamma=cfg.gamma,
            train_freq=cfg.train_freq,
            gradient_steps=cfg.gradient_steps,
            policy_kwargs={"net_arch": list(cfg.net_arch)},
            ent_coef=f"auto_{cfg.alpha_init}" if cfg.fixed_alpha is None else cfg.fixed_alpha,
            replay_buffer_class=ShiftedRewardBuffer,
            replay_buffer_kwargs={"reward_shift_steps": cfg.reward_shift_steps},
            seed=cfg.seed,
            device=device,
            verbose=0,
        )
    model.alpha_lr = cfg.alpha_lr
    model.actor_lr = cfg.actor_lr
    model.actor_burn_in_steps = cfg.actor_burn_in_steps
    model.warmup_from_policy = cfg.warmup_from_policy
    if cfg.residual_start_log_std is not None and not resume:
        with torch.no_grad():
            for layer in (model.actor.mu, model.actor.log_std):
                layer.weight.zero_()
                layer.bias.zero_()
            model.actor.log_std.bias.fill_(cfg.residual_start_log_std)
    if cfg.critic_action_zero_init and not resume:
        zero_action_columns(model, env.action_space.shape[0], action_obs_columns)
    if init_policy is not None and not resume:
        load_actor_mean(model.actor, init_policy)
    if cfg.freeze_log_std:
        model.actor.log_std.requires_grad_(False)
    if baseline is not None and not resume:
        policy, ret = baseline
        best.offer(ret, step=0)
        on_best(policy, {"step": 0, "validation_return": ret, "wall_s": 0.0, "baseline": True})
    log = run.log("log.csv", ["step", "wall_s", "episodes", "mean_episode_return",
                              "validation_return", "best_return"])  # fmt: skip
    clock = WallClock(prior_s, cfg.max_wall_s)
    bar = tqdm(total=cfg.total_steps, initial=model.num_timesteps, desc="SAC", unit="step",
               disable=not progress)  # fmt: skip

    def state() -> dict:
        return {"best_return": best.value, "best_step": best.info.get("step", 0),
                "wall_s": clock.elapsed_s}  # fmt: skip

    def exported(model) -> NumpyPolicy:
        policy = from_sb3_actor(model.actor)
        if not cfg.normalize_obs:
            return policy
        rms = env.obs_rms
        return fold_normalisation(policy, rms.mean, np.sqrt(rms.var + env.epsilon))

    def normalise(obs: np.ndarray) -> np.ndarray:
        if not cfg.normalize_obs:
            return np.asarray(obs, np.float32)
        return np.asarray(env.normalize_obs(np.asarray(obs, np.float32)), np.float32)

    def freeze_normalisation(n: int) -> None:
        if cfg.normalize_freeze_steps is not None and n >= cfg.normalize_freeze_steps:
            env.training = False  # VecNormalize's statistics stay as they are from here on

    freeze_normalisation(model.num_timesteps)  # (a resumed run past the freeze)

    class Hooks(BaseCallback):
        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            bar.update(1)
            freeze_normalisation(n)
            if probe is not None and n % probe_every == 0:
                probe(self.model, normalise)
            if n % cfg.validate_every == 0 or n == cfg.total_steps:
                policy = exported(self.model)
                ret = float(validate(policy))
                wall = clock.elapsed_s
                eps = [e["r"] for e in list(self.model.ep_info_buffer)]
                if best.offer(ret, step=n):
                    on_best(policy, {"step": n, "validation_return": ret, "wall_s": wall})
                mean_ep = round(float(np.mean(eps)), 3) if eps else ""
                log.row([n, round(wall, 1), len(eps), mean_ep, round(ret, 3),
                         round(best.value, 3)])  # fmt: skip
                bar.set_postfix_str(f"val {ret:.1f} best {best.value:.1f}")
            if n % cfg.checkpoint_every == 0:
                self._checkpoint()
            return not clock.expired

        def _checkpoint(self) -> None:
            self.model.save(ckpt)
            self.model.save_replay_buffer(buf)
            if cfg.normalize_obs:
                env.save(str(norm))
            run.write_json("state.json", state())

    hooks = Hooks()
    remaining = cfg.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=hooks, reset_num_timesteps=not resume)
    hooks.model = model
    hooks._checkpoint()
    bar.close()
    log.close()
    return {**state(), "steps": int(model.num_timesteps)}

"""Gymnasium environments over the same ``TeleopLoop`` the benchmark runs (not a copy).

An episode draws a training reference from a bank of solved IK paths (the paper's figure-8s
and faster Lissajous-type curves, :func:`references.random_lissajous`), one of the paper's
three delay settings and a receiver. The first ``warmup_steps`` (the 2 s ramp-in, while the
estimator's history fills) run under the nominal law and never reach the learner, so
warm-up transitions stay out of the replay buffer (DR-RL Appendix A). Then each ``step``
applies the policy's action between the loop's ``observe()`` and ``apply()`` halves.

What the policy sees, does and is rewarded for is the agent's business (:class:`PolicyAgent`):
the residual torque of DR-RL and the adaptive gains of PMDC both plug in here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import gymnasium as gym
import numpy as np

from drrl_core import ik, references
from drrl_core.channel import PAPER_DELAYS, RECEIVERS
from drrl_core.controllers.registry import AgentContext
from drrl_core.dynamics import ArmDynamics
from drrl_core.evaluate import agent_context
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, StepRecord, TeleopLoop

PERIOD_S = 0.004


@dataclass(frozen=True)
class EpisodeCfg:
    """How training episodes are drawn."""

    episode_steps: int = 1500
    """Policy steps per episode (6 s at 4 ms)."""
    warmup_steps: int = 500
    """Nominal-only steps before the policy acts: the 2 s ramp-in of every reference."""
    delays: tuple[str, ...] = tuple(PAPER_DELAYS)
    """State-delay settings drawn per episode (the paper's three)."""
    receivers: tuple[str, ...] = RECEIVERS
    """Receivers drawn per episode."""
    bank_figure8: int = 8
    """Figure-8 references of the paper's training distribution in the bank."""
    bank_lissajous: int = 24
    """Randomized Lissajous-type references in the bank."""
    bank_seed: int = 1000
    """Seed of the bank's references (never an evaluation seed)."""
    cache_dir: str | None = "runs/cache"
    """Where solved IK banks are cached (None: solve every time)."""

    def __post_init__(self) -> None:
        if self.episode_steps < 1 or self.warmup_steps < 0:
            raise ValueError("episode_steps must be >= 1 and warmup_steps >= 0")
        if self.bank_figure8 + self.bank_lissajous < 1:
            raise ValueError("the bank needs at least one reference")
        for d in self.delays:
            LoopCfg(delay=d)
        for r in self.receivers:
            if r not in RECEIVERS:
                raise ValueError(f"unknown receiver {r!r}")

    @property
    def path_steps(self) -> int:
        # Look-ahead oracles and rewards read up to 64 steps past the end.
        return self.warmup_steps + self.episode_steps + 64


class PathBank:
    """Solved leader paths of training references, built once and cached as ``.npz``."""

    def __init__(self, cfg: EpisodeCfg, progress: Callable[[int, int], None] | None = None):
        self.cfg = cfg
        steps = cfg.path_steps
        key = f"bank_s{cfg.bank_seed}_f{cfg.bank_figure8}_l{cfg.bank_lissajous}_T{steps}.npz"
        cache = Path(cfg.cache_dir) / key if cfg.cache_dir else None
        if cache is not None and cache.is_file():
            z = np.load(cache)
            self.paths = [
                ik.LeaderPath(PERIOD_S, z["q"][i], z["qd"][i], z["qdd"][i], z["x"][i], z["x"][i])
                for i in range(len(z["q"]))
            ]
            return
        rng = np.random.default_rng([cfg.bank_seed, 0xBA4C])
        solver = ik.LeaderIK()
        plan = ["figure8"] * cfg.bank_figure8 + ["lissajous"] * cfg.bank_lissajous
        self.paths = []
        for kind in plan:
            while True:  # redraw the rare reference the arm cannot reach
                ref = (references.figure8 if kind == "figure8" else references.random_lissajous)(
                    rng
                )
                try:
                    self.paths.append(ik.solve_path(ref, steps, PERIOD_S, solver))
                    break
                except references.ReferenceError:
                    continue
            if progress:
                progress(len(self.paths), len(plan))
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            np.savez(
                cache,
                q=np.stack([p.q for p in self.paths]),
                qd=np.stack([p.qd for p in self.paths]),
                qdd=np.stack([p.qdd for p in self.paths]),
                x=np.stack([p.x_m for p in self.paths]),
            )

    def __len__(self) -> int:
        return len(self.paths)


class PolicyAgent(Protocol):
    """A nominal agent with a learned part: what the environment needs from it."""

    observation_space: gym.spaces.Box
    action_space: gym.spaces.Box

    def reset(self, q0: np.ndarray) -> np.ndarray: ...

    def prepare(self, obs) -> None: ...

    def command(self, kp=None, kd=None, residual=None) -> np.ndarray: ...

    def policy_observation(self) -> np.ndarray:
        """The policy's input at the prepared step (float32)."""
        ...

    def command_from_action(self, action: np.ndarray) -> np.ndarray:
        """The torque of this step with the policy's ``action``."""
        ...

    def reward(self, record: StepRecord, action: np.ndarray, leader: PathLeader) -> float: ...


class TeleopEnv(gym.Env):
    """One episode = one reference, one delay setting, one receiver, one channel seed."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        make_agent: Callable[[AgentContext], PolicyAgent],
        cfg: EpisodeCfg = EpisodeCfg(),
        bank: PathBank | None = None,
    ):
        self.cfg = cfg
        self.make_agent = make_agent
        self.bank = bank or PathBank(cfg)
        self._dyn = ArmDynamics()
        probe = make_agent(agent_context(LoopCfg(), self._dyn))
        self.observation_space = probe.observation_space
        self.action_space = probe.action_space
        self.loop: TeleopLoop | None = None
        self.agent: PolicyAgent | None = None
        self.episode: dict = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        i = int(rng.integers(len(self.bank)))
        delay = self.cfg.delays[int(rng.integers(len(self.cfg.delays)))]
        receiver = self.cfg.receivers[int(rng.integers(len(self.cfg.receivers)))]
        loop_cfg = LoopCfg(delay=delay, receiver=receiver)
        self.agent = self.make_agent(agent_context(loop_cfg, self._dyn))
        self.loop = TeleopLoop(loop_cfg, self.agent, PathLeader(self.bank.paths[i]))
        self.loop.reset(seed=int(rng.integers(2**31 - 1)))
        for _ in range(self.cfg.warmup_steps):
            self.loop.step()  # the agent's own act(): nominal law, no learned part
        self.episode = {"path": i, "delay": delay, "receiver": receiver, "steps": 0}
        self.agent.prepare(self.loop.observe())
        return self.agent.policy_observation(), dict(self.episode)

    def step(self, action):
        if self.loop is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        tau = self.agent.command_from_action(action)
        rec = self.loop.apply(tau)
        reward = float(self.agent.reward(rec, action, self.loop.leader))
        self.episode["steps"] += 1
        terminated = bool(rec.diverged)
        truncated = self.episode["steps"] >= self.cfg.episode_steps and not terminated
        self.agent.prepare(self.loop.observe())
        obs = self.agent.policy_observation()
        info = {"error_m": rec.error_m}
        if not math.isfinite(reward):
            reward, terminated = 0.0, True
        return obs, reward, terminated, truncated, info


def mean_return(env: TeleopEnv, policy: Callable[[np.ndarray], np.ndarray], seeds) -> float:
    """Mean return of deterministic episodes of ``policy``, one per seed: the validation
    score both SAC trainings select their best checkpoint by."""
    returns = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += r
            done = term or trunc
        returns.append(total)
    return float(np.mean(returns))

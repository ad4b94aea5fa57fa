"""The gymnasium environment over the same ``TeleopLoop`` the benchmark runs (not a copy).

An episode draws a training reference from a bank of solved IK paths
(:class:`~drrl_core.training.banks.PathBank`), one of the paper's three delay settings and a
receiver. The first ``warmup_steps`` (the 2 s ramp-in, while the estimator's history fills)
run under the nominal law and never reach the learner, so warm-up transitions stay out of the
replay buffer (DR-RL Appendix A). Then each ``step`` applies the policy's action between the
loop's ``observe()`` and ``apply()`` halves.

What the policy sees and does is the deployed agent's (:class:`PolicyAgent`); what it is
rewarded for, and its spaces' sizes, is the trainer's (:class:`PolicyTask`): DR-RL's residual
torque and PMDC's adaptive gains both plug in here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import gymnasium as gym
import numpy as np

from drrl_core.channel import PAPER_DELAYS, RECEIVERS
from drrl_core.controllers.observation import OBS_LIMIT
from drrl_core.controllers.registry import AgentContext
from drrl_core.dynamics import ArmDynamics
from drrl_core.evaluate import LOOKAHEAD_STEPS
from drrl_core.leader import LeaderSource, PathLeader
from drrl_core.loop import LoopCfg, StepRecord, TeleopLoop
from drrl_core.plants import parse_plant
from drrl_core.training.banks import BankCfg, PathBank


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
    bank: BankCfg = field(default_factory=BankCfg)
    """The training references."""
    plant: str = "nominal"
    """The follower plant of every episode (:mod:`drrl_core.plants`; ``random:`` terms draw
    a new one per episode from its channel seed); the agent's model stays nominal. Specs
    joined by `` | `` are alternatives: each episode draws one of them, equally likely."""

    def __post_init__(self) -> None:
        for spec in self.plant_choices:
            parse_plant(spec)  # names a bad spec before any episode
        if self.episode_steps < 1 or self.warmup_steps < 0:
            raise ValueError("episode_steps must be >= 1 and warmup_steps >= 0")
        for d in self.delays:
            LoopCfg(delay=d)
        for r in self.receivers:
            if r not in RECEIVERS:
                raise ValueError(f"unknown receiver {r!r}")

    @property
    def plant_choices(self) -> tuple[str, ...]:
        """The alternatives of :attr:`plant` (one spec: itself)."""
        choices = tuple(c.strip() for c in self.plant.split("|"))
        if not all(choices):
            raise ValueError(f"EpisodeCfg.plant {self.plant!r}: an empty alternative")
        return choices

    @property
    def path_steps(self) -> int:
        # Look-ahead oracles and rewards read past the end.
        return self.warmup_steps + self.episode_steps + LOOKAHEAD_STEPS

    def bank_of(self, bank: BankCfg) -> PathBank:
        """The solved paths of ``bank``, as long as an episode needs."""
        return PathBank(bank, self.path_steps)


class PolicyAgent(Protocol):
    """A nominal agent with a learned part: what the environment needs from it."""

    def reset(self, q0: np.ndarray) -> np.ndarray: ...

    def prepare(self, obs) -> None: ...

    def command(self, kp=None, kd=None, residual=None) -> np.ndarray: ...

    def policy_observation(self) -> np.ndarray:
        """The policy's input at the prepared step (float32)."""
        ...

    def command_from_action(self, action: np.ndarray) -> np.ndarray:
        """The torque of this step with the policy's ``action``."""
        ...


class PolicyTask(Protocol):
    """What a trainer puts in the environment: the agent, the spaces' sizes, the reward."""

    obs_dim: int
    act_dim: int

    def make_agent(self, ctx: AgentContext) -> PolicyAgent: ...

    def reward(
        self, agent: PolicyAgent, record: StepRecord, action: np.ndarray, leader: LeaderSource
    ) -> float:
        """The reward of the step ``record`` describes, ``action`` the policy's."""
        ...

    def divergence_reward(self) -> float:
        """What a step that diverged (or gave a non-finite reward) is worth."""
        ...

    def own_reward(self, agent: PolicyAgent) -> float:
        """The part of the last reward that scores the action itself (its regulariser), not
        the state: a shifted buffer keeps it with its own action
        (:mod:`drrl_core.training.shifted_buffer`)."""
        ...


class TeleopEnv(gym.Env):
    """One episode = one reference, one delay setting, one receiver, one channel seed."""

    metadata = {"render_modes": []}

    def __init__(self, task: PolicyTask, cfg: EpisodeCfg = EpisodeCfg(),
                 bank: PathBank | None = None):  # fmt: skip
        self.cfg = cfg
        self.task = task
        self.bank = bank or cfg.bank_of(cfg.bank)
        self._dyn = ArmDynamics()
        self.observation_space = gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, (task.obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (task.act_dim,), np.float32)
        self.loop: TeleopLoop | None = None
        self.agent: PolicyAgent | None = None
        self.episode: dict = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        i = int(rng.integers(len(self.bank)))
        delay = self.cfg.delays[int(rng.integers(len(self.cfg.delays)))]
        receiver = self.cfg.receivers[int(rng.integers(len(self.cfg.receivers)))]
        choices = self.cfg.plant_choices
        plant = choices[int(rng.integers(len(choices)))] if len(choices) > 1 else choices[0]
        loop_cfg = LoopCfg(delay=delay, receiver=receiver, plant=plant)
        self.agent = self.task.make_agent(AgentContext.for_loop(loop_cfg, self._dyn))
        self.loop = TeleopLoop(loop_cfg, self.agent, PathLeader(self.bank.paths[i]))
        channel_seed = int(rng.integers(2**31 - 1))
        self.loop.reset(seed=channel_seed)
        for _ in range(self.cfg.warmup_steps):
            self.loop.step()  # the agent's own act(): nominal law, no learned part
        self.episode = {"path": i, "delay": delay, "receiver": receiver,
                        "channel_seed": channel_seed, "plant": self.loop.plant_params.to_dict(),
                        "steps": 0}  # fmt: skip
        self.agent.prepare(self.loop.observe())
        return self.agent.policy_observation(), dict(self.episode)

    def step(self, action):
        if self.loop is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        # One decision: the action holds for the task's decision_steps control steps; its
        # reward is their mean (the scale of one step's).
        rewards, errors = [], []
        for _ in range(getattr(self.task, "decision_steps", 1)):
            tau = self.agent.command_from_action(action)
            rec = self.loop.apply(tau)
            rewards.append(float(self.task.reward(self.agent, rec, action, self.loop.leader)))
            errors.append(rec.error_m)
            self.episode["steps"] += 1
            terminated = bool(rec.diverged)
            truncated = self.episode["steps"] >= self.cfg.episode_steps and not terminated
            self.agent.prepare(self.loop.observe())
            if terminated or truncated:
                break
        # (a divergence's penalty stays whole: it is the last step's)
        reward = rewards[-1] if terminated else float(np.mean(rewards))
        obs = self.agent.policy_observation()
        info = {"error_m": rec.error_m, "follower_x_m": rec.follower_x_m,
                "own_reward": float(self.task.own_reward(self.agent)),
                "decision_error_m": float(np.mean(errors)),
                "control_steps": len(errors)}  # fmt: skip
        if not math.isfinite(reward):
            # A non-finite state is a divergence: it costs what a divergence costs.
            reward, terminated = float(self.task.divergence_reward()), True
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

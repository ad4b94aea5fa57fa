"""A replay buffer that scores each transition by the state its action reached."""

from __future__ import annotations

from collections import deque

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer


class ShiftedRewardBuffer(ReplayBuffer):
    """The transition of step k enters the buffer with the state's reward of step k + shift,
    once that step ran: with the action delay, the state that step k's reward scores was
    set by torques sent 14 steps before, and against its own action that reward is noise.
    The part of a reward that scores the action itself (``info["own_reward"]``, the
    regulariser) stays with its own step. The bootstrapped target r_{k+shift} + gamma
    Q(s_{k+1}) then sums the same scores once each. At a termination (a divergence) the held
    transitions all get its reward and end there: each one's state reward lies at or past
    the divergence, so none bootstraps from a next state whose value holds the same penalty
    again. (Bootstrapped, the penalty stacked in the targets of the decisions before a
    divergence, each of which stored about -2,100 in the known answer's seed 2, where no
    tracking decision's reward was below -22.)
    At a truncation they are dropped (their reward lies past the episode). One environment."""

    def __init__(self, *args, reward_shift_steps: int = 0, **kwargs):
        super().__init__(*args, **kwargs)
        self.reward_shift_steps = reward_shift_steps
        self._held: deque = deque()

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        if self.reward_shift_steps == 0:
            return super().add(obs, next_obs, action, reward, done, infos)
        own = np.array([i.get("own_reward", 0.0) for i in infos], dtype=np.float32)
        state_reward = reward - own
        self._held.append((obs.copy(), next_obs.copy(), action.copy(), done.copy(), infos, own))
        truncated = infos[0].get("TimeLimit.truncated", False)
        diverged = bool(done.any()) and not truncated
        if len(self._held) > self.reward_shift_steps:
            o, n, a, d, i, own_k = self._held.popleft()
            super().add(o, n, a, state_reward + own_k, np.ones_like(d) if diverged else d, i)
        if done.any():
            while self._held:
                o, n, a, d, i, own_k = self._held.popleft()
                if not truncated:
                    super().add(o, n, a, state_reward + own_k, np.ones_like(d), i)

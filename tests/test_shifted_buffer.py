"""The replay buffer that scores each transition by the reward ``shift`` steps later."""

import gymnasium as gym
import numpy as np

from drrl_core.training.shifted_buffer import ShiftedRewardBuffer


def _buffer(shift: int) -> ShiftedRewardBuffer:
    space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    return ShiftedRewardBuffer(100, space, space, device="cpu", reward_shift_steps=shift)


def _add(buf, k: int, done: bool = False, truncated: bool = False) -> None:
    o = np.array([[k]], np.float32)
    infos = [{"TimeLimit.truncated": truncated}]
    buf.add(o, o + 1, o, np.array([10.0 * k]), np.array([done]), infos)


def _stored(buf) -> list[tuple[float, float]]:
    n = buf.size()
    return [(float(buf.observations[i, 0, 0]), float(buf.rewards[i, 0])) for i in range(n)]


def test_each_transition_gets_the_reward_shift_steps_later():
    buf = _buffer(3)
    for k in range(6):
        _add(buf, k)
    assert _stored(buf) == [(0, 30), (1, 40), (2, 50)]  # 3, 4, 5 wait for their reward


def test_a_termination_gives_its_reward_to_the_held_ones_and_a_truncation_drops_them():
    buf = _buffer(3)
    for k in range(4):
        _add(buf, k)
    _add(buf, 4, done=True)  # a divergence: the actions before it caused it
    assert _stored(buf) == [(0, 30), (1, 40), (2, 40), (3, 40), (4, 40)]
    # ... and the held ones end there: none bootstraps the penalty a second time.
    assert buf.dones[: buf.size(), 0].tolist() == [0, 1, 1, 1, 1]
    buf = _buffer(3)
    for k in range(4):
        _add(buf, k)
    _add(buf, 4, done=True, truncated=True)  # their rewards lie past the episode
    assert _stored(buf) == [(0, 30), (1, 40)]
    _add(buf, 10)  # the next episode starts with nothing held
    assert _stored(buf) == [(0, 30), (1, 40)]


def test_no_shift_is_the_plain_buffer():
    buf = _buffer(0)
    for k in range(3):
        _add(buf, k)
    assert _stored(buf) == [(0, 0), (1, 10), (2, 20)]


def test_the_actions_own_reward_stays_with_it():
    buf = _buffer(2)
    for k in range(4):
        o = np.array([[k]], np.float32)
        own = -0.5 * k  # the regulariser of action k, part of reward k
        infos = [{"TimeLimit.truncated": False, "own_reward": own}]
        buf.add(o, o + 1, o, np.array([10.0 * k + own]), np.array([False]), infos)
    # transition k: the state's reward of k + 2 and its own action's term
    assert _stored(buf) == [(0, 20.0 + 0.0), (1, 30.0 - 0.5)]

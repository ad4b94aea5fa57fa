"""Leader sources: where the leader's true joint state comes from each control step.

The benchmark precomputes the IK of the whole reference once (``PathLeader``); the live
server solves IK every step toward a moving target (``LiveLeader``). Both answer the same
``state(step)`` query, which is also the privileged truth the oracles read.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from drrl_core import panda
from drrl_core.ik import LeaderIK, LeaderPath
from drrl_core.timing import CONTROL_PERIOD_S

REST_SOLVES_KEPT = 16
"""Rest configurations :class:`LiveLeader` remembers, each a 200-iteration IK solve: the
playground builds a new loop, and with it a leader, at each change of its controller, gains,
observation or action delay or plant, and a build solves the rest twice (the leader made,
then reset by the loop)."""
_rest_solves: dict[tuple, np.ndarray] = {}


class LeaderSource(Protocol):
    def reset(self) -> None:
        """Back to the start of the reference, at rest."""
        ...

    def advance(self, step: int) -> None:
        """Make the leader known up to ``step`` (and its look-ahead): the operator side's work
        for one control step, timed as ``leader``."""
        ...

    def state(self, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at control step ``step``; may look ahead of the loop (oracles)."""
        ...

    def tcp_m(self, step: int) -> np.ndarray:
        """The leader's tool-centre-point position at ``step`` (m, base frame)."""
        ...


class PathLeader:
    """A precomputed :class:`LeaderPath`; steps past its end hold the last state."""

    def __init__(self, path: LeaderPath):
        self.path = path
        self._last = path.num_steps - 1

    def reset(self) -> None:
        pass

    def advance(self, step: int) -> None:
        pass  # precomputed

    def state(self, step: int):
        k = min(max(step, 0), self._last)
        if step > self._last:
            return self.path.q[k], np.zeros(panda.NUM_JOINTS), np.zeros(panda.NUM_JOINTS)
        return self.path.q[k], self.path.qd[k], self.path.qdd[k]

    def tcp_m(self, step: int) -> np.ndarray:
        return self.path.x_m[min(max(step, 0), self._last)]


class LiveLeader:
    """IK toward a target that may change at any time (the playground's drag or autopilot).

    The leader runs ``lookahead_steps`` ahead internally, so that the leader the loop shows at
    step k already has a known future up to k + lookahead (``oracle-ahead`` needs the state at
    the time the torque acts). Velocities and accelerations are finite differences over the
    solved joints (backward in time, as a live system must).
    """

    def __init__(
        self,
        target_fn: Callable[[float], np.ndarray],
        period_s: float = CONTROL_PERIOD_S,
        lookahead_steps: int = 13,
        ik: LeaderIK | None = None,
        history_steps: int = 64,
    ):
        self.target_fn = target_fn
        self.period_s = period_s
        self.lookahead = lookahead_steps
        self.ik = ik or LeaderIK()
        self.n = max(history_steps, lookahead_steps + 4)
        self.reset()

    def reset(self, q0: np.ndarray | None = None) -> None:
        x0 = np.asarray(self.target_fn(0.0), float)
        # The solve is deterministic from (start, target, IK settings): a remembered one is
        # the same configuration to the bit.
        key = (None if q0 is None else np.asarray(q0, float).tobytes(), x0.tobytes(),
               self.ik.cfg)  # fmt: skip
        q = _rest_solves.get(key)
        if q is None:
            self.ik.reset(q0)
            q = self.ik.solve(x0, iterations=200)
            if len(_rest_solves) >= REST_SOLVES_KEPT:
                _rest_solves.pop(next(iter(_rest_solves)))
            _rest_solves[key] = q.copy()
        else:
            self.ik.reset(q)
            q = self.ik.q
        self._q = np.tile(q, (self.n, 1))
        self._x = np.tile(self.ik.tcp_position(), (self.n, 1))
        self._solved = self.lookahead  # steps 0..lookahead are at rest in q

    def advance(self, step: int) -> None:
        """Solve the IK up to ``step + lookahead``."""
        while self._solved < step + self.lookahead:
            k = self._solved + 1
            q = self.ik.solve(self.target_fn(k * self.period_s))
            self._q[k % self.n] = q
            self._x[k % self.n] = self.ik.tcp_position()
            self._solved = k

    def _known(self, step: int) -> int:
        if step > self._solved or step < self._solved - self.n + 3:
            raise IndexError(
                f"leader state at step {step} is not known (solved up to {self._solved})"
            )
        return max(step, 0)

    def state(self, step: int):
        k = self._known(step)
        q2, q1, q0 = (self._q[(k - i) % self.n] for i in range(3))
        dt = self.period_s
        return q2.copy(), (q2 - q1) / dt, (q2 - 2 * q1 + q0) / dt**2

    def tcp_m(self, step: int) -> np.ndarray:
        return self._x[self._known(step) % self.n].copy()

"""The estimator protocol: what the agent believes the leader's state is.

Every estimator answers for one target time: ``lead_steps`` control periods after now. The
agent asks for the time its torque will act (now + action delay); the paper's estimator
answers for "now" (lead 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from drrl_core.channel import Received


class LeaderTruth(Protocol):
    """Privileged access to the true leader state (only the oracles use it)."""

    def state(self, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) of the leader at control step ``step``."""
        ...


@dataclass
class EstimatorInput:
    step: int
    """The current control step k."""
    sample: Received
    """The delayed leader sample the agent holds now."""
    lead_steps: int
    """How far past now the estimate is wanted (control periods)."""
    truth: LeaderTruth | None = None
    """The true leader, for oracles only."""


@dataclass
class LeaderEstimate:
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


class Estimator(Protocol):
    name: str
    privileged: bool
    """True when the estimator reads the true leader state."""

    def reset(self, q0: np.ndarray) -> None:
        """Start at rest in ``q0`` (every history pre-filled with it)."""
        ...

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate: ...

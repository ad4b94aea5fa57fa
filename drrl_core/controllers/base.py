"""The controller protocol: ``act(observation) -> torque``.

Hand-written laws and learned policies are all agents behind this one protocol, so the
benchmark, the training environments and the server score them with the same code.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from drrl_core.channel import Received
from drrl_core.estimators.base import LeaderEstimate, LeaderTruth


@dataclass
class AgentObservation:
    """Everything the agent beside the follower has at control step ``step``."""

    step: int
    sample: Received
    """The delayed leader state it holds."""
    follower_q: np.ndarray
    follower_qd: np.ndarray
    """The follower's joint state, observation-delay steps old."""
    truth: LeaderTruth | None = None
    """The true leader state, read only by privileged (oracle) estimators."""
    plant: object | None = None
    """The follower plant's parameters (:class:`~drrl_core.plants.PlantParams`), read only
    by the privileged teacher (``drrl-teacher``)."""


@dataclass
class AgentInfo:
    """What the agent believed when it acted (for metrics, plots and the live view)."""

    leader: LeaderEstimate | None = None
    """The estimated leader state, for ``target_step``."""
    target_step: int = 0
    follower_q: np.ndarray | None = None
    follower_qd: np.ndarray | None = None
    """The follower state the law used (predicted or delayed)."""
    timing_s: dict = field(default_factory=dict)
    """Wall time of the agent's parts this step: ``estimator`` and ``controller``."""
    torque_nm: dict | None = None
    """The command's parts: ``nominal`` (the law, within the limits), ``residual`` (the
    learned term, zeros without one) and ``total`` (what was sent), Nm per joint; a residual
    agent adds its ``bound``."""
    gains: dict | None = None
    """Per-joint ``kp`` and ``kd`` of the law where a policy sets them (PMDC)."""


class Controller(Protocol):
    name: str

    def reset(self, q0: np.ndarray) -> np.ndarray:
        """Start at rest in ``q0``; return the torque assumed in flight before step 0."""
        ...

    def act(self, obs: AgentObservation) -> np.ndarray:
        """The torque command of this step (Nm), within the torque limits."""
        ...

    @property
    def info(self) -> AgentInfo: ...

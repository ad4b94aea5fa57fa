"""Estimators with no learning: the held sample and the two oracles."""

from __future__ import annotations

import numpy as np

from drrl_core.estimators.base import EstimatorInput, LeaderEstimate


class HoldEstimator:
    """The newest received sample, held; no acceleration feed-forward."""

    name = "hold"
    privileged = False

    def reset(self, q0: np.ndarray) -> None:
        self._zero = np.zeros_like(np.asarray(q0, float))

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate:
        return LeaderEstimate(inp.sample.q, inp.sample.qd, self._zero)


class OracleEstimator:
    """The true leader state ``offset`` steps after now: ``oracle`` reads it now (offset 0),
    ``oracle-ahead`` at the time the torque acts (offset = the requested lead)."""

    privileged = True

    def __init__(self, ahead: bool):
        self.ahead = ahead
        self.name = "oracle-ahead" if ahead else "oracle"

    def reset(self, q0: np.ndarray) -> None:
        pass

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate:
        if inp.truth is None:
            raise RuntimeError(f"{self.name} needs the true leader state, and none was given")
        q, qd, qdd = inp.truth.state(inp.step + (inp.lead_steps if self.ahead else 0))
        return LeaderEstimate(q, qd, qdd)

"""The re-anchor blend: a new sample moves an estimate in one step; the blend lets that
step reach the law over a few control periods instead.

At a re-anchor the gap between where the previous output was heading this tick (carried one
step on at its own velocity and acceleration) and the new raw estimate is added back and
decays as exp(-j / ``blend_steps``) over the j ticks since. The law then sees no torque step
at an arrival (what the paper calls chattering), for a lag of a few periods in following the
news (docs/benchmark.md, "Chatter").
"""

from __future__ import annotations

import math

import numpy as np

from drrl_core.estimators.base import LeaderEstimate


class ReanchorBlend:
    """State of one blend; :meth:`apply` once per tick."""

    def __init__(self, blend_steps: float, period_s: float):
        if not (math.isfinite(blend_steps) and blend_steps >= 0):
            raise ValueError(f"blend_steps must be >= 0, got {blend_steps}")
        self._decay = math.exp(-1.0 / blend_steps) if blend_steps else 0.0
        self._dt = period_s

    def reset(self, dof: int) -> None:
        z = np.zeros(dof)
        self.gap = (z, z, z)
        """(q, qd, qdd) of the re-anchor gap still blended."""
        self._last: LeaderEstimate | None = None

    def apply(self, raw: LeaderEstimate, anchored: bool) -> LeaderEstimate:
        """The blended estimate for this tick from the raw one; ``anchored``: a new sample
        arrived this tick."""
        if not self._decay:
            return raw
        last = self._last
        if anchored and last is not None:
            dt = self._dt
            gq = (last.q + last.qd * dt + 0.5 * last.qdd * dt * dt) - raw.q
            gqd = (last.qd + last.qdd * dt) - raw.qd
            gqdd = last.qdd - raw.qdd
        else:
            d = self._decay
            gq, gqd, gqdd = self.gap[0] * d, self.gap[1] * d, self.gap[2] * d
        self.gap = (gq, gqd, gqdd)
        out = LeaderEstimate(raw.q + gq, raw.qd + gqd, raw.qdd + gqdd)
        self._last = out
        return out

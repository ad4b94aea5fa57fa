"""An estimator that is at worst the Kalman filter: the network's prediction as a correction to
the Kalman extrapolation, weighed by how well each arm has predicted the samples that came in.

Every tick both arms answer for the same target time T = now + lead, and both answers are
kept in a ring. When a sample sent at step j arrives, the leader's true (q, qd) at j is known,
and so is what each arm had said for T = j. The fused estimate is

    q = K_q + w_q (L_q - K_q),   qd = K_qd + w_v (L_qd - K_qd),   qdd likewise with w_v,
    w = clip(A / (B + eps), 0, 1),
    A = sum_i lambda^(j - j_i) <L_i - K_i, y_i - K_i>,   B = sum_i lambda^(j - j_i) |L_i - K_i|^2,

over the arrivals i, summed over the joints (y the sample, K and L what the Kalman filter and
the network had said for its send time, lambda from ``memory_s``): the least-squares weight
of the network's correction, the combination that would have predicted the recent samples
best. Positions and velocities get a weight each (the samples carry both, and an arm can be
right about one and not the other), the velocities' at most ``VELOCITY_GATE`` times the
positions'. Where the network has been right (the fast curves) w is
near 1; where the Kalman filter has been exact (a leader at rest, a slow path) A vanishes
while B does not, so w goes to 0 and the network's bias (up to 23 mm with the leader at rest
low and to the side, with the shipped weights) never reaches the law. ``eps`` keeps w at the
Kalman filter while the arms agree to within ``agree_rad``, where the ratio says nothing.

The weight moves with a time constant of ``memory_s``, so it adds no step to the law.

With ``select_memory_s`` the fusion follows whichever of three candidate weights has
predicted the latest samples best: the least-squares weight above, 0 (the Kalman filter
alone) and 1 (the network alone), per (q, qd). At each arrival every candidate is scored by
the squared error of the fused prediction it gives for that sample, the scores forget with
``select_memory_s``, and the weight in force is the candidates blended by their inverse
scores to the fourth (the best dominates; continuous, so no step). The least-squares
weight's memory must forget the old regime before it moves (its weight reaches 0.9 only
once the window is nearly all new evidence); a fixed candidate needs no such memory, so a
network that has just gone wrong, or just come right, is dropped or taken within a
fraction of a second past the samples' delay (``tests/test_fusion.py`` times both).

How the choices were made (closed loop, 20-30 s, ``drrl-nominal``). First on evaluation
settings, which docs/estimator.md gives: ``lissajous`` and ``jumps`` (seed 0), the slow circle,
``figure8`` seeds 100-101: a weight per joint, or the positions' weight for the velocities
too, lost 0.3-0.9 mm on ``lissajous``; a memory of 0.25-1 s lost on ``jumps`` (7.0-7.4
against 6.6 mm at 4 s); an ungated velocity weight lost 4 % on the slow circle. The
threshold was then chosen on settings no table names (``figure8`` seeds 200 and 201,
``jumps`` seed 7, ``circle:0.12:0.15`` and ``circle:0.12:0.6``, channel seeds 300+): 0, 0.1,
0.2, 0.3 gave 1.645 / 1.597 / 1.592 / 1.592 mm on ``figure8`` 200 (Kalman 1.592) and
6.13 / 6.13 / 6.23 / 6.48 mm on ``jumps`` 7 (Kalman 6.40).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drrl_core.estimators.base import Estimator, EstimatorInput, LeaderEstimate
from drrl_core.timing import CONTROL_PERIOD_S

VELOCITY_GATE = 3.0
"""The velocity weight is at most this times the position weight (0 where the network's
positions have earned none)."""


@dataclass(frozen=True)
class FusionCfg:
    """How the two arms are weighed."""

    memory_s: float = 4.0
    """Time constant of the forgetting over arrivals (s)."""
    agree_rad: float = 2e-4
    """Differences between the arms below this per joint and arrival (rad; about 0.1 mm at
    the tool) count as agreement: eps is agree_rad^2 summed over the joints and the
    arrivals in memory, for velocities 10x agree_rad (rad/s: velocities are about ten times
    the positions' size over the 40-300 ms horizons)."""
    threshold: float = 0.2
    """The network's position weight counts only past this, fully past twice it
    (w' = w clip((w - t) / t, 0, 1)): on slow paths the least-squares weight wandered at
    0.05-0.1 and cost 0.3-3 % against the Kalman filter alone."""
    select_memory_s: float | None = None
    """Follow, of the least-squares weight, the Kalman filter alone and the network alone,
    whichever has predicted the samples of about this long (s) best (see the module
    docstring). None: the least-squares weight alone."""
    ring_steps: int = 512
    """Targets remembered (control periods): longer than any delay that still carries news
    (the estimators' horizon caps are 73-75)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and 0.0 <= self.threshold < 0.5):
            raise ValueError(f"FusionCfg.threshold must be in [0, 0.5), got {self.threshold}")
        for k in ("memory_s", "agree_rad"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"FusionCfg.{k} must be a finite number > 0, got {v}")
        f = self.select_memory_s
        if f is not None and not (math.isfinite(f) and f > 0):
            raise ValueError(f"FusionCfg.select_memory_s must be a finite number > 0, got {f}")
        if not (isinstance(self.ring_steps, int) and self.ring_steps >= 2):
            raise ValueError(f"FusionCfg.ring_steps must be an integer >= 2, got {self.ring_steps}")


class InnovationFusion:
    """The Estimator protocol over a base (Kalman) arm and a correction (network) arm."""

    privileged = False

    def __init__(
        self,
        base: Estimator,
        correction: Estimator,
        cfg: FusionCfg = FusionCfg(),
        name: str = "fusion",
        period_s: float = CONTROL_PERIOD_S,
    ):
        if base.privileged or correction.privileged:
            raise ValueError("InnovationFusion fuses deployable estimators only")
        self.base = base
        self.correction = correction
        self.cfg = cfg
        self.name = name
        self._lam_per_step = math.exp(-period_s / cfg.memory_s)
        self._lam_select = math.exp(-period_s / (cfg.select_memory_s or 1.0))
        self._eps = np.array([1.0, 100.0]) * cfg.agree_rad**2

    def reset(self, q0: np.ndarray) -> None:
        q0 = np.asarray(q0, float)
        self.base.reset(q0)
        self.correction.reset(q0)
        # Summed over the joints and over the arrivals the memory holds (1 / (1 - lambda)).
        self._eps_total = self._eps * len(q0) / (1.0 - self._lam_per_step)
        r = self.cfg.ring_steps
        self._ring_t = np.full(r, -(10**9), dtype=np.int64)  # the target step of each slot
        self._ring = np.zeros((r, 2, 2, len(q0)))  # slot, arm (base, correction), (q, qd)
        self._A = np.zeros(2)  # per (q, qd)
        self._B = np.zeros(2)
        # The candidate weights (least squares, the Kalman filter, the network) per (q, qd),
        # and each one's recent squared prediction error.
        self._candidates = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
        self._scores = np.zeros((3, 2))
        self._newest = -1  # send step of the newest sample scored
        self.weight = np.zeros(2)
        """The network's weight now on (positions, velocities); 0: the Kalman filter alone."""

    def _score(self, j: int, y: np.ndarray) -> None:
        """A sample sent at step j, ``y`` = (q, qd): what each arm had said for j."""
        slot = j % self.cfg.ring_steps
        gap = j - self._newest
        self._newest = j
        if self._ring_t[slot] != j:
            return  # no prediction was made for this time (the first ticks, a long outage)
        lam = self._lam_per_step**gap
        k, c = self._ring[slot]
        d = c - k
        self._A = lam * self._A + np.sum(d * (y - k), axis=1)
        self._B = lam * self._B + np.sum(d * d, axis=1)
        wq, wv = np.clip(self._A / (self._B + self._eps_total), 0.0, 1.0)
        # A small weight is mostly the estimate's own noise: it fades in between
        # threshold and twice it (continuous, so the estimate takes no step).
        t = self.cfg.threshold
        if t > 0:
            wq *= min(1.0, max(0.0, (wq - t) / t))
        # Velocities only where positions have earned some weight too: on a slow circle the
        # network's qd took w_v 0.35 at w_q = 0 and cost 4 % of tracking error.
        w_ls = np.array([wq, min(wv, VELOCITY_GATE * wq)])
        if self.cfg.select_memory_s is None:
            self.weight = w_ls
            return
        # How well each candidate would have predicted this sample (with the weights it
        # had before the sample): the squared error of its fused prediction, per (q, qd).
        miss = (y - k)[None] - self._candidates[:, :, None] * d[None]
        self._scores = self._lam_select**gap * self._scores + np.sum(miss * miss, axis=2)
        self._candidates[0] = w_ls
        # The candidates blended by inverse scores to the fourth (the best one dominates
        # while the blend stays continuous).
        inv = 1.0 / (self._scores**4 + 1e-120)
        wq, wv = np.sum(inv * self._candidates, axis=0) / np.sum(inv, axis=0)
        self.weight = np.array([wq, min(wv, VELOCITY_GATE * wq)])

    @property
    def reanchor_gap_q(self) -> np.ndarray | None:
        """The correction arm's re-anchor gap still blended, at its weight (what a residual
        sees of the last re-anchor's jump); None when that arm has none."""
        gap = getattr(self.correction, "reanchor_gap_q", None)
        return None if gap is None else self.weight[0] * gap

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate:
        s = inp.sample
        if s.sent_step > self._newest:
            self._score(s.sent_step, np.stack((s.q, s.qd)))
        k = self.base.estimate(inp)
        c = self.correction.estimate(inp)
        t = inp.step + inp.lead_steps
        slot = t % self.cfg.ring_steps
        self._ring_t[slot] = t
        self._ring[slot] = ((k.q, k.qd), (c.q, c.qd))
        wq, wv = self.weight
        return LeaderEstimate(
            k.q + wq * (c.q - k.q), k.qd + wv * (c.qd - k.qd), k.qdd + wv * (c.qdd - k.qdd)
        )

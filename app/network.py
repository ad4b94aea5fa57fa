"""The delay itself, for the playground's delay charts and ``GET /api/network``.

Two views of the state channel (issue #13 item 4):

- the ages of the samples the agent held over the stats window, as a histogram beside the
  configured per-packet delay distribution, both rounded up to whole control periods as the
  channel rounds them (:func:`drrl_core.channel.delay_steps`). Under the paper's
  ``resample`` receiver without loss the two agree; a ``newest`` receiver holds younger
  samples than the per-packet delay, loss and outages older ones: that difference is the
  lesson;
- a timeline of the last :data:`TIMELINE_S` of packets: each packet's arrival against its
  send time (a packet on the diagonal has no delay), the lost ones marked, the ones still in
  flight above "now".
"""

from __future__ import annotations

import math

import numpy as np

from drrl_core.channel import DelaySpec, delay_steps

TIMELINE_S = 2.0
"""The packet timeline covers the last 2 s."""
HIST_BINS = 40
"""At most this many histogram bins (each a whole number of control periods)."""
NOW_TOL_S = 1e-9
"""Arrival times within this of "now" count as arrived (times are sums of periods)."""


def configured_step_masses(spec: DelaySpec, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(steps j, P(delay rounds up to j periods)) of the per-packet delay ``spec``: exact for
    constant, uniform and normal (clipped at 0 ms) delays, a trace's own frequencies."""
    dt_ms = period_s * 1000.0
    if spec.kind == "trace":
        j, n = np.unique(delay_steps(np.asarray(spec.trace_ms), period_s), return_counts=True)
        return j, n / n.sum()
    if spec.kind == "constant" or (spec.kind == "normal" and spec.params[1] == 0.0):
        return delay_steps(np.array([spec.params[0]]), period_s), np.ones(1)
    if spec.kind == "uniform":
        lo, hi = spec.params
        if hi == lo:
            return delay_steps(np.array([lo]), period_s), np.ones(1)
        j = np.arange(int(delay_steps(lo, period_s)), int(delay_steps(hi, period_s)) + 1)
        # A delay d rounds up to j periods for d in ((j - 1) T, j T].
        overlap = np.minimum(j * dt_ms, hi) - np.maximum((j - 1) * dt_ms, lo)
        return j, np.clip(overlap, 0.0, None) / (hi - lo)
    mean, std = spec.params  # normal, clipped at 0: P(d <= 0) rounds to 0 periods

    def cdf(x_ms: np.ndarray) -> np.ndarray:
        return 0.5 * (1.0 + np.vectorize(math.erf)((x_ms - mean) / (std * math.sqrt(2.0))))

    j = np.arange(0, int(delay_steps(spec.max_ms, period_s)) + 1)
    upper = cdf(j * dt_ms)
    lower = np.where(j == 0, 0.0, cdf((j - 1) * dt_ms))
    p = upper - lower
    return j, p / p.sum()


def age_histogram(ages_steps: np.ndarray, spec: DelaySpec, period_s: float) -> dict:
    """The held samples' ages beside the configured delay, as fractions per bin; bins are
    whole periods wide, centred on the ages they hold (ages are whole periods)."""
    j, p = configured_step_masses(spec, period_s)
    ages = np.asarray(ages_steps, dtype=np.int64)
    top = int(max(j.max(), ages.max() if len(ages) else 0)) + 1
    width = max(1, -(-top // HIST_BINS))  # periods per bin
    nbins = -(-top // width)
    held = np.bincount(ages // width, minlength=nbins)[:nbins].astype(float)
    conf = np.bincount(j // width, weights=p, minlength=nbins)[:nbins]
    edges_ms = (np.arange(nbins + 1) * width - 0.5) * period_s * 1000.0
    return {
        "edges_ms": edges_ms,
        "held": held / held.sum() if held.sum() else held,
        "configured": conf,
        "held_mean_ms": float(ages.mean() * period_s * 1000.0) if len(ages) else None,
        "configured_mean_ms": float((j * p).sum() * period_s * 1000.0),
    }


def staircase(edges: np.ndarray, *values: np.ndarray) -> tuple[np.ndarray, ...]:
    """Histograms over ``edges`` as lines: (x, y, ...) with each bin's value held across it
    (uPlot draws lines, not bars)."""
    return (np.repeat(edges, 2)[1:-1], *(np.repeat(v, 2) for v in values))


def timeline(t_s: np.ndarray, sent_off: np.ndarray, arrival_off: np.ndarray,
             lost: np.ndarray, now_s: float, period_s: float) -> dict:  # fmt: skip
    """The packets logged at the steps ``t_s`` (their send and arrival as step offsets from
    the step that logged them), as times relative to ``now_s``, sorted by send time."""
    sent = t_s + sent_off * period_s - now_s
    arrival = t_s + arrival_off * period_s - now_s
    order = np.argsort(sent, kind="stable")
    sent, arrival, lost = sent[order], arrival[order], np.asarray(lost, bool)[order]
    return {
        "sent_s": sent,
        "arrival_s": arrival,
        "lost": lost,
        "in_flight": int(np.sum(~lost & (arrival > NOW_TOL_S))),
        "lost_fraction": float(lost.mean()) if len(lost) else 0.0,
    }


def spec_text(spec: DelaySpec) -> str:
    """The configured distribution in words (the readout under the histogram)."""
    if spec.kind == "uniform":
        return f"U({spec.params[0]:g}, {spec.params[1]:g}) ms"
    if spec.kind == "constant":
        return f"{spec.params[0]:g} ms"
    if spec.kind == "normal":
        return f"N({spec.params[0]:g}, {spec.params[1]:g}) ms, clipped at 0"
    return f"a trace of {len(spec.trace_ms)} delays"

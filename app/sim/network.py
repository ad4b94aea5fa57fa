"""The delay itself, for the playground's delay charts and ``GET /api/network``.

Two views of the state channel (issue #13 item 4):

- the ages of the samples the agent held over the stats window, as a histogram beside the
  configured per-packet delay distribution, both rounded up to whole control periods as the
  channel rounds them (:meth:`drrl_core.channel.DelaySpec.step_masses`). Under the paper's
  ``resample`` receiver without loss the two agree; a ``newest`` receiver holds younger
  samples than the per-packet delay, loss and outages older ones: that difference is the
  lesson;
- a timeline of the last :data:`TIMELINE_S` of packets: each packet's arrival against its
  send time (a packet on the diagonal has no delay), the lost ones marked, the ones still in
  flight above "now".
"""

from __future__ import annotations

import numpy as np

from drrl_core.channel import DelaySpec

TIMELINE_S = 2.0
"""The packet timeline covers the last 2 s."""
HIST_BINS = 40
"""At most this many histogram bins (each a whole number of control periods)."""
NOW_TOL_S = 1e-9
"""Arrival times within this of "now" count as arrived (times are sums of periods)."""


def age_histogram(ages_steps: np.ndarray, spec: DelaySpec, period_s: float) -> dict:
    """The held samples' ages beside the configured delay, as fractions per bin; bins are
    whole periods wide, centred on the ages they hold (ages are whole periods)."""
    j, p = spec.step_masses(period_s)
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

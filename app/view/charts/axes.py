"""What the charts share: their height, the fault band, empty data, and fixed axis ranges
(viser's client keeps an automatic x range from when a chart was last shown, so a chart back
from a hidden tab would show a span far from its data)."""

from __future__ import annotations

import numpy as np

CHART_PX = 150
"""Each chart's height: the readout and two charts fit a 1280 x 800 window."""
LAYOUT_BASE_PX = (1280, 800)
"""The window :data:`CHART_PX` and the panel's default width are made for."""
CHART_GROWTH = 0.45
"""The share of a taller window's extra height each chart takes (a tab shows two, and the
torque tables or the delay text above them keep some)."""
MAX_CHART_PX = 400
PANEL_GROWTH = 0.25
"""The share of a wider window's extra width the charts' panel takes."""
MAX_PANEL_PX = 600
FAULT_FILL = "rgba(214, 39, 40, 0.15)"
FAULT_STROKE = "rgba(214, 39, 40, 0.6)"
FAULT_SERIES = {"label": "fault", "stroke": FAULT_STROKE, "fill": FAULT_FILL, "width": 0}
"""The charts' fault marks: a shaded band while an injected or configured fault acts."""
EMPTY_X = np.array([0.0, 1.0])
"""The x of a chart with no data yet (a zero x span upsets uPlot's scales)."""


def empty(n_series: int) -> tuple[np.ndarray, ...]:
    """A chart's data before its first update: ``n_series`` zero lines over :data:`EMPTY_X`."""
    return (EMPTY_X, *(np.zeros(2),) * n_series)


def time_range(t_s: np.ndarray, step_s: float = 0.5) -> list[float]:
    """The time charts' x range: the data's span, widened to ``step_s`` steps so it changes
    (and is sent) at most twice a second."""
    lo = float(np.floor(t_s[0] / step_s) * step_s)
    hi = float(np.ceil(t_s[-1] / step_s) * step_s)
    return [lo, max(hi, lo + step_s)]


def set_range(plot, axis: str, rng: list[float]) -> None:
    """A fixed range for one axis of a chart, sent only when it changes."""
    scales = {k: dict(v) for k, v in (plot.scales or {}).items()}
    if scales.get(axis, {}).get("range") != rng:
        scales[axis] = {**scales.get(axis, {}), "range": rng}
        plot.scales = scales


def chart_px(window_px: list[int] | None) -> int:
    """Each chart's height for a browser window of ``window_px`` ([width, height]):
    :data:`CHART_PX` up to 1280 x 800, taller in a taller window (the lecture issue: at
    1920 x 1080 the charts stood small above empty space)."""
    if window_px is None:
        return CHART_PX
    extra = window_px[1] - LAYOUT_BASE_PX[1]
    return int(np.clip(CHART_PX + CHART_GROWTH * extra, CHART_PX, MAX_CHART_PX))


def panel_px(window_px: list[int] | None, base_px: int) -> int:
    """The charts' panel width for a browser window: ``base_px`` up to 1280 wide, wider in
    a wider window (the 3D view keeps most of it)."""
    if window_px is None:
        return base_px
    extra = window_px[0] - LAYOUT_BASE_PX[0]
    return int(np.clip(base_px + PANEL_GROWTH * extra, base_px, MAX_PANEL_PX))

"""A time chart of the Tracking tab: one quantity over the stats window, with the fault band
(the tracking error, the age of the agent's sample)."""

from __future__ import annotations

import numpy as np

from app.view.charts.axes import CHART_PX, FAULT_SERIES, empty, set_range


class TimeChart:
    """``label`` in ``stroke`` over time; the fault band reaches the top where a fault acts."""

    def __init__(self, gui, title: str, label: str, stroke: str):
        self.plot = gui.add_uplot(
            empty(2),
            ({"label": "t (s)"}, {"label": label, "stroke": stroke, "width": 1.5}, FAULT_SERIES),
            title=title, scales={"x": {"time": False}}, height=CHART_PX,
        )  # fmt: skip

    def update(self, t_s: np.ndarray, y: np.ndarray, fault: np.ndarray, span: list[float]) -> None:
        set_range(self.plot, "x", span)
        self.plot.data = (t_s, y, np.where(fault, y.max(), 0.0))

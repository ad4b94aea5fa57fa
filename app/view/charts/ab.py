"""The A/B chart: the tracking error of the follower and of the compare follower, over the
steps both ran, and their difference (compare minus main: above zero where the main
controller is ahead), with a line naming the compare controller."""

from __future__ import annotations

import numpy as np

from app.view.charts.axes import CHART_PX, empty, set_range

AB_OFF = "No compare follower: choose one in the Agent tab."
AB_EMPTY = empty(3)
"""The A/B chart with no compare follower."""


class ABChart:
    def __init__(self, gui):
        self.text = gui.add_markdown(AB_OFF)
        self.plot = gui.add_uplot(
            empty(3),
            ({"label": "t (s)"}, {"label": "error (mm)", "stroke": "#d62728", "width": 1.5},
             {"label": "compare (mm)", "stroke": "#aa3ce6", "width": 1.5},
             {"label": "compare - main (mm)", "stroke": "#555555", "width": 1, "dash": [4, 3]}),
            title="A/B: tracking error of both followers", scales={"x": {"time": False}},
            height=CHART_PX,
        )  # fmt: skip
        self._drawn = False  # holds lines (cleared once compare is off)

    def update(self, t_s: np.ndarray, error_m: np.ndarray, compare_error_m: np.ndarray,
               compare: dict | None, span: list[float] | None) -> None:  # fmt: skip
        if span is not None:
            set_range(self.plot, "x", span)
        both = np.isfinite(compare_error_m)
        text = AB_OFF if compare is None else (
            f"Purple: the compare follower ({compare['controller']}).")  # fmt: skip
        if self.text.content != text:
            self.text.content = text
        drawn = compare is not None and both.sum() >= 2
        if drawn:
            a, b = error_m[both] * 1000.0, compare_error_m[both] * 1000.0
            self.plot.data = (t_s[both], a, b, b - a)
        elif compare is None and self._drawn:
            self.plot.data = AB_EMPTY  # no stale lines once compare is off
        self._drawn = drawn

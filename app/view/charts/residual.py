"""The Torques tab's time series: a residual agent's learned correction and its
hand-written cancel, per joint, over the stats window (the bars above them show one step)."""

from __future__ import annotations

import numpy as np

from app.view.charts.axes import CHART_PX, empty, set_range
from drrl_core.panda import NUM_JOINTS

JOINT_STROKES = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
"""One colour per joint, J1 to J7."""
RESIDUAL_NONE = "This controller adds no residual torque (try `drrl`)."
RESIDUAL_SOME = "The residual over time, per joint: the learned part and the cancel apart."


def _plot(gui, title: str):
    series = ({"label": "t (s)"},
              *({"label": f"J{j + 1}", "stroke": JOINT_STROKES[j], "width": 1.2}
                for j in range(NUM_JOINTS)))  # fmt: skip
    return gui.add_uplot(empty(NUM_JOINTS), series, title=title,
                         scales={"x": {"time": False}}, height=CHART_PX)  # fmt: skip


class ResidualCharts:
    """Two charts: the learned correction (Nm) and the hand-written cancel (Nm); each empty,
    with a line saying why, for a controller that does not have that part."""

    def __init__(self, gui):
        self.text = gui.add_markdown(RESIDUAL_NONE)
        self.learned = _plot(gui, "Learned residual per joint (Nm)")
        self.cancel = _plot(gui, "Hand-written cancel per joint (Nm)")
        self._drawn = {"learned": False, "cancel": False}

    def update(self, t_s: np.ndarray, cancel_nm: np.ndarray, learned_nm: np.ndarray,
               span: list[float] | None) -> None:  # fmt: skip
        any_part = False
        for key, plot, part in (("learned", self.learned, learned_nm),
                                ("cancel", self.cancel, cancel_nm)):  # fmt: skip
            ok = np.isfinite(part).all(axis=1)
            if ok.sum() >= 2:
                if span is not None:
                    set_range(plot, "x", span)
                plot.data = (t_s[ok], *part[ok].T)
                self._drawn[key] = any_part = True
            elif self._drawn[key]:  # no stale lines once the controller has no such part
                plot.data = empty(NUM_JOINTS)
                self._drawn[key] = False
        text = RESIDUAL_SOME if any_part else RESIDUAL_NONE
        if self.text.content != text:
            self.text.content = text

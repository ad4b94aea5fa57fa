"""The Torques tab's time series: a residual agent's learned correction and its
hand-written cancel, per joint, over the stats window (the bars above them show one step).

Joints 1-6 only, as the tables above: the residual has no torque on the wrist's last joint.
Each chart's y axis is fitted to its own data (symmetric about zero, at least
:data:`MIN_RANGE_NM` each way), and the line above them names the controller and says what
the parts are, in words where a part is the zero correction."""

from __future__ import annotations

import numpy as np

from app.view.charts.axes import CHART_PX, empty, set_range

RESIDUAL_JOINTS = 6
"""The joints a residual acts on (J1-J6)."""
JOINT_STROKES = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
"""One colour per joint, J1 to J6."""
MIN_RANGE_NM = 0.5
"""The smallest half-range of a chart's y axis: a zero line sits in the middle of +-0.5 Nm,
not on an axis of 0 to 100."""
ZERO_NM = 1e-9
"""A part whose every value over the window is within this of zero is the zero correction."""
RESIDUAL_OFF = 'The charts follow once "Show torques" is on.'


def residual_text(controller: str, learned: str, cancel: str) -> str:
    """The line above the charts: ``learned`` and ``cancel`` each ``none``, ``zero`` or
    ``acts`` (the part is absent, all zero over the window, or non-zero)."""
    if learned == "none" and cancel == "none":
        return (f"`{controller}` adds no residual torque (`drrl` and the "
                "`drrl-nominal-*` cancels do).")  # fmt: skip
    parts = []
    if learned == "zero":
        parts.append("its learned part is the zero correction: the shipped residual adds "
                     "nothing (the cancel carries the correction; docs: the residual)")  # fmt: skip
    elif learned == "acts":
        parts.append("its learned part acts (upper chart: a level held on a joint is a "
                     "torque the model lacks, such as a payload's weight; what swings with "
                     "the arm beyond it is the policy's own)")  # fmt: skip
    else:
        parts.append("it has no learned part (upper chart empty)")
    if cancel == "none":
        parts.append("no hand-written cancel (lower chart empty)")
    else:
        parts.append("its hand-written cancel " + ("adds nothing now" if cancel == "zero"
                                                  else "acts (lower chart)"))  # fmt: skip
    return f"`{controller}`: " + "; ".join(parts) + ". Per joint, J1-J6, over the last 10 s."


def _plot(gui, title: str):
    series = ({"label": "t (s)"},
              *({"label": f"J{j + 1}", "stroke": JOINT_STROKES[j], "width": 1.2}
                for j in range(RESIDUAL_JOINTS)))  # fmt: skip
    return gui.add_uplot(empty(RESIDUAL_JOINTS), series, title=title,
                         scales={"x": {"time": False}, "y": {"range": [-MIN_RANGE_NM,
                                                                       MIN_RANGE_NM]}},
                         height=CHART_PX)  # fmt: skip


def y_range(part_nm: np.ndarray) -> list[float]:
    """A chart's y range for its data: symmetric, 10 % beyond the largest value, at least
    :data:`MIN_RANGE_NM`, rounded up to 0.5 Nm so that it changes (and is sent) seldom."""
    top = max(MIN_RANGE_NM, 1.1 * float(np.max(np.abs(part_nm))) if part_nm.size else 0.0)
    top = float(np.ceil(top / 0.5) * 0.5)
    return [-top, top]


class ResidualCharts:
    """Two charts: the learned correction (Nm) and the hand-written cancel (Nm), J1-J6; each
    empty for a controller that does not have that part, and a line that says which."""

    def __init__(self, gui):
        self.text = gui.add_markdown(RESIDUAL_OFF)
        self.learned = _plot(gui, "Learned residual per joint (Nm)")
        self.cancel = _plot(gui, "Hand-written cancel per joint (Nm)")
        self._drawn = {"learned": False, "cancel": False}

    def off(self) -> None:
        """ "Show torques" is off: the charts hold, the line says why."""
        if self.text.content != RESIDUAL_OFF:
            self.text.content = RESIDUAL_OFF

    def update(self, controller: str, t_s: np.ndarray, cancel_nm: np.ndarray,
               learned_nm: np.ndarray, span: list[float] | None) -> None:  # fmt: skip
        state = {}
        for key, plot, part in (("learned", self.learned, learned_nm),
                                ("cancel", self.cancel, cancel_nm)):  # fmt: skip
            part = np.asarray(part)[:, :RESIDUAL_JOINTS]
            ok = np.isfinite(part).all(axis=1)
            if ok.sum() >= 2:
                if span is not None:
                    set_range(plot, "x", span)
                set_range(plot, "y", y_range(part[ok]))
                plot.data = (t_s[ok], *part[ok].T)
                self._drawn[key] = True
                state[key] = "zero" if np.max(np.abs(part[ok])) <= ZERO_NM else "acts"
            else:
                if self._drawn[key]:  # no stale lines once the controller has no such part
                    plot.data = empty(RESIDUAL_JOINTS)
                    set_range(plot, "y", [-MIN_RANGE_NM, MIN_RANGE_NM])
                    self._drawn[key] = False
                state[key] = "none"
        text = residual_text(controller, state["learned"], state["cancel"])
        if self.text.content != text:
            self.text.content = text

"""The Delay tab's charts (``GET /api/network``'s data, :mod:`app.sim.network`): the sample
ages held against the configured delay, and the last packets' arrival against their send,
under a readout of both."""

from __future__ import annotations

import numpy as np

from app.sim.network import NOW_TOL_S, staircase
from app.view.charts.axes import CHART_PX, empty, set_range

LOST_ROW_S = 0.15
"""Lost packets are drawn on a row this far below the timeline's oldest send time."""


def delay_text(nw: dict) -> str:
    """The readout above the delay charts."""
    h, pk = nw["histogram"], nw["packets"]
    held_ms = h["held_mean_ms"]
    return (
        f"Held sample age, last 10 s: mean {held_ms or 0:.0f} ms; configured per-packet "
        f"delay {nw['configured']}: mean {h['configured_mean_ms']:.0f} ms "
        f"({nw['receiver']} receiver, loss {nw['loss']:.0%}).  \n"
        f"Last {nw['window_s']:g} s: {len(pk['sent_s'])} packets, {int(pk['lost'].sum())} "
        f"lost, {pk['in_flight']} in flight."
    )


class AgeHistogramChart:
    """The held ages' histogram beside the configured per-packet delay (as steps)."""

    def __init__(self, gui):
        self.plot = gui.add_uplot(
            empty(2),
            ({"label": "age (ms)"},
             {"label": "held (10 s)", "stroke": "#ff9900", "width": 1,
              "fill": "rgba(255, 153, 0, 0.3)"},
             {"label": "configured", "stroke": "#444444", "width": 1.5, "dash": [4, 3]}),
            title="Sample ages held vs the configured delay",
            scales={"x": {"time": False, "range": [0.0, 250.0]}},
            height=CHART_PX,
        )  # fmt: skip

    def update(self, histogram: dict) -> None:
        x, held, conf = staircase(histogram["edges_ms"], histogram["held"],
                                  histogram["configured"])  # fmt: skip
        # A fixed x range, changed only with the config.
        set_range(self.plot, "x", [float(x[0]), float(x[-1])])
        self.plot.data = (x, held, conf)


class PacketsChart:
    """Each packet of the last 2 s: its arrival against its send time (on the diagonal: no
    delay), still in flight above "now", the lost ones on a bottom row."""

    def __init__(self, gui):
        dots = {"show": True, "size": 4}
        self.plot = gui.add_uplot(
            empty(4),
            ({"label": "sent (s)"},
             {"label": "no delay", "stroke": "#999999", "width": 1, "dash": [2, 2]},
             {"label": "arrived", "stroke": "#1f5eea", "width": 0,
              "points": {**dots, "fill": "#1f5eea"}},
             {"label": "in flight", "stroke": "#14be5a", "width": 0,
              "points": {**dots, "fill": "#14be5a"}},
             {"label": "lost (bottom row)", "stroke": "#d62728", "width": 0,
              "points": {**dots, "fill": "#d62728"}}),
            title="Packets, last 2 s: arrival (s) against send", height=CHART_PX,
            scales={"x": {"time": False, "range": [-2.25, 0.0]},
                    "y": {"range": [-2.45 - LOST_ROW_S, 0.25]}},
        )  # fmt: skip

    def update(self, packets: dict) -> None:
        sent, arrival, lost = packets["sent_s"], packets["arrival_s"], packets["lost"]
        if len(sent) < 2:
            return
        floor = float(np.floor(sent[0] * 4) / 4)  # in steps of 0.25 s: few rescales
        top = float(np.ceil((max(0.05, float(arrival.max())) + 0.05) * 4) / 4)
        set_range(self.plot, "x", [floor, 0.0])
        set_range(self.plot, "y", [floor - LOST_ROW_S - 0.05, top])
        floor -= LOST_ROW_S
        nan = np.full(len(sent), np.nan)  # a fixed y range: NaN leaves a point out
        self.plot.data = (
            sent, sent,
            np.where(~lost & (arrival <= NOW_TOL_S), arrival, nan),
            np.where(~lost & (arrival > NOW_TOL_S), arrival, nan),
            np.where(lost, floor, nan),
        )  # fmt: skip

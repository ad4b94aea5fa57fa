"""The charts' axes (the charts themselves are drawn in tests/test_browser.py)."""

import numpy as np

from app.view.charts.axes import time_range


def test_the_time_range_covers_the_data_in_half_second_steps():
    assert time_range(np.array([3.2, 5.0, 7.9])) == [3.0, 8.0]
    assert time_range(np.array([4.0, 4.1])) == [4.0, 4.5]
    # It moves only when the data crosses a step: the range is sent twice a second at most.
    assert time_range(np.array([3.3, 7.6])) == time_range(np.array([3.4, 7.9]))
    assert time_range(np.array([0.0, 0.0])) == [0.0, 0.5]  # never a zero span


class _Handle:
    def __init__(self, **kw):
        self.__dict__.update(kw)


class _Gui:
    """What a chart asks of viser's GUI: markdown and a uPlot, as plain handles."""

    def add_markdown(self, content):
        return _Handle(content=content)

    def add_uplot(self, data, series, **kw):
        return _Handle(data=data, series=series, scales=kw.get("scales"))


def test_the_ab_chart_draws_both_errors_their_difference_and_clears_when_off():
    from app.view.charts.ab import AB_OFF, ABChart

    chart = ABChart(_Gui())
    assert [s["label"] for s in chart.plot.series][1:] == [
        "error (mm)", "compare (mm)", "compare - main (mm)"]  # fmt: skip
    t = np.arange(5) * 0.004
    e = np.array([0.010, 0.012, 0.011, 0.009, 0.010])
    ce = np.array([np.nan, 0.020, 0.010, 0.015, 0.030])  # the compare started a step later
    chart.update(t, e, ce, {"controller": "hold"}, [0.0, 0.5])
    x, a, b, d = chart.plot.data
    np.testing.assert_allclose(x, t[1:])
    np.testing.assert_allclose(d, [8.0, -1.0, 6.0, 20.0])  # compare - main, mm
    assert "hold" in chart.text.content
    chart.update(t, e, np.full(5, np.nan), None, [0.0, 0.5])  # compare turned off
    assert all(not np.any(s) for s in chart.plot.data[1:]) and chart.text.content == AB_OFF

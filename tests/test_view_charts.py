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


def test_the_residual_charts_draw_each_part_per_joint_and_clear_without_one():
    """J1-J6 (the residual's joints, as the tables), each axis fitted to its data, and a line
    that names the controller and says what each part does, the zero correction in words."""
    from app.view.charts.residual import MIN_RANGE_NM, RESIDUAL_OFF, ResidualCharts

    charts = ResidualCharts(_Gui())
    assert [s["label"] for s in charts.learned.series][1:] == [f"J{j}" for j in range(1, 7)]
    t = np.arange(4) * 0.004
    learned = np.arange(28.0).reshape(4, 7)  # the history's seven joints
    cancel = np.full((4, 7), np.nan)  # a residual without a hand-written cancel
    charts.update("drrl-sac", t, cancel, learned, [0.0, 0.5])
    x, *joints = charts.learned.data
    assert len(joints) == 6
    np.testing.assert_allclose(x, t)
    np.testing.assert_allclose(joints[2], learned[:, 2])  # J3 over time
    assert charts.learned.scales["y"]["range"] == [-29.0, 29.0]  # 1.1 x 26 Nm, up to 0.5 Nm
    assert all(not np.any(s) for s in charts.cancel.data[1:])  # nothing to draw
    text = charts.text.content
    assert "`drrl-sac`" in text and "learned part acts" in text and "no hand-written" in text
    # drrl as shipped: the learned part is zero, the cancel carries the correction.
    charts.update("drrl", t, 0.3 * np.ones((4, 7)), np.zeros((4, 7)), [0.0, 0.5])
    assert "`drrl`" in charts.text.content and "zero correction" in charts.text.content
    assert charts.learned.scales["y"]["range"] == [-MIN_RANGE_NM, MIN_RANGE_NM]  # not 0-100
    assert charts.cancel.scales["y"]["range"] == [-MIN_RANGE_NM, MIN_RANGE_NM]
    charts.update("hold", t, cancel, np.full((4, 7), np.nan), [0.0, 0.5])  # no residual now
    assert all(not np.any(s) for s in charts.learned.data[1:])
    assert charts.text.content.startswith("`hold` adds no residual torque")
    charts.off()
    assert charts.text.content == RESIDUAL_OFF


def test_the_charts_grow_with_a_larger_window_and_keep_their_size_up_to_the_base():
    from app.view.charts.axes import CHART_PX, MAX_CHART_PX, MAX_PANEL_PX, chart_px, panel_px

    assert chart_px(None) == chart_px([1280, 800]) == chart_px([1024, 700]) == CHART_PX
    assert chart_px([1920, 1080]) == CHART_PX + 126  # 0.45 of the 280 px more
    assert chart_px([3840, 2160]) == MAX_CHART_PX
    assert panel_px(None, 380) == panel_px([1280, 800], 380) == panel_px([800, 600], 380) == 380
    assert panel_px([1920, 1080], 380) == 540 and panel_px([7680, 4320], 380) == MAX_PANEL_PX

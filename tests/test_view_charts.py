"""The charts' axes (the charts themselves are drawn in tests/test_browser.py)."""

import numpy as np

from app.view.charts.axes import time_range


def test_the_time_range_covers_the_data_in_half_second_steps():
    assert time_range(np.array([3.2, 5.0, 7.9])) == [3.0, 8.0]
    assert time_range(np.array([4.0, 4.1])) == [4.0, 4.5]
    # It moves only when the data crosses a step: the range is sent twice a second at most.
    assert time_range(np.array([3.3, 7.6])) == time_range(np.array([3.4, 7.9]))
    assert time_range(np.array([0.0, 0.0])) == [0.0, 0.5]  # never a zero span

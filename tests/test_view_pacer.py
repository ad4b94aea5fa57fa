import pytest

from app.view.pacer import (
    DECIDE_EVERY_S,
    LAG_BEHIND_S,
    LAG_KEEPING_S,
    MIN_VIEW_HZ,
    VIEW_HZ,
    ViewPacer,
)

_clock = {"t": 0.0}


def _run(pacer: ViewPacer, rtfs: list[float]) -> list[float]:
    """One decision per entry, a second apart; the rate after each."""
    out = []
    for r in rtfs:
        _clock["t"] += DECIDE_EVERY_S
        out.append(1.0 / pacer.period_s(r, _clock["t"]))
    return out


def test_the_view_halves_while_the_loop_is_behind_and_climbs_back_a_step_at_a_time():
    p = ViewPacer()
    assert 1.0 / p.period_s(0.5, _clock["t"]) == VIEW_HZ  # the first call starts the clock
    hz = _run(p, [0.9, 0.9, 0.9, 0.9, 0.9])
    assert hz == [15.0, 7.5, 3.75, MIN_VIEW_HZ, MIN_VIEW_HZ]  # never below the floor
    assert _run(p, [1.0, 1.0, 0.98, 1.0]) == [3.0, 4.0, 4.0, 5.0]  # 0.98: held, not raised
    assert _run(p, [1.0] * 40)[-1] == VIEW_HZ  # and never above the ceiling


def test_decisions_come_once_a_second_and_a_paused_loop_is_not_behind():
    p = ViewPacer()
    p.period_s(0.5, 0.0)
    assert 1.0 / p.period_s(0.5, 0.5) == VIEW_HZ  # too soon to decide
    assert 1.0 / p.period_s(0.5, 1.0) == VIEW_HZ / 2
    assert 1.0 / p.period_s(0.0, 2.0) == VIEW_HZ / 2 + 1.0  # paused (0): may rise


def test_a_browser_behind_the_view_halves_it_even_while_the_loop_keeps_real_time():
    p = ViewPacer()
    p.period_s(1.0, 0.0)
    assert 1.0 / p.period_s(1.0, 1.0, lag_s=LAG_BEHIND_S + 0.1) == VIEW_HZ / 2
    assert 1.0 / p.period_s(1.0, 2.0, lag_s=LAG_BEHIND_S + 0.1) == VIEW_HZ / 4
    # Between the two marks: held; at or below the lower one: a step up again.
    mid = (LAG_BEHIND_S + LAG_KEEPING_S) / 2
    assert 1.0 / p.period_s(1.0, 3.0, lag_s=mid) == VIEW_HZ / 4
    assert 1.0 / p.period_s(1.0, 4.0, lag_s=LAG_KEEPING_S) == VIEW_HZ / 4 + 1.0
    # A paused loop with a lagging browser is behind too.
    assert 1.0 / p.period_s(0.0, 5.0, lag_s=LAG_BEHIND_S + 0.1) == (VIEW_HZ / 4 + 1.0) / 2


def test_bad_bounds_are_refused_by_name():
    with pytest.raises(ValueError, match="min_hz"):
        ViewPacer(max_hz=5.0, min_hz=10.0)

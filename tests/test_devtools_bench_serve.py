import json
import time
import types

import pytest

from app.devtools.cli import main
from app.sim.realtime import CATCH_UP_S
from drrl_core.controllers import controller_names


@pytest.mark.slow
def test_bench_serve_reports_each_controller_asked(tmp_path, capsys, monkeypatch):
    # Without the browser here (tests/test_browser.py drives the same page helpers): this
    # checks the report's form, and a headless Chromium's start-up would triple its time.
    # Five controllers of each kind (every one's build and run: tests/test_controllers.py).
    import app.devtools.bench_serve

    monkeypatch.setattr(app.devtools.bench_serve, "chromium_path", lambda: None)
    out = tmp_path / "serve.json"
    asked = ["pd", "hold", "oracle-ahead", "extrapolate", "drrl"]
    assert set(asked) <= set(controller_names())
    argv = ["bench", "--serve", "--duration", "0.2", "--json", str(out), "--controllers", *asked]
    assert main(argv) == 0
    res = json.loads(out.read_text())
    assert res == json.loads(capsys.readouterr().out)
    assert res["duration_s"] == 0.2
    assert res["browser"] is None
    assert list(res["controllers"]) == asked
    measured = [row for row in res["controllers"].values() if "error" not in row]
    assert len(measured) == len(asked)
    for row in measured:
        assert set(row) >= {"realtime_factor", "steps", "divergences", "step_cost_median_ms",
                            "min_window_realtime_factor", "view_fps", "browser_fps",
                            "view_lag_max_s"}  # fmt: skip
        # Never faster than real time on average, but a stall is made up at once: a 0.2 s
        # window may hold up to CATCH_UP_S more of steps (a new controller's first steps
        # stall the loop now and then, even after the settle).
        assert row["steps"] > 0 and 0 < row["realtime_factor"] <= 1.05 + CATCH_UP_S / 0.2
        # A run shorter than a window is one window; no browser, no painted frames.
        assert len(row["window_realtime_factors"]) == 1 and row["browser_fps"] is None
        assert row["view_lag_max_s"] == 0.0  # no browser, nothing to wait for
    for row in res["controllers"].values():
        assert "error" not in row or "could not be built" in row["error"]
    assert res["view_frames"] > 0


def test_bench_serve_refuses_a_bad_duration(capsys):
    with pytest.raises(SystemExit) as e:
        main(["bench", "--serve", "--duration", "-1"])
    assert e.value.code == 2 and "--duration" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["bench", "--serve", "--window", "0"])
    assert e.value.code == 2 and "--window" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_serve_measures_with_a_compare_follower_and_the_belief(tmp_path, monkeypatch):
    import app.devtools.bench_serve

    monkeypatch.setattr(app.devtools.bench_serve, "chromium_path", lambda: None)
    out = tmp_path / "serve.json"
    argv = ["bench", "--serve", "--duration", "0.6", "--window", "0.2", "--compare", "hold",
            "--belief", "--json", str(out)]  # fmt: skip
    import drrl_core.controllers as controllers

    monkeypatch.setattr(app.devtools.bench_serve, "controller_names", lambda: ["extrapolate"])
    assert main(argv) == 0
    res = json.loads(out.read_text())
    assert res["compare"] == "hold" and res["belief"] is True
    row = res["controllers"]["extrapolate"]
    assert row["steps"] > 0 and "compare_divergences" in row
    assert len(row["window_realtime_factors"]) == 3 and res["window_s"] == 0.2
    assert row["min_window_realtime_factor"] == min(row["window_realtime_factors"]) > 0
    assert controllers.controller_names()  # the registry itself untouched


def test_bench_serve_refuses_an_unknown_compare(capsys):
    with pytest.raises(SystemExit) as e:
        main(["bench", "--serve", "--compare", "nope"])
    assert e.value.code == 2 and "nope" in capsys.readouterr().err


class _FakeRunner:
    """A simulation whose count of published steps is ``steps_at(t)``, ``t`` seconds after
    it started, each count timed when it is read."""

    period_s = 0.004

    def __init__(self, steps_at):
        self.steps_at, self.t0 = steps_at, time.perf_counter()

    @property
    def total_steps(self) -> int:
        return self.steps_at(time.perf_counter() - self.t0)

    @property
    def steps_stamp(self) -> tuple[int, float]:
        return self.total_steps, time.perf_counter()


def _fake_playground(steps_at):
    return types.SimpleNamespace(runner=_FakeRunner(steps_at))


def test_the_measurement_waits_out_a_catch_up_after_a_controller_switch():
    """A new controller's first steps may stall the loop; the steps made up at once after
    it read 2-3x real time in a 0.2 s window. ``_settle`` returns only once a probe reads
    real time: here the fake loop runs at 3x for its first 0.4 s, then at real time."""
    from app.devtools import bench_serve

    pg = _fake_playground(lambda t: int((3 * min(t, 0.4) + max(0.0, t - 0.4)) / 0.004))
    bench_serve._settle(pg, settle_s=0.0, probe_s=0.05)
    assert time.perf_counter() - pg.runner.t0 >= 0.4  # not while it made up steps


def test_the_measurement_waits_out_a_stall_in_what_is_published():
    """A controller's build may hold the loop or its publisher: no step is published for a
    while, then the backlog all at once (956 steps in a 0.77 s window, real time 4.9, in a
    CI-like run). A probe that sees no step is a stall, not a settled loop: here nothing is
    published for the first 1.5 s (longer than a fresh reading waits), then steps at real
    time."""
    from app.devtools import bench_serve

    pg = _fake_playground(lambda t: 0 if t < 1.5 else int(t / 0.004))
    bench_serve._settle(pg, settle_s=0.0, probe_s=0.05)
    assert time.perf_counter() - pg.runner.t0 >= 1.5  # not while nothing was published

"""``drrl bench --serve``: the playground's real-time factor per controller, with a browser.

The whole server runs (simulation thread, viser, FastAPI) with one headless Chromium showing
the page, as a user would see it; each registered controller then runs for ``duration_s`` and
the simulated time it covered is divided by the wall time. ``compare`` runs an A/B compare
follower beside every controller and ``belief`` turns the belief arms and the estimator's
rollout on, so that the table can be measured with them drawn.

Each controller's run is cut into windows of ``window_s`` (5 s by default): the lecture
issue's target is the worst window, not the mean. Beside each window's real-time factor
stand the view's own frame rates: the frames the server drew (``view_fps``) and those the
browser painted (``browser_fps``); they may drop when the machine is short, the loop may not.
``view_lag_max_s`` is the most the browser's view ran behind the server (app.view.lag).
"""

from __future__ import annotations

import sys
import time
from contextlib import ExitStack, redirect_stdout

from app.devtools import free_port
from app.devtools.browser import chromium_path, open_page, page_frames, wait_for_robots
from app.web.server import Playground, ServeCfg
from drrl_core.controllers import controller_names


def run_serve_bench(
    duration_s: float = 5.0,
    controllers: tuple[str, ...] | None = None,
    browser: bool = True,
    settle_s: float = 0.5,
    compare: str | None = None,
    belief: bool = False,
    window_s: float = 5.0,
) -> dict:
    """Real-time factor of the live loop per controller (1.0 = real time; the loop never runs
    faster). Without Chromium installed, it runs with no client and says so. ``compare``: a
    compare follower's controller (A/B) beside each; ``belief``: draw the belief arms (sample
    and estimate) and the estimator's rollout."""
    if not (duration_s > 0):
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    if not (window_s > 0):
        raise ValueError(f"window_s must be positive, got {window_s}")
    if compare is not None:
        from drrl_core.controllers import get_spec

        get_spec(compare)  # names an unknown one before anything starts
    names = tuple(controllers or controller_names())
    use_browser = browser and chromium_path() is not None
    with redirect_stdout(sys.stderr):
        pg = Playground(ServeCfg(port=free_port(), viser_port=free_port()))
    results: dict[str, dict] = {}
    t_start = time.perf_counter()
    try:
        pg.start_in_thread()
        if compare is not None:
            pg.runner.apply({"compare": compare})
        if belief:
            pg.runner.set_view({"sample_arm": True, "estimate_arm": True, "rollout": True})
        with ExitStack() as stack:
            # viser prints to stdout; the benchmark's stdout is its JSON alone.
            stack.enter_context(redirect_stdout(sys.stderr))
            page = None
            if use_browser:
                # Measure only once the client really draws the scene (shaders compiled).
                page = stack.enter_context(open_page(pg.url))
                wait_for_robots(page)
                time.sleep(2.0)  # the client's first frames after the scene appears are slow
            for name in names:
                results[name] = _measure(pg, name, page, duration_s, window_s, settle_s,
                                         compare is not None)  # fmt: skip
    finally:
        with redirect_stdout(sys.stderr):
            pg.stop()
    return {
        "duration_s": duration_s,
        "window_s": window_s,
        "browser": "chromium (headless, swiftshader)" if use_browser else None,
        "view_frames": pg.runner.view_frames,
        "compare": compare,
        "belief": belief,
        "wall_s": time.perf_counter() - t_start,
        "controllers": results,
    }


def _measure(pg: Playground, name: str, page, duration_s: float, window_s: float,
             settle_s: float, with_compare: bool) -> dict:  # fmt: skip
    """One controller's row of the table: switch to it, let it settle, run ``duration_s``."""
    try:
        pg.runner.apply({"controller": name})
    except ValueError as e:  # e.g. a learned controller without its weights
        return {"error": str(e)}
    _settle(pg, settle_s)
    k0, w0 = _fresh_steps(pg)
    d0 = pg.runner.divergences
    v0, b0 = pg.runner.view_frames, page_frames(page)
    windows, lag_max_s = _windows(pg, duration_s, window_s)
    # A run too short to see a published step (a busy machine, a controller still building)
    # is extended until one shows, up to 5 s more.
    while pg.runner.total_steps == k0 and time.perf_counter() - w0 < duration_s + 5:
        time.sleep(0.02)
    k1, w1 = _fresh_steps(pg)
    d1 = pg.runner.divergences
    m = pg.runner.metrics()
    span_s = max(w1 - w0, 1e-9)  # one state read twice when no step came in duration_s + 5 s
    row = {
        "realtime_factor": _rtf(pg, (k0, w0), (k1, w1)),
        "min_window_realtime_factor": min(windows) if windows else None,
        "window_realtime_factors": windows,
        "view_fps": (pg.runner.view_frames - v0) / span_s,
        "browser_fps": None if page is None else (page_frames(page) - b0) / span_s,
        "view_lag_max_s": lag_max_s,
        "steps": k1 - k0,
        "divergences": d1 - d0,
        "step_cost_median_ms": m["step_cost_median_ms"],
        "step_cost_p99_ms": m["step_cost_p99_ms"],
    }
    if with_compare:
        row["compare_divergences"] = m["run_compare_divergences"]
    return row


CAUGHT_UP_RTF = 1.1
"""A short probe at or under this real-time factor: the loop is not making up lost steps."""


def _settle(pg: Playground, settle_s: float, probe_s: float = 0.1, timeout_s: float = 10.0):
    """Wait ``settle_s``, then until the loop no longer makes up steps at once: a new
    controller's first steps may stall the loop (its lazy set-up), and the catch-up after it
    (up to :data:`app.sim.realtime.CATCH_UP_S` of steps at once) read 2-3x real time in a
    0.2 s window."""
    time.sleep(settle_s)
    t_end = time.perf_counter() + timeout_s
    while time.perf_counter() < t_end:
        k0, w0 = _fresh_steps(pg)
        time.sleep(probe_s)
        k1, w1 = _fresh_steps(pg)
        # No step published in a probe is a stall (a build holding the loop or its
        # publisher), not a settled loop: its backlog arrived inside the next window
        # (956 steps in 0.77 s, real time 4.9, on a 4x slow day).
        if k1 > k0 and _rtf(pg, (k0, w0), (k1, w1)) <= CAUGHT_UP_RTF:
            return


LAG_SAMPLE_S = 0.1
"""How often the view's lag is read during a window."""


def _windows(pg: Playground, duration_s: float, window_s: float) -> tuple[list[float], float]:
    """The real-time factor of each whole ``window_s`` window in ``duration_s`` (a run shorter
    than one window is one window), and the largest view lag read meanwhile (seconds)."""
    n = max(1, int(duration_s / window_s + 1e-9))  # 0.6 // 0.2 is 2 in floating point
    span = duration_s / n
    out, lag_max_s = [], 0.0
    k, w = _fresh_steps(pg)
    for _ in range(n):
        t_end = time.perf_counter() + span
        while (left := t_end - time.perf_counter()) > 0:
            lag_max_s = max(lag_max_s, pg.runner.view_lag_s)
            time.sleep(min(LAG_SAMPLE_S, left))
        k1, w1 = _fresh_steps(pg)
        out.append(_rtf(pg, (k, w), (k1, w1)))
        k, w = k1, w1
    return out, lag_max_s


def _rtf(pg: Playground, start: tuple[int, float], end: tuple[int, float]) -> float:
    """Simulated over wall time between two ``(steps, wall time)`` readings (0 for one
    reading twice: nothing published between them)."""
    span_s = end[1] - start[1]
    return (end[0] - start[0]) * pg.runner.period_s / span_s if span_s > 0 else 0.0


def _fresh_steps(pg: Playground, timeout_s: float = 0.5) -> tuple[int, float]:
    """(steps, the child's time of that count) just after a new state arrived from the
    simulation process. Timed by the child (``SimClient.steps_stamp``): timed on arrival, a
    state held up in the pipe read as a burst (514 steps in a 0.55 s window, real time 3.7,
    with the other core busy)."""
    k, t_end = pg.runner.total_steps, time.perf_counter() + timeout_s
    while pg.runner.total_steps == k and time.perf_counter() < t_end:
        time.sleep(0.001)
    return pg.runner.steps_stamp

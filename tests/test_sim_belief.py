"""The agent's belief in the view: the estimator's rollout, the belief arms, their API."""

import pytest
from fastapi.testclient import TestClient

from app.devtools import free_port
from app.sim.belief import ROLLOUT_POINTS, rollout_tcp
from app.sim.runner import VIEW_DEFAULTS, LiveRunner
from app.web.server import create_app
from drrl_core.kinematics import TcpKinematics


@pytest.fixture
def runner():
    r = LiveRunner()
    yield r
    r.stop()


def test_the_kalman_rollout_is_its_own_extrapolation_and_re_anchors(runner):
    fk = TcpKinematics()
    runner.step(400)
    ctrl = runner.loop.controller
    est = ctrl.estimator
    r = rollout_tcp(ctrl, runner.snapshot().record.sample, runner.period_s, fk)
    assert r["kind"] == "kalman" and r["tcp_m"].shape == (ROLLOUT_POINTS, 3)
    assert r["anchor_step"] == est.t_step and r["target_step"] == ctrl.info.target_step
    # From the filter's state at its newest sample to exactly the estimate it acted on.
    assert r["tcp_m"][0] == pytest.approx(fk.tcp_m(est.x[:, 0]), abs=1e-12)
    assert r["tcp_m"][-1] == pytest.approx(runner.snapshot().estimate_tcp_m, abs=1e-9)
    anchors = set()
    for _ in range(30):
        runner.step(1)
        anchors.add(rollout_tcp(ctrl, runner.snapshot().record.sample, runner.period_s, fk)[
            "anchor_step"])  # fmt: skip
    assert len(anchors) > 1  # new samples arrive: the line is redrawn from a new anchor


def test_an_anchored_estimator_gives_a_curve_from_its_anchor_to_its_estimate(runner):
    fk = TcpKinematics()
    runner.apply({"controller": "drrl-nominal-lstm"})
    runner.step(400)
    ctrl = runner.loop.controller
    r = rollout_tcp(ctrl, runner.snapshot().record.sample, runner.period_s, fk)
    assert r["kind"] == "anchor" and r["anchor_step"] == ctrl.estimator._anchor_step
    assert r["tcp_m"][0] == pytest.approx(fk.tcp_m(ctrl.estimator._anchor_q), abs=1e-12)
    assert r["tcp_m"][-1] == pytest.approx(fk.tcp_m(ctrl.info.leader.q), abs=1e-12)
    assert r["anchor_step"] < r["target_step"]


def test_at_rest_there_is_no_rollout(runner):
    b = runner.belief()
    assert b["rollout_ee_m"] is None and b["estimate_q"] is None and len(b["sample_q"]) == 7


def test_view_settings_over_the_api_show_in_the_gui_and_draw_the_arms(runner, tmp_path):
    from app.view.viewer import Viewer

    viewer = Viewer(runner, port=free_port())
    try:
        with TestClient(create_app(runner, results_dir=tmp_path)) as client:
            assert client.get("/api/view").json() == {**VIEW_DEFAULTS, "window_px": None}
            r = client.put("/api/view", json={"sample_arm": True, "estimate_arm": True,
                                              "rollout": True})  # fmt: skip
            assert r.status_code == 200 and r.json()["rollout"] is True
            assert viewer.sample_arm_box.value and viewer.rollout_box.value  # the GUI follows
            client.post("/api/step", json={"n": 200})
            viewer.draw_frame()  # a frame: both belief arms posed, the rollout drawn
            assert viewer._ghost_scales.tolist() == [0.0, 1.0, 1.0]
            assert viewer.rollout_line is not None
            b = client.get("/api/belief").json()
            assert b["rollout_kind"] == "kalman" and len(b["rollout_ee_m"]) == ROLLOUT_POINTS
            assert b["anchor_step"] <= b["target_step"]
            viewer.estimate_arm_box.value = False  # the GUI, as a user
            assert client.get("/api/view").json()["estimate_arm"] is False
            viewer.rollout_box.value = False
            viewer.draw_frame()
            assert viewer._ghost_scales.tolist() == [0.0, 1.0, 0.0]
            viewer.frames = 3
            viewer.draw_frame()
            assert viewer.rollout_line is None
            for bad, msg in (({"halo": True}, "halo"), ({"rollout": 1}, "rollout"),
                             ({"window_px": [1920]}, "window_px"),
                             ({"window_px": [1920, 50]}, "window_px"),
                             ({"window_px": [1920.5, 1080]}, "window_px")):  # fmt: skip
                r = client.put("/api/view", json=bad)
                assert r.status_code == 422 and msg in str(r.json()["detail"]), r.json()
    finally:
        viewer.stop()


def test_the_charts_are_sized_for_the_window_the_page_reports(runner, tmp_path):
    from app.sim import lessons
    from app.view.charts.axes import CHART_PX
    from app.view.viewer import Viewer

    viewer = Viewer(runner, port=free_port())
    try:
        with TestClient(create_app(runner, results_dir=tmp_path)) as client:
            plots = viewer._plots
            assert {p.height for p in plots} == {CHART_PX}
            r = client.put("/api/view", json={"window_px": [1920, 1080]})
            assert r.status_code == 200 and r.json()["window_px"] == [1920, 1080]
            tall = {p.height for p in plots}
            assert len(tall) == 1 and tall.pop() > 1.5 * CHART_PX  # every chart, taller
            # A lesson sets what the view draws, not the window it is drawn in.
            lessons.start(runner, lessons.LESSONS[0].name)
            assert runner.view["window_px"] == [1920, 1080]
            client.put("/api/view", json={"window_px": [1280, 800]})
            assert {p.height for p in plots} == {CHART_PX}
    finally:
        viewer.stop()


def test_a_frame_with_every_arm_and_the_rollout_stays_cheap(runner):
    """The belief arms are posed at the view's rate from joints alone: a frame with all of
    them costs a few ms at most (the loop's 4 ms step is never waited on)."""
    import time

    from app.view.viewer import Viewer

    viewer = Viewer(runner, port=free_port())
    try:
        runner.apply({"compare": "hold"})
        runner.set_view({"sample_arm": True, "estimate_arm": True, "rollout": True})
        runner.step(100)
        viewer.draw_frame()
        t0 = time.perf_counter()
        for _ in range(20):
            viewer.draw_frame()
        per_frame_ms = (time.perf_counter() - t0) / 20 * 1000
        assert viewer._ghost_scales.tolist() == [1.0, 1.0, 1.0]
        assert per_frame_ms < 25, per_frame_ms
    finally:
        viewer.stop()

"""The playground's lessons: every setting is a valid config, and the scenes show what their
captions say."""

import pytest

from app.sim.config import LiveCfg
from app.sim.lessons import LESSONS, VARIANTS, lesson, start
from app.sim.runner import LiveRunner
from drrl_core.faults import parse_fault


@pytest.mark.parametrize("les", LESSONS, ids=lambda x: x.name)
def test_every_setting_is_a_valid_config_and_fault(les):
    assert len(les.caption) == 2 and all(les.caption)
    for v in VARIANTS:
        cfg = LiveCfg().patched(les.patch(v))
        assert cfg.controller == les.setting(v).patch["controller"]
        if les.setting(v).fault:
            parse_fault(les.setting(v).fault)
    d = les.to_dict()
    assert d["A"]["label"] != d["B"]["label"]


def test_a_lesson_names_its_whole_scene():
    """Whatever ran before, a lesson's setting looks the same."""
    busy = LiveCfg().patched({"loss": 0.5, "plant": "payload:1", "leader_mode": "figure8"})
    les = lesson("variance")
    assert busy.patched(les.patch("A")) == LiveCfg().patched(les.patch("A"))


def test_unknown_lesson_or_variant_is_refused():
    with pytest.raises(ValueError, match="unknown lesson 'nope'"):
        lesson("nope")
    with pytest.raises(ValueError, match="variant"):
        lesson("loss").setting("C")


def test_no_prediction_diverges_and_the_predictor_does_not():
    """The caption: pd diverges and is reset, hold never; hold's mean error is the higher
    (pd's resets restart it on the leader); the sample is 200-240 ms old."""
    les = lesson("no-prediction")
    resets, err, age = {}, {}, {}
    for v in VARIANTS:
        runner = LiveRunner(LiveCfg().patched(les.patch(v)))
        runner.step(1500)  # 6 s
        resets[v] = runner.resets.run
        m = runner.metrics()
        err[v], age[v] = m["mean_error_m"], m["mean_sample_age_ms"]
    assert resets["A"] >= 2 and resets["B"] == 0
    assert err["B"] > err["A"], err
    assert 200.0 <= age["B"] <= 244.0, age


def test_the_variance_lesson_shows_the_newest_sample_is_younger_not_the_held_one():
    """The caption's numbers: the held sample is about 140 ms old in both; the newest
    received about 139 against 75 ms; the error less than half."""
    les = lesson("variance")
    m = {}
    for v in VARIANTS:
        runner = LiveRunner(LiveCfg().patched(les.patch(v)))
        runner.step(1500)  # 6 s
        m[v] = runner.metrics()
    assert abs(m["A"]["mean_sample_age_ms"] - m["B"]["mean_sample_age_ms"]) < 6.0, m
    assert 130.0 < m["A"]["mean_newest_age_ms"] < 145.0, m["A"]
    assert 60.0 < m["B"]["mean_newest_age_ms"] < 90.0, m["B"]
    assert m["B"]["mean_error_m"] < 0.5 * m["A"]["mean_error_m"], m


def test_the_api_lists_and_starts_lessons_and_refuses_unknown_ones(tmp_path):
    from fastapi.testclient import TestClient

    from app.web.server import create_app

    runner = LiveRunner()
    try:
        with TestClient(create_app(runner, viser_port=18081, results_dir=tmp_path)) as c:
            listed = c.get("/api/lessons").json()
            assert [x["name"] for x in listed] == [les.name for les in LESSONS]
            r = c.post("/api/lesson", json={"name": "outage", "variant": "B"})
            assert r.status_code == 200, r.text
            body = r.json()
            assert body["label"] == "drrl-nominal" and body["fault"]["kind"] == "outage"
            cfg = c.get("/api/config").json()
            assert cfg["controller"] == "drrl-nominal" and cfg["delay"] == "paper-low"
            assert len(runner.injected_faults) == 1
            before = c.get("/api/config").json()
            bad = c.post("/api/lesson", json={"name": "nope"})
            assert bad.status_code == 422 and "unknown lesson 'nope'" in bad.text
            assert c.post("/api/lesson", json={"name": "loss", "variant": "C"}).status_code == 422
            assert c.get("/api/config").json() == before  # untouched
    finally:
        runner.stop()


def test_which_variant_runs_is_read_from_the_config():
    """in_force: the variant whose whole patch the config holds; none once a field it names
    has changed (or for a lesson never shown)."""
    from app.sim.lessons import in_force

    runner = LiveRunner(LiveCfg())
    try:
        les = lesson("loss")
        assert in_force(les, runner.cfg) is None
        start(runner, "loss", "B")
        assert in_force(les, runner.cfg) == "B"
        assert in_force(lesson("variance"), runner.cfg) is None
        start(runner, "loss", "A")
        assert in_force(les, runner.cfg) == "A"
        runner.apply({"loss": 0.2})  # the class moved a slider since
        assert in_force(les, runner.cfg) is None
    finally:
        runner.stop()


def test_a_lesson_turns_on_the_views_its_caption_names():
    """The green arm is the estimate arm, "Show torques" the Torques tab: a caption that
    names one shows it, and a lesson that does not turns it off."""
    for les in LESSONS:
        runner = LiveRunner(LiveCfg())
        runner.set_view({"estimate_arm": True, "torques": True})  # left on by what ran before
        start(runner, les.name, "A")
        caption = " ".join(les.caption)
        assert runner.view["estimate_arm"] is ("green arm" in caption), les.name
        assert runner.view["torques"] is ("Show torques" in caption), les.name


def test_the_loss_lesson_shows_what_its_caption_says():
    """About 3 ms more sample age at 30 % loss, and the lost packets in the timeline."""
    les = lesson("loss")
    ages, lost = {}, {}
    for v in VARIANTS:
        runner = LiveRunner(LiveCfg().patched(les.patch(v)))
        runner.step(1000)  # 4 s
        ages[v] = runner.metrics()["mean_sample_age_ms"]
        lost[v] = float(runner.network()["packets"]["lost"].mean())
    assert 1.0 < ages["B"] - ages["A"] < 6.0, ages
    assert lost["A"] == 0.0 and 0.2 < lost["B"] < 0.4, lost


def _torque_parts(les_name: str) -> tuple[float, float]:
    """Mean |learned| and |cancel| (Nm, joints 1-6) of a lesson's B side, 2 s to 4 s."""
    import numpy as np

    runner = LiveRunner(LiveCfg().patched(lesson(les_name).patch("B")))
    runner.step(500)
    learned, cancel = [], []
    for _ in range(20):
        runner.step(25)
        torque = runner.snapshot().torque_nm
        learned.append(np.abs(torque["learned"][:6]).mean())
        cancel.append(np.abs(torque["cancel"][:6]).mean())
    return float(np.mean(learned)), float(np.mean(cancel))


def test_the_residual_lessons_show_the_torques_their_captions_name():
    """Payload and friction: the cancel carries the correction, the learned part is zero
    (the shipped student is the zero correction: README, "Training")."""
    learned, cancel = _torque_parts("payload")
    assert cancel > 1.0 and learned == 0.0, (learned, cancel)
    learned, cancel = _torque_parts("friction")
    assert cancel > 0.1 and learned == 0.0, (learned, cancel)


def test_the_misread_lesson_shows_the_gated_cancel_below_drrls_cancel():
    """On `tilt:3` the adaptive cancel's misreading costs millimetres that the gated cancel
    does not (the room tables: 12.9 against 5.0 mm over 50 s), from 3 s to 5 s (0.48 of
    it there, 0.43 from 3 s to 8 s)."""
    import numpy as np

    err = {}
    for v in VARIANTS:
        runner = LiveRunner(LiveCfg().patched(lesson("misread").patch(v)))
        runner.step(750)
        e = []
        for _ in range(20):
            runner.step(25)
            e.append(runner.snapshot().record.error_m)
        err[v] = float(np.mean(e))
    assert err["B"] < 0.7 * err["A"], err


def test_the_learned_lesson_shows_a_learned_torque_and_less_sag():
    """drrl-paper's learned part acts (the caption: J4 near the payload's +4.3 Nm; the
    learned-torque table reads +4.30 over 50 s), and the follower sags less than with no
    residual (22 against 38 mm over 50 s), here from 2 s to 6 s."""
    import numpy as np

    err, j4 = {}, {}
    for v in VARIANTS:
        runner = LiveRunner(LiveCfg().patched(lesson("learned").patch(v)))
        runner.step(500)
        e, t4 = [], []
        for _ in range(40):
            runner.step(25)
            snap = runner.snapshot()
            e.append(snap.record.error_m)
            t4.append(snap.torque_nm["learned"][3] if "learned" in snap.torque_nm else 0.0)
        err[v], j4[v] = float(np.mean(e)), float(np.mean(t4))
    assert j4["A"] == 0.0 and j4["B"] > 2.0, (j4, err)
    assert err["B"] < 0.8 * err["A"], err

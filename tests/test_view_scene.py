"""The 3D view's pure parts, without a viser server."""

import numpy as np
import pytest

from app.view.scene import (
    FOLLOWER_RGBA,
    LEADER_RGBA,
    SEPARATION_M,
    ScenePose,
    base_offsets_m,
    qpos_index,
    scene_model,
    slider_range,
    stats_text,
    trail_segments,
)
from drrl_core import panda


def test_scene_model_tints_the_two_arms_apart():
    m = scene_model()
    names = [m.body(m.geom_bodyid[g]).name for g in range(m.ngeom)]
    rgba = m.geom_rgba
    leader = [g for g, n in enumerate(names) if n.startswith(panda.LEADER_PREFIX)]
    follower = [g for g, n in enumerate(names) if n.startswith(panda.FOLLOWER_PREFIX)]
    assert any(np.allclose(rgba[g], LEADER_RGBA) for g in leader)
    assert any(np.allclose(rgba[g], FOLLOWER_RGBA) for g in follower)
    assert not any(np.allclose(rgba[g], FOLLOWER_RGBA) for g in leader)
    li, fi = qpos_index(m, panda.LEADER_PREFIX), qpos_index(m, panda.FOLLOWER_PREFIX)
    assert len(li) == len(fi) == 7 and not set(li) & set(fi)


def test_pose_puts_the_bases_side_by_side_or_together():
    lb, fb = base_offsets_m(False)
    assert lb[1] == pytest.approx(SEPARATION_M / 2) and fb[1] == pytest.approx(-SEPARATION_M / 2)
    assert all((b == 0).all() for b in base_offsets_m(True))
    pose = ScenePose()
    base = (pose.model.body("leader_base").id, pose.model.body("follower_base").id)
    q = panda.HOME_Q_RAD
    pose.pose(q, q, overlay=False)
    assert pose.data.xpos[base[0]][:2] == pytest.approx(lb[:2])
    assert pose.data.xpos[base[1]][:2] == pytest.approx(fb[:2])
    pose.pose(q, q, overlay=True)
    assert pose.data.xpos[base[0]] == pytest.approx(pose.data.xpos[base[1]])


def test_trails_sliders_and_the_readout():
    segs = trail_segments([[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    assert segs.shape == (2, 2, 3) and segs.dtype == np.float32
    assert segs[1].tolist() == [[1, 0, 0], [1, 1, 0]]
    assert slider_range((40.0, 240.4), 1000.0) == (40, 240)
    assert slider_range((900.0, 5000.0), 1000.0) == (900, 1000)
    assert slider_range(None, 1000.0) == (0, 0)
    empty = {"realtime_factor": 0.0, "paused": True, "samples": 0, "t": 0.0,
             "mean_error_m": None, "last_divergence": None, "divergences": 0}  # fmt: skip
    full = {**empty, "paused": False, "realtime_factor": 0.5, "samples": 2500, "window_s": 10,
            "mean_error_m": 0.01, "p95_error_m": 0.02, "mean_sample_age_ms": 140.0,
            "divergences": 4, "run_divergences": 1,
            "last_divergence": {"t": 3.0, "controller": "pd",
                                "reason": "mean error above 1 m"}}  # fmt: skip
    a = stats_text(empty, 0.0, 0.0, "")
    b = stats_text(full, 0.012, 150.0, "speed must be in [0.05, 3.0]")
    # Always six lines: a readout that changes height moves the controls under the pointer.
    ab_metrics = {**full, "compare": "hold", "compare_mean_error_m": 0.1,
                  "compare_p95_error_m": 0.2, "run_compare_divergences": 2}  # fmt: skip
    ab = stats_text(ab_metrics, 0.012, 150.0, "")
    assert len(a.split("  \n")) == len(b.split("  \n")) == len(ab.split("  \n")) == 6
    assert "compare: off" in b and "compare (hold): mean 100.0 mm" in ab and "resets 2" in ab
    # The first line names the controller that drives the follower.
    named = stats_text({**full, "controller": "drrl"}, 0.012, 150.0, "")
    assert named.startswith("**t** 0.0 s · drrl · ") and len(named.split("  \n")) == 6
    assert "paused" in a and "slower than real time" in b and "12.0 mm" in b
    assert "resets after divergence (this run): 1" in b and "refused: speed" in b
    # A new run (a change or a reset) shows none, whatever happened before it.
    c = stats_text({**full, "run_divergences": 0}, 0.012, 150.0, "")
    assert "(this run): 0" in c and "mean error above 1 m" not in c
    # In a replay, the replay's own clock (the loop's runs on from where it started it).
    r = stats_text({**full, "t": 75.0, "replay_t_s": 2.5}, 0.012, 150.0, "")
    assert r.startswith("**replay t** 2.5 s") and "75.0" not in r
    assert len(r.split("  \n")) == 6


def test_the_delay_preset_hint_gives_each_paper_range():
    from app.view.scene import preset_hint

    hint = preset_hint()
    assert "paper-var = U(40, 240) ms" in hint and "paper-low = U(120, 160) ms" in hint
    assert "paper-high = U(200, 240) ms" in hint and "none" in hint


def test_torque_bars_show_each_part_against_its_scale():
    from app.view.scene import BAR_CELLS, torque_text

    lim = np.array([87.0] * 4 + [12.0] * 3)
    torque = {"nominal": np.array([87.0, -43.5, 0, 0, 6.0, 0, 0]), "residual": np.full(7, 0.25),
              "total": np.zeros(7), "bound": np.array([0.5] * 6 + [0.0])}  # fmt: skip

    def table_rows(text: str, title: str) -> list[list[str]]:
        """The body rows of the table under ``title``, split into cells."""
        block = text.split(title, 1)[1].split("\n\n")[1].split("\n")
        assert block[1].startswith("|---")
        return [[c.strip() for c in r.strip("|").split("|")] for r in block[2:]]

    text = torque_text(torque, None, lim)
    nominal = table_rows(text, "**nominal torque**")
    assert len(nominal) == 7 and nominal[0][0] == "J1"  # a row per joint
    assert nominal[0][1] == f"`{chr(0x2588) * BAR_CELLS}`" and nominal[0][2] == "+87.0 / 87 Nm"
    assert nominal[1][1] == "`" + "\u2588" * 5 + "\u2591" * 5 + "`"  # half of the limit
    residual = table_rows(text, "**residual**")
    assert [r[0] for r in residual] == [f"J{j}" for j in range(1, 7)]  # J7 has no residual
    assert residual[0][2] == "+0.25 / 0.5" and len(residual[0]) == 3
    g = torque_text(
        {**torque, "bound": None}, {"kp": np.full(7, 900.0), "kd": np.full(7, 60.0)}, lim
    )
    assert table_rows(g, "**nominal torque**")[0][3:] == ["900", "60"] and "residual" not in g
    assert torque_text(None, None, lim) == "torques: -"
    # A residual with a hand-written cancel under a learned correction shows both apart.
    split = {**torque, "learned": np.array([0.1, -0.2, 0, 0, 0, 0, 0]),
             "cancel": np.array([0.15, 0.45, 0, 0, 0, 0, 0]),
             "learned_bound": np.array([4.0] * 6 + [0.0])}  # fmt: skip
    rows = table_rows(torque_text(split, None, lim), "**residual**")
    assert rows[0][3:] == ["+0.15", "+0.10 / 4"] and rows[1][3:] == ["+0.45", "-0.20 / 4"]


def test_ghost_arms_are_light_hulls_posed_like_the_scene_arms():
    from app.view.scene import GHOST_BODIES, GhostPoser, ScenePose, ghost_meshes

    pose = ScenePose()
    meshes = ghost_meshes(pose.model)
    assert [m[0] for m in meshes] == list(GHOST_BODIES)
    for _, verts, faces in meshes:
        assert verts.dtype == np.float32 and faces.max() < len(verts)
        assert 4 <= len(faces) < 3000  # a hull: far fewer faces than the STL meshes
    # Posed from joints alone, each link lands where the scene's leader link is.
    q = panda.HOME_Q_RAD + 0.1
    pose.pose(q, q, overlay=False)
    lb, _ = base_offsets_m(False)
    pos, quat = GhostPoser().poses(q, lb)
    for i, name in enumerate(GHOST_BODIES):
        b = pose.model.body(f"{panda.LEADER_PREFIX}{name}").id
        assert pos[i] == pytest.approx(pose.data.xpos[b], abs=1e-9)
        assert abs(np.dot(quat[i], pose.data.xquat[b])) == pytest.approx(1.0, abs=1e-9)

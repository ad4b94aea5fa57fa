"""Follower plants (drrl_core/plants/): specs, the model they build, their run-time
effects, and that the agent's model never changes with them."""

import mujoco
import numpy as np
import pytest

from drrl_core import evaluate, panda, plants
from drrl_core.channel import parse_delay
from drrl_core.loop import LoopCfg
from drrl_core.plants import PlantSpecError, parse_plant


@pytest.mark.parametrize(
    "spec, message",
    [
        ("payload", "expected payload:KG"),
        ("mass:x", "not a number"),
        ("mass:nan", "not finite"),
        ("payload:5", "payload must be in [0, 3] kg"),
        ("friction:1+friction:2", "friction given more than once"),
        ("random:mass:1.2:0.9", "must not exceed"),
        ("random:mass:0.9", "expected random:mass:LO:HI"),
        ("wind:3", "unknown plant"),
        ("nominal+", "empty term"),
        ("", "non-empty"),
    ],
)
def test_bad_specs_name_the_problem(spec, message):
    with pytest.raises(PlantSpecError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_plant(spec)


def test_specs_compose_and_the_named_preset_expands():
    p = parse_plant("payload:0.5+mass:1.2+torque-lag:5").draw()
    assert (p.payload_kg, p.mass_scale, p.torque_lag_ms) == (0.5, 1.2, 5.0)
    assert parse_plant("nominal").nominal and parse_plant("nominal").text == "nominal"
    s2r = parse_plant("sim2real")
    assert s2r.draw() == parse_plant(plants.SIM2REAL_TEXT).draw() and s2r.text == "sim2real"
    assert parse_plant(s2r) is s2r  # idempotent
    r = parse_plant("random:payload:0:1+random:friction:0.5:2")
    assert r.randomised
    a, b = r.draw(np.random.default_rng(1)), r.draw(np.random.default_rng(2))
    assert a != b and 0 <= a.payload_kg <= 1 and 0.5 <= a.friction_scale <= 2
    assert r.draw(np.random.default_rng(1)) == a


def test_the_follower_model_carries_the_structural_changes():
    base = panda.arm_model(panda.PandaCfg(visual_meshes=False))
    m = plants.follower_spec(parse_plant("mass:1.2+friction:2+damping:3").draw(), 0.001).compile()
    moving = slice(2, None)  # world and the fixed base keep theirs
    np.testing.assert_allclose(m.body_mass[moving], 1.2 * base.body_mass[moving])
    np.testing.assert_allclose(m.body_inertia[moving], 1.2 * base.body_inertia[moving])
    np.testing.assert_allclose(m.dof_frictionloss, 2 * base.dof_frictionloss)
    np.testing.assert_allclose(m.dof_damping, 6 * base.dof_damping)  # friction x damping
    p = plants.follower_spec(parse_plant("payload:0.7").draw(), 0.001).compile()
    assert p.body_mass.sum() == pytest.approx(base.body_mass.sum() + 0.7)
    assert p.body("payload").mass[0] == pytest.approx(0.7)


def _run(plant: str, steps: int = 400, controller: str = "oracle-ahead", seed: int = 0):
    paths = evaluate.PathCache()
    path = paths.get("lissajous", 0, steps, 0.004)[0]
    cfg = LoopCfg(delay=parse_delay("paper-var"), plant=plant)
    return evaluate.simulate(controller, cfg, path, steps, seed)


def test_the_nominal_plant_is_the_loop_of_before_and_a_payload_costs_error():
    nominal = _run("nominal")
    again = _run("payload:0")  # a zero payload is the nominal plant
    np.testing.assert_array_equal(nominal.trace.error_m, again.trace.error_m)
    heavy = _run("payload:1.5")
    assert heavy.metrics["mean_m"] > 2 * nominal.metrics["mean_m"]


def test_run_time_effects_are_seeded_and_act_where_they_should():
    noisy = _run("sensor-noise:0.002", seed=3)
    np.testing.assert_array_equal(
        noisy.trace.error_m, _run("sensor-noise:0.002", seed=3).trace.error_m
    )
    assert not np.array_equal(noisy.trace.error_m, _run("sensor-noise:0.002", seed=4).trace.error_m)
    assert noisy.metrics["mean_m"] > _run("nominal").metrics["mean_m"]
    # A first-order lag: a step of the command reaches 1 - e^-1 of itself after one time
    # constant (5 ms = five 1 ms physics steps).
    fx = plants.PlantEffects(parse_plant("torque-lag:5").draw(), 0.001, 0, 7)
    fx.reset(np.zeros(7))
    out = [fx.actuate(np.ones(7))[0] for _ in range(5)]
    assert out[-1] == pytest.approx(1 - np.exp(-1.0))
    assert np.all(np.diff(out) > 0)


def test_results_record_the_plant_of_every_run(tmp_path):
    cfg = evaluate.EvalCfg(controllers=("oracle-ahead",), delays=("paper-var",), seeds=(0,),
                           duration_s=0.4, plants=("nominal", "payload:0.5"))  # fmt: skip
    out = evaluate.run_eval(cfg)
    assert [r["plant"] for r in out.results["runs"]] == ["nominal", "payload:0.5"]
    assert [r["plant"] for r in out.results["summary"]] == ["nominal", "payload:0.5"]
    assert out.results["protocol"]["plants"] == ["nominal", "payload:0.5"]
    md = evaluate.results_markdown(out.results)
    assert md.splitlines()[0].startswith("| controller | delay | plant | receiver |")
    assert "| oracle-ahead | paper-var | payload:0.5 |" in md


# The kinds outside the adaptive cancel's basis (the residual's issue).


@pytest.mark.parametrize(
    "spec, message",
    [
        ("tilt:20", "tilt must be in [0, 15] deg"),
        ("links:0.2", "expected links:FRAC:SEED"),
        ("links:0.2:1.5", "seed must be a whole number"),
        ("joint-friction:1:3", "joint-friction must be in [0, 0.9]"),
        ("gaz-friction:1:2", "expected gaz-friction[:SCALE]"),
        ("gaz-friction+friction:2", "does not combine with friction"),
        ("ripple:0.3", "expected ripple:NM:PER_RAD"),
        ("random:ripple:0:1", "expected random:ripple:LO:HI:PER_RAD"),
        ("pickup:1", "expected pickup:KG:T_S"),
        ("pickup:4:1", "pickup must be in [0, 3] kg"),
    ],
)
def test_bad_specs_of_the_new_kinds_name_the_problem(spec, message):
    with pytest.raises(PlantSpecError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_plant(spec)


def test_the_new_kinds_parse_draw_and_compose():
    p = parse_plant("tilt:3:90+links:0.1:7+ripple:0.2:32+pickup:1:20").draw()
    assert (p.tilt_deg, p.tilt_azimuth_deg, p.links_frac, p.links_seed) == (3.0, 90.0, 0.1, 7)
    assert (p.ripple_nm, p.ripple_per_rad, p.pickup_kg, p.pickup_t_s) == (0.2, 32.0, 1.0, 20.0)
    assert parse_plant("tilt:2").draw().tilt_azimuth_deg == 0.0
    assert parse_plant("gaz-friction").draw().gaz_friction_scale == 1.0
    hard = parse_plant("sim2real-hard")
    assert hard.draw() == parse_plant(plants.SIM2REAL_HARD_TEXT).draw()
    assert not hard.randomised and hard.text == "sim2real-hard"
    # A random term draws its first argument, and the seeds and optional ones left out.
    r = parse_plant("random:links:0:0.2+random:tilt:1:3")
    assert r.randomised
    a, b = r.draw(np.random.default_rng(1)), r.draw(np.random.default_rng(2))
    assert a.links_seed != b.links_seed and a.tilt_azimuth_deg != b.tilt_azimuth_deg
    assert 0 <= a.links_frac <= 0.2 and 1 <= a.tilt_deg <= 3
    assert r.draw(np.random.default_rng(1)) == a
    fixed = parse_plant("random:links:0:0.2:5").draw(np.random.default_rng(3))
    assert fixed.links_seed == 5
    # A pickup folds into the payload from its time on.
    assert (p.payload_at(19.9), p.payload_at(20.0)) == (0.0, 1.0)
    assert (
        p.at(25.0).payload_kg == 1.0 and p.at(25.0).pickup_kg == 0.0 and p.at(5.0).payload_kg == 0
    )


def _gravity_torque(model):
    d = mujoco.MjData(model)
    d.qpos[:] = Q0
    mujoco.mj_inverse(model, d)
    return d.qfrc_inverse.copy()


Q0 = np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.7])


def test_a_tilted_base_loads_joint_one_which_the_level_model_never_does():
    level = plants.follower_spec(parse_plant("nominal").draw(), 0.001).compile()
    tilted = plants.follower_spec(parse_plant("tilt:3:45").draw(), 0.001).compile()
    g = tilted.opt.gravity
    assert np.linalg.norm(g) == pytest.approx(9.81)
    assert np.degrees(np.arccos(-g[2] / 9.81)) == pytest.approx(3.0)
    assert g[0] == pytest.approx(g[1]) and g[0] > 0  # toward 45 degrees azimuth
    assert abs(_gravity_torque(level)[0]) < 1e-9  # joint 1's axis is vertical
    # The load depends on where the arm reaches against the tilt; at its worst it is Nm.
    specs = [plants.follower_spec(parse_plant(f"tilt:3:{az}").draw(), 0.001) for az in (0, 90)]
    loads = [_gravity_torque(s.compile())[0] for s in specs]
    assert max(abs(v) for v in loads) > 0.5


def test_links_and_joint_friction_perturb_each_part_independently_within_their_bound():
    base = panda.arm_model(panda.PandaCfg(visual_meshes=False))
    m = plants.follower_spec(parse_plant("links:0.2:1").draw(), 0.001).compile()
    moving = slice(2, None)
    ratio = m.body_mass[moving] / base.body_mass[moving]
    assert np.all(np.abs(ratio - 1) <= 0.2) and np.ptp(ratio) > 0.05  # not one scale
    com = m.body_ipos[moving] / np.where(base.body_ipos[moving] == 0, 1, base.body_ipos[moving])
    assert np.all(np.abs(com[base.body_ipos[moving] != 0] - 1) <= 0.2 + 1e-12)
    again = plants.follower_spec(parse_plant("links:0.2:1").draw(), 0.001).compile()
    other = plants.follower_spec(parse_plant("links:0.2:2").draw(), 0.001).compile()
    np.testing.assert_array_equal(again.body_mass, m.body_mass)
    assert not np.array_equal(other.body_mass, m.body_mass)
    f = plants.follower_spec(parse_plant("joint-friction:0.5:1").draw(), 0.001).compile()
    fr = f.dof_frictionloss / base.dof_frictionloss
    assert np.all(np.abs(fr - 1) <= 0.5) and np.ptp(fr) > 0.1


def test_gaz_friction_is_the_published_sigmoid_on_joints_one_to_six():
    m = plants.follower_spec(parse_plant("gaz-friction").draw(), 0.001).compile()
    np.testing.assert_array_equal(m.dof_frictionloss[:6], 0.0)
    np.testing.assert_array_equal(m.dof_damping[:6], 0.0)
    assert m.dof_frictionloss[6] == pytest.approx(panda.COULOMB_FRICTION_NM[6])
    f = plants.gaz_friction_nm
    np.testing.assert_allclose(f(np.zeros(7)), 0.0, atol=1e-12)  # zero at rest
    # Joint 1 at +1 rad/s, by hand from phi = (0.54615, 5.1181, 0.039533):
    want = 0.54615 / (1 + np.exp(-5.1181 * 1.039533)) - 0.54615 / (1 + np.exp(-5.1181 * 0.039533))
    assert f(np.ones(7))[0] == pytest.approx(want)
    assert f(np.ones(7))[0] != pytest.approx(-f(-np.ones(7))[0], rel=1e-3)  # asymmetric
    assert f(np.ones(7))[6] == 0.0
    p = parse_plant("gaz-friction:2").draw()
    np.testing.assert_allclose(plants.state_torque_nm(p, Q0, np.ones(7)), -2 * f(np.ones(7)))


def test_the_ripple_follows_position_with_phases_from_the_run_seed():
    p = parse_plant("ripple:0.3:32").draw()
    ph = plants.ripple_phases(p.run_seed, 7)
    np.testing.assert_allclose(plants.state_torque_nm(p, Q0, np.zeros(7)),
                               0.3 * np.sin(32 * Q0 + ph))  # fmt: skip
    assert not np.allclose(plants.ripple_phases(1, 7), plants.ripple_phases(2, 7))


def test_the_loop_applies_the_state_torques_and_the_pickup_at_its_time():
    a = _run("ripple:0.5:8", steps=200, seed=1)
    b = _run("ripple:0.5:8", steps=200, seed=2)  # other phases
    base = _run("nominal", steps=200, seed=1)
    assert not np.allclose(a.trace.error_m, base.trace.error_m)
    assert not np.allclose(a.trace.error_m, b.trace.error_m)
    # Before its time a pickup is the nominal plant; after it, the payload's.
    late = _run("pickup:1.5:1.0", steps=400)  # picked up at step 250
    nominal, heavy = _run("nominal", steps=400), _run("payload:1.5", steps=400)
    # (the empty payload body carries a 1e-6 kg m^2 point inertia: within a micrometre)
    np.testing.assert_allclose(late.trace.error_m[:250], nominal.trace.error_m[:250], atol=1e-6)
    assert late.trace.error_m[300:].mean() > 2 * nominal.trace.error_m[300:].mean()
    assert late.trace.error_m[300:].mean() > 0.5 * heavy.trace.error_m[300:].mean()

"""The playground's config: a LoopCfg plus the live-only fields, changed by flat patches."""

from dataclasses import fields

import pytest

from app.sim.config import (
    DELAY_PRESETS,
    LOOP_PATCH_FIELDS,
    NATURAL_FREQ_RANGE_RAD_S,
    PATCH_FIELDS,
    LiveCfg,
)
from drrl_core.channel import PAPER_DELAYS
from drrl_core.loop import LoopCfg


@pytest.mark.parametrize(
    "patch, message",
    [
        ({"controller": "nope"}, "unknown controller"),
        ({"state_delay_ms": [300, 100]}, "must not exceed"),
        ({"state_delay_ms": [-10, 100]}, "negative"),
        ({"state_delay_ms": [float("nan"), 100]}, "finite"),
        ({"state_delay_ms": [0, 2000]}, "at most 1000"),
        ({"state_delay_ms": 5}, r"\[min, max\]"),
        ({"delay": "uniform:a:b"}, "must be a number"),
        ({"delay": "constant:2000"}, "allows up to 1000"),
        ({"delay": "paper-var", "state_delay_ms": [0, 10]}, "not both"),
        ({"obs_delay_ms": -1}, "obs_delay_ms"),
        ({"action_delay_ms": float("nan")}, "action_delay_ms"),
        ({"loss": 1.0}, "loss"),
        ({"receiver": "oldest"}, "receiver"),
        ({"leader_mode": "spiral"}, "leader_mode"),
        ({"speed": 0}, "speed"),
        ({"follower_predictor": "crystal-ball"}, "follower_predictor"),
        ({"natural_freq_rad_s": 0.0}, "natural_freq_rad_s"),
        ({"natural_freq_rad_s": float("inf")}, "natural_freq_rad_s"),
        ({"natural_freq_rad_s": NATURAL_FREQ_RANGE_RAD_S[1] + 1}, "natural_freq_rad_s"),
        ({"obs_delay_ms": "fifty"}, "bad config value"),
        ({"faults": ["outage:1:1"]}, "unknown config field"),
        ({"colour": "red"}, "unknown config field"),
    ],
)
def test_bad_patches_are_refused_naming_the_problem(patch, message):
    with pytest.raises(ValueError, match=message):
        LiveCfg().patched(patch)


def test_state_delay_range_is_a_uniform_delay_and_zero_is_none():
    cfg = LiveCfg().patched({"state_delay_ms": [100, 300]})
    assert cfg.loop.delay.text == "uniform:100:300"
    assert cfg.state_delay_ms == (100.0, 300.0) and cfg.delay_preset == "custom"
    assert LiveCfg().patched({"state_delay_ms": [0, 0]}).loop.delay.text == "none"
    assert LiveCfg(LoopCfg(delay="paper-low")).state_delay_ms == (120.0, 160.0)
    assert LiveCfg(LoopCfg(delay="constant:80")).state_delay_ms == (80.0, 80.0)
    assert LiveCfg(LoopCfg(delay="normal:100:10")).state_delay_ms is None


def test_a_patch_keeps_every_loop_field_it_does_not_name():
    base = LiveCfg(LoopCfg(follower_predictor="none", natural_freq_rad_s=40.0,
                           faults=("outage:1:0.5",)))  # fmt: skip
    new = base.patched({"obs_delay_ms": 20.0, "speed": 2.0})
    assert new.loop.follower_predictor == "none" and new.loop.natural_freq_rad_s == 40.0
    assert new.loop.faults == ("outage:1:0.5",) and new.loop.obs_delay_ms == 20.0
    assert new.speed == 2.0 and new.needs_new_loop(base)
    assert not base.patched({"speed": 2.0, "leader_mode": "drag"}).needs_new_loop(base)
    assert base.patched({"controller": "hold"}).needs_new_loop(base)
    assert base.patched({}) == base
    # The compare follower changes in place: the main loop stays.
    assert not base.patched({"compare": "hold"}).needs_new_loop(base)


def test_to_dict_is_the_flat_config_of_the_api():
    d = LiveCfg().patched({"state_delay_ms": [100, 300], "receiver": "newest"}).to_dict()
    assert d == {
        "controller": "extrapolate",
        "leader_mode": "lissajous",
        "speed": 1.0,
        "sim_speed": 1.0,
        "compare": None,
        "delay": "uniform:100:300",
        "obs_delay_ms": 50.0,
        "action_delay_ms": 50.0,
        "loss": 0.0,
        "receiver": "newest",
        "follower_predictor": "model",
        "natural_freq_rad_s": 30.0,
        "plant": "nominal",
        "faults": [],
        "state_delay_ms": (100.0, 300.0),
        "delay_preset": "custom",
    }


def test_names_come_from_their_single_sources():
    assert DELAY_PRESETS == (*PAPER_DELAYS, "none")
    assert set(LOOP_PATCH_FIELDS) <= {f.name for f in fields(LoopCfg)}
    assert set(PATCH_FIELDS) - set(LOOP_PATCH_FIELDS) == {
        "controller", "leader_mode", "speed", "sim_speed", "compare", "state_delay_ms"
    }  # fmt: skip


def test_every_plant_the_gui_names_parses_and_shows_by_its_name():
    from app.sim.config import PLANT_PRESETS

    assert {"tilt:3", "links:0.2:1", "sim2real-hard", "gaz-friction"} <= set(PLANT_PRESETS)
    for name in PLANT_PRESETS:
        cfg = LiveCfg(loop=LoopCfg(plant=name))
        assert cfg.plant_preset == name

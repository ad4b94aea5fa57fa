import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from drrl_core.evaluate import simulate
from drrl_core.loop import LoopCfg
from drrl_core.training.banks import BankCfg
from drrl_core.training.env import EpisodeCfg, TeleopEnv
from drrl_core.training.residual_task import ResidualTask


@pytest.fixture(scope="module")
def small_cfg(tmp_path_factory):
    cache = tmp_path_factory.mktemp("bank")
    bank = BankCfg(seed=1000, figure8=1, lissajous=1, cache_dir=str(cache))
    return EpisodeCfg(episode_steps=60, warmup_steps=40, bank=bank)


TASK = ResidualTask(estimator="extrapolate")


def test_env_passes_the_gymnasium_checker(small_cfg):
    env = TeleopEnv(TASK, small_cfg)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (TASK.obs_dim,)
    assert env.action_space.shape == (6,)


def test_warmup_is_not_part_of_the_episode(small_cfg):
    env = TeleopEnv(TASK, small_cfg)
    env.reset(seed=0)
    # The loop already ran the warm-up under the nominal law before the first policy step.
    assert env.loop.step_index == small_cfg.warmup_steps
    n = 0
    done = False
    while not done:
        _, r, term, trunc, _ = env.step(np.zeros(env.action_space.shape))
        assert np.isfinite(r)
        n += 1
        done = term or trunc
    assert n == small_cfg.episode_steps


def test_env_and_simulate_give_the_same_follower_trajectory(small_cfg):
    """The gym env steps the benchmark's loop, not a copy: a zero residual over the Kalman
    estimator is the ``extrapolate`` controller, and the same path, delay, receiver and
    channel seed give the same follower motion step for step."""
    env = TeleopEnv(TASK, small_cfg)
    _, ep = env.reset(seed=11)
    errors, tcp = [], []
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(6))
        errors.append(info["error_m"])
        tcp.append(info["follower_x_m"])
        done = term or trunc
    cfg = LoopCfg(delay=ep["delay"], receiver=ep["receiver"])
    n = small_cfg.warmup_steps + small_cfg.episode_steps
    res = simulate("extrapolate", cfg, env.bank.paths[ep["path"]], n, ep["channel_seed"])
    w = small_cfg.warmup_steps
    np.testing.assert_array_equal(res.trace.error_m[w:], errors)
    np.testing.assert_array_equal(res.trace.follower_x_m[w:], np.array(tcp))
    # A residual changes the motion (the comparison above could fail).
    env.reset(seed=11)
    for _ in range(20):
        *_, info = env.step(np.ones(6))
    assert info["error_m"] != errors[19]


def test_episodes_are_deterministic_for_a_seed(small_cfg):
    env = TeleopEnv(TASK, small_cfg)
    o1, i1 = env.reset(seed=5)
    o2, i2 = env.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    assert i1 == i2


def test_bad_episode_cfg_is_refused():
    with pytest.raises(ValueError, match="episode_steps"):
        EpisodeCfg(episode_steps=0)
    with pytest.raises(ValueError):
        EpisodeCfg(delays=("uniform:9:1",))


def test_episodes_run_on_the_configured_plant_and_randomised_ones_redraw(small_cfg):
    from dataclasses import replace

    from drrl_core.plants import PlantSpecError

    env = TeleopEnv(TASK, replace(small_cfg, plant="random:payload:0:1+torque-lag:2"))
    _, info_a = env.reset(seed=0)
    _, info_b = env.reset(seed=1)
    assert info_a["plant"]["torque_lag_ms"] == info_b["plant"]["torque_lag_ms"] == 2.0
    assert info_a["plant"]["payload_kg"] != info_b["plant"]["payload_kg"]
    assert env.loop.model.body("payload").mass[0] == pytest.approx(info_b["plant"]["payload_kg"])
    _, again = env.reset(seed=0)
    assert again["plant"] == info_a["plant"]  # drawn from the episode's seed
    with pytest.raises(PlantSpecError, match="unknown plant"):
        replace(small_cfg, plant="wind:3")


def test_plant_alternatives_are_drawn_per_episode_and_each_is_checked(small_cfg):
    """``A | B``: each episode runs one of them (both come up over a few seeds), the same one
    again for the same seed; a bad alternative or an empty one is refused up front."""
    from dataclasses import replace

    from drrl_core.plants import PlantSpecError

    env = TeleopEnv(TASK, replace(small_cfg, plant="nominal | payload:0.7"))
    seen = {env.reset(seed=s)[1]["plant"]["payload_kg"] for s in range(8)}
    assert seen == {0.0, 0.7}
    _, a = env.reset(seed=3)
    _, b = env.reset(seed=3)
    assert a["plant"] == b["plant"]
    with pytest.raises(PlantSpecError, match="unknown plant"):
        replace(small_cfg, plant="nominal | wind:3")
    with pytest.raises(ValueError, match="empty alternative"):
        replace(small_cfg, plant="payload:1 |")

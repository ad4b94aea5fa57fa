import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from drrl_core.envs import EpisodeCfg, PathBank, TeleopEnv
from drrl_core.residual import ResidualAgent, make_estimator


@pytest.fixture(scope="module")
def small_cfg(tmp_path_factory):
    cache = tmp_path_factory.mktemp("bank")
    return EpisodeCfg(episode_steps=60, warmup_steps=40, bank_figure8=1, bank_lissajous=1,
                      cache_dir=str(cache))  # fmt: skip


def make_agent(ctx):
    return ResidualAgent("test", make_estimator("extrapolate", ctx), ctx.nominal, ctx.dyn())


def test_bank_is_cached_and_reloaded(small_cfg):
    a = PathBank(small_cfg)
    b = PathBank(small_cfg)
    assert len(a) == 2
    np.testing.assert_allclose(a.paths[1].q, b.paths[1].q)
    assert a.paths[0].num_steps == small_cfg.path_steps


def test_env_passes_the_gymnasium_checker(small_cfg):
    env = TeleopEnv(make_agent, small_cfg)
    check_env(env, skip_render_check=True)


def test_warmup_is_not_part_of_the_episode(small_cfg):
    env = TeleopEnv(make_agent, small_cfg)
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


def test_episodes_are_deterministic_for_a_seed(small_cfg):
    env = TeleopEnv(make_agent, small_cfg)
    o1, i1 = env.reset(seed=5)
    o2, i2 = env.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    assert i1 == i2


def test_bad_episode_cfg_is_refused():
    with pytest.raises(ValueError, match="episode_steps"):
        EpisodeCfg(episode_steps=0)
    with pytest.raises(ValueError):
        EpisodeCfg(delays=("uniform:9:1",))

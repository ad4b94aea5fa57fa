"""The residual's known-answer case (drrl_core/training/known_answer.py) and the SAC options
it poses: decisions that hold over several control steps, the normalisation folded into the
exported policy, the slow actor after the critic's burn-in."""

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from drrl_core.controllers.residual_cfg import ResidualCfg
from drrl_core.policy_io import NumpyPolicy, load_policy
from drrl_core.training import known_answer as ka
from drrl_core.training.known_answer_report import report
from drrl_core.training.sac import fold_normalisation


def _small(**sac) -> ka.KnownAnswerCfg:
    cfg = ka.KnownAnswerCfg(estimator="extrapolate", episode_steps=200, validation_episodes=1)
    return replace(cfg, sac=replace(cfg.sac, **sac)) if sac else cfg


def test_the_folded_policy_reads_raw_observations_as_the_trained_one_read_normalised_ones():
    rng = np.random.default_rng(0)
    pol = NumpyPolicy([rng.normal(size=(5, 3)), rng.normal(size=(2, 5))],
                      [rng.normal(size=5), rng.normal(size=2)], 3, 2)  # fmt: skip
    mean, std = np.array([1.0, -2.0, 0.5]), np.array([0.1, 3.0, 1.0])
    folded = fold_normalisation(pol, mean, std)
    for x in rng.normal(size=(4, 3)) * 5:
        np.testing.assert_allclose(folded(x), pol((x - mean) / std), atol=1e-12)


def test_a_decision_holds_one_action_for_its_control_steps():
    cfg = _small()
    env = cfg.validation_env()
    obs, _ = env.reset(seed=3)
    start = env.loop.step_index
    obs, r, term, trunc, info = env.step(np.full(6, 0.1))
    assert info["control_steps"] == cfg.residual.decision_steps == 10
    assert env.loop.step_index - start == 10 and math.isfinite(r)
    # The deployed agent calls its policy once a decision and holds the action between.
    calls = []

    class Counting:
        def __call__(self, o):
            calls.append(1)
            return np.full(6, 0.2)

    agent = env.agent
    agent.policy, agent._constant_action = Counting(), None
    agent.reset(env.loop.data.qpos.copy())
    for _ in range(25):
        env.loop.apply(agent.act(env.loop.observe()))
    assert len(calls) == 3  # steps 0, 10, 20
    with pytest.raises(ValueError, match="decision_steps"):
        ResidualCfg(decision_steps=0)


@pytest.mark.parametrize("mismatch", [False, True])
def test_the_action_columns_of_the_observation_hold_the_agents_own_actions(mismatch):
    """ResidualCfg.action_obs_columns: after a few decisions of one action, those entries of
    the observation are that action (the last one; the mean of those in flight), and no
    other entry is."""
    cfg = _small()
    if mismatch:  # the mismatch part ends with the last action
        cfg = replace(cfg, residual=replace(cfg.residual, observe_mismatch=True))
    env = cfg.validation_env()
    env.reset(seed=3)
    action = np.linspace(-0.3, 0.4, 6)
    for _ in range(4):  # 40 control steps: more than the action delay's 12
        obs, *_ = env.step(action)
    cols = cfg.residual.action_obs_columns
    assert len(cols) == 6 * (1 + mismatch) and len(obs) == cfg.residual.obs_dim
    np.testing.assert_allclose(obs[list(cols)], np.tile(action, 1 + mismatch), atol=1e-6)
    others = np.delete(obs, list(cols))
    assert not any(
        np.allclose(others[i : i + 6], action, atol=1e-6) for i in range(len(others) - 5)
    )


def test_the_known_answers_rank_as_physics_says():
    """On the payload, the exact gravity torque beats the zero correction, the wrong sign
    loses to it, and the privileged teacher is at least as good as the static answer."""
    cfg = replace(_small(), estimator="lstm")  # (the Kalman filter's own error would hide it)
    env = cfg.validation_env()
    refs = ka.references(cfg, env, [500])
    assert refs["exact"] < 0.85 * refs["zero"] and refs["wrong-sign"] > 1.2 * refs["zero"]
    assert refs["teacher"] <= refs["exact"] * 1.05
    assert ka.gap_closed(refs["exact"], refs) == pytest.approx(1.0)
    assert ka.gap_closed(refs["zero"], refs) == pytest.approx(0.0)


def test_a_test_sized_run_writes_its_curve_references_and_a_policy_of_raw_inputs(tmp_path):
    """The trainer end to end (a budget of a few hundred decisions, far too few to learn):
    the actor stays at its zero start through the critic's burn-in, its exploration stays
    frozen, and the report gathers the seed."""
    cfg = _small(total_steps=120, net_arch=(16, 16), batch_size=16, learning_starts=16,
                 buffer_size=1000, actor_burn_in_steps=120, validate_every=60,
                 checkpoint_every=60)  # fmt: skip
    out = ka.train(replace(cfg, probe_every=40), tmp_path / "seed0", progress=False)
    # The critic's probe every 40 decisions; the actor at zero points nowhere.
    assert [p["step"] for p in out["probes"]] == [40, 80, 120]
    assert all(-1.0 <= p["critic_cos"] <= 1.0 and p["actor_ratio"] == 0.0 for p in out["probes"])
    assert set(out["references_mm"]) == {"zero", "exact", "teacher", "wrong-sign"}
    assert [p["train_wall_s"] >= 0 for p in out["curve"]] == [True, True]
    # Burn-in covered the whole run: the exported actor is still the zero correction.
    pol, _ = load_policy(tmp_path / "seed0" / "best_policy.pt", cfg.residual.obs_dim, 6)
    np.testing.assert_allclose(pol(np.ones(cfg.residual.obs_dim)), 0.0, atol=1e-9)
    assert out["best_gap_closed"] == pytest.approx(0.0, abs=1e-6)
    res = report([tmp_path / "seed0"], tmp_path / "report")
    assert res["seeds_meeting_target"] == 0
    assert (tmp_path / "report" / "curves.png").stat().st_size > 1000
    md = (tmp_path / "report" / "results.md").read_text().splitlines()
    assert md[0].startswith("| seed | zero | exact J^T m g |") and md[2].startswith("| 0 |")
    saved = json.loads((tmp_path / "report" / "results.json").read_text())
    assert saved["runs"][0]["plant"] == "payload:1.0"


def test_after_the_burn_in_the_slow_actor_moves(tmp_path):
    cfg = _small(total_steps=160, net_arch=(16, 16), batch_size=16, learning_starts=16,
                 buffer_size=1000, actor_burn_in_steps=40, actor_lr=1e-2, validate_every=160,
                 checkpoint_every=160)  # fmt: skip
    ka.train(cfg, tmp_path, progress=False)
    import torch
    from stable_baselines3 import SAC

    model = SAC.load(tmp_path / "checkpoint.zip", device="cpu")
    mu = model.actor.mu.weight.detach()
    assert torch.count_nonzero(mu) > 0  # it left its zero start
    log_std = model.actor.log_std
    np.testing.assert_allclose(log_std.bias.detach().numpy(), math.log(0.2), atol=1e-6)
    assert torch.count_nonzero(log_std.weight.detach()) == 0


class _QuadraticModel:
    """A stand-in for SB3's SAC with a known critic, Q(s, a) = -|a - u(s)|^2, whose action
    gradient at a is 2 (u - a), and an actor that plays ``share`` of the answer u = s."""

    def __init__(self, share: float, answers):
        import torch

        self.share, self.u = share, torch.as_tensor(answers)

    def actor(self, obs, deterministic=True):
        return self.share * self.u

    def critic(self, obs, a):
        q = -((a - self.u) ** 2).sum(1, keepdim=True)
        return q, q


def test_the_critic_probe_reads_a_known_critic_and_actor():
    """critic_cos is 1 where the gradient points at the answer (an actor short of it) and -1
    past it; actor_ratio is how far along the answer the actor is."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(20, 6)).astype(np.float32)
    obs = np.zeros((20, 3), np.float32)
    short = ka.critic_alignment(_QuadraticModel(0.25, u), obs, u)
    assert short["critic_cos"] == pytest.approx(1.0, abs=1e-4)
    assert short["actor_cos"] == pytest.approx(1.0, abs=1e-4)
    assert short["actor_ratio"] == pytest.approx(0.25, abs=1e-4)
    past = ka.critic_alignment(_QuadraticModel(1.5, u), obs, u)
    assert past["critic_cos"] == pytest.approx(-1.0, abs=1e-4)
    wrong = ka.critic_alignment(_QuadraticModel(-1.0, u), obs, u)
    assert wrong["actor_cos"] == pytest.approx(-1.0, abs=1e-4)
    assert wrong["critic_cos"] == pytest.approx(1.0, abs=1e-4)


def test_the_cli_refuses_what_the_known_answer_fixes():
    r = subprocess.run([sys.executable, "-m", "app.devtools.cli", "train-residual",
                        "--known-answer", "payload", "--plant", "tilt:3"],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and "--known-answer fixes its own set-up: drop --plant" in r.stderr


def test_a_bad_actor_learning_rate_is_refused_by_name():
    r = subprocess.run([sys.executable, "-m", "app.devtools.cli", "train-residual",
                        "--known-answer", "payload", "--actor-lr", "0"],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and "actor_lr must be > 0" in r.stderr


def test_a_critic_zeroed_on_the_action_has_no_action_gradient_until_it_learns_one(tmp_path):
    """SACCfg.critic_action_zero_init: dQ/da is exactly 0 at the start (critic and target);
    the test-sized run's first probe, after a few updates on data, reads a gradient again."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    from drrl_core.training.sac import zero_action_columns

    env = gym.make("Pendulum-v1")
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, device="cpu", seed=0)
    obs = torch.zeros((5, 3))
    a = torch.full((5, 1), 0.3, requires_grad=True)

    def grad(critic):
        (g,) = torch.autograd.grad(critic(obs, a)[0].sum(), a)
        return g

    assert torch.count_nonzero(grad(model.critic)) > 0  # SB3's random start has one
    zero_action_columns(model, 1, obs_columns=(2,))
    assert torch.count_nonzero(grad(model.critic)) == 0
    assert torch.count_nonzero(grad(model.critic_target)) == 0
    o = obs.clone().requires_grad_(True)
    (g_obs,) = torch.autograd.grad(model.critic(o, a)[0].sum(), o)
    assert torch.count_nonzero(g_obs[:, 2]) == 0 and torch.count_nonzero(g_obs[:, :2]) > 0
    cfg = _small(total_steps=80, net_arch=(16, 16), batch_size=16, learning_starts=16,
                 buffer_size=1000, actor_burn_in_steps=80, validate_every=80,
                 checkpoint_every=80, critic_action_zero_init=True)  # fmt: skip
    out = ka.train(replace(cfg, probe_every=40), tmp_path, progress=False)
    assert all(p["critic_cos"] != 0.0 for p in out["probes"])  # learned from the data


@pytest.mark.parametrize("from_policy", [False, True])
def test_the_warm_up_acts_with_the_policy_when_asked(tmp_path, from_policy):
    """SACCfg.warmup_from_policy: the steps before the first update explore around the zero
    start at the policy's spread (0.2 of the bound) instead of SB3's uniform actions over
    the whole bound (a spread of 0.58)."""
    from stable_baselines3.common.save_util import load_from_pkl

    cfg = _small(total_steps=40, net_arch=(16, 16), batch_size=16, learning_starts=40,
                 buffer_size=1000, validate_every=40, checkpoint_every=40,
                 warmup_from_policy=from_policy)  # fmt: skip
    ka.train(cfg, tmp_path, progress=False)
    actions = load_from_pkl(tmp_path / "replay_buffer.pkl").actions[:40].reshape(-1)
    spread = float(np.std(actions))
    assert (spread < 0.3) if from_policy else (spread > 0.45), spread


def test_a_pulse_along_the_answer_pays_only_after_the_action_delay():
    """Known answer of the loop's timing: a torque sent at one decision acts after the 50 ms
    action delay (more than the decision's 40 ms), so the state's reward of that decision
    and the next cannot see it; the following ones gain (the payload's torque helps). The
    reward shift the known-answer case stores its transitions with rests on it."""
    cfg = ka.KnownAnswerCfg(estimator="extrapolate", episode_steps=600)
    response = ka.pulse_response(cfg, cfg.validation_env(), seed=500, at=15, horizon=8)
    assert len(response) == 9
    peak = int(np.argmax(response))
    assert abs(response[0]) < 1e-9 and abs(response[1]) < 0.1 * response[peak], response
    assert 2 <= peak <= 7 and response[peak] > 0.1, response


@pytest.mark.parametrize("freeze_at", [None, 40])
def test_the_observation_statistics_stop_at_the_freeze(tmp_path, freeze_at):
    """SACCfg.normalize_freeze_steps: the running statistics take no observation after the
    freeze (one a step, and the first reset's), so that a later diverging episode cannot
    move every stored transition's inputs; without it they take every step's."""
    from stable_baselines3.common.save_util import load_from_pkl

    cfg = _small(total_steps=80, net_arch=(16, 16), batch_size=16, learning_starts=16,
                 buffer_size=1000, validate_every=80, checkpoint_every=80,
                 normalize_freeze_steps=freeze_at)  # fmt: skip
    ka.train(cfg, tmp_path, progress=False)
    count = load_from_pkl(tmp_path / "obs_normalisation.pkl").obs_rms.count
    assert count == pytest.approx(41 if freeze_at else 81, abs=0.01)


def test_a_freeze_without_normalisation_is_refused_by_name():
    with pytest.raises(ValueError, match="normalize_freeze_steps"):
        replace(_small().sac, normalize_obs=False, normalize_freeze_steps=10)

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from drrl_core import evaluate as ev
from drrl_core import panda
from drrl_core.channel import Received
from drrl_core.controllers import AgentContext, weights
from drrl_core.controllers.base import AgentInfo
from drrl_core.controllers.nominal import NominalAgent
from drrl_core.controllers.residual import (
    BC_SCALE_FILE,
    LEARNED_RESIDUAL,
    ResidualAgent,
    ResidualCfg,
    agent_dynamics,
    make_estimator,
    shipped_policy,
)
from drrl_core.estimators import LeaderEstimate
from drrl_core.leader import PathLeader
from drrl_core.loop import LoopCfg, StepRecord, TeleopLoop
from drrl_core.policy_io import NumpyPolicy, PolicyFileError, load_policy, save_policy
from drrl_core.training.banks import BankCfg
from drrl_core.training.env import EpisodeCfg
from drrl_core.training.residual import ResidualTrainCfg, RewardCfg, residual_reward, ship, train
from drrl_core.training.sac import SACCfg

N = panda.NUM_JOINTS


def test_action_bound_and_joint7():
    cfg = ResidualCfg()
    res = cfg.residual_nm(np.array([2.0, -3.0, 0.5, 0.0, 1.0, -1.0]))
    np.testing.assert_allclose(res, [1.0, -1.0, 0.5, 0.0, 1.0, -1.0, 0.0])
    with pytest.raises(ValueError, match="torque limits"):
        ResidualCfg(bound_nm=(100.0,) * 6)
    with pytest.raises(ValueError, match="6 positive"):
        ResidualCfg(bound_nm=(1.0,) * 7)


class Truth:
    def __init__(self, q):
        self.q = q

    def state(self, step):
        return self.q, np.zeros(N), np.zeros(N)


def record(lq, fq, lqd=None, fqd=None):
    z = np.zeros(N)
    s = Received(z, z, 0, 0, True)
    return StepRecord(0, 0.0, lq, z if lqd is None else lqd, z[:3], fq,
                      z if fqd is None else fqd, z[:3], 0.0, z, s, False)  # fmt: skip


def info_with(est_q):
    return AgentInfo(leader=LeaderEstimate(est_q, np.zeros(N), np.zeros(N)), target_step=13)


def test_reward_terms_by_hand():
    cfg = RewardCfg()
    q = panda.HOME_Q_RAD
    e = np.array([0.1, 0, 0, 0, 0, 0, 0])
    ed = np.array([0, 0.2, 0, 0, 0, 0, 0])
    rec = record(q + e, q, lqd=ed)
    a = np.array([1.0, 0, 0, 0, 0, 0, 0])
    r, terms = residual_reward(cfg, rec, a, info_with(q), Truth(q))
    assert terms["track"] == pytest.approx(-10 * 0.01 - 5 * 0.04)
    assert terms["reg"] == pytest.approx(-0.01 * 1 / 6)
    assert terms["joint"] == terms["track_pen"] == terms["est_pen"] == 0.0
    assert r == pytest.approx(terms["track"] + terms["reg"])
    # Every safety condition at once: 3 x rho, and the clip at -20.
    far = q.copy()
    far[0] = 3.5  # outside joint 1's range
    rec = record(q, far)
    r, terms = residual_reward(cfg, rec, a, info_with(q + 0.5), Truth(q))
    assert terms["joint"] == terms["track_pen"] == terms["est_pen"] == -5.0
    assert r == -20.0


def test_observation_layout_and_bounds():
    def make(ctx):
        return ResidualAgent("t", make_estimator("extrapolate", ctx), ctx.nominal, ctx.dyn())

    from drrl_core.controllers import AgentContext
    from drrl_core.loop import LoopCfg

    agent = make(AgentContext.for_loop(LoopCfg()))
    q0 = panda.HOME_Q_RAD
    agent.reset(q0)
    from drrl_core.controllers import AgentObservation

    s = Received(q0 + 0.01, np.zeros(N), 0, 5, True)
    agent.prepare(AgentObservation(5, s, q0, np.zeros(N)))
    o = agent.policy_observation()
    assert o.shape == (agent.rcfg.obs_dim,) and o.dtype == np.float32
    assert np.all(np.abs(o) <= 50.0)  # OBS_LIMIT: the env's observation space
    np.testing.assert_allclose(o[:N], agent.info.follower_q, atol=1e-6)  # follower q first
    np.testing.assert_allclose(o[4 * N : 5 * N], 10 * (agent.info.leader.q - agent.info.follower_q),
                               atol=1e-5)  # fmt: skip
    tau = agent.command_from_action(np.ones(6))
    assert np.all(np.abs(tau) <= panda.TORQUE_LIMIT_NM)
    np.testing.assert_allclose(agent.last_residual_nm, [1, 1, 1, 1, 1, 1, 0])
    # The history now holds this step's follower prediction.
    o2 = agent.policy_observation()
    np.testing.assert_allclose(o2[6 * N : 7 * N], agent.info.follower_q, atol=1e-6)


def test_policy_file_round_trip_and_errors(tmp_path):
    rng = np.random.default_rng(0)
    pol = NumpyPolicy([rng.normal(size=(8, 5)), rng.normal(size=(3, 8))],
                      [rng.normal(size=8), rng.normal(size=3)], 5, 3)  # fmt: skip
    f = tmp_path / "p.pt"
    save_policy(pol, f, {"seed": 1})
    back, meta = load_policy(f, 5, 3)
    x = rng.normal(size=5)
    np.testing.assert_allclose(back(x), pol(x), atol=1e-5)
    assert meta["seed"] == 1 and json.loads(f.with_suffix(".json").read_text())["obs_dim"] == 5
    with pytest.raises(PolicyFileError, match="expected"):
        load_policy(f, 6, 3)
    with pytest.raises(PolicyFileError, match="not found"):
        load_policy(tmp_path / "none.pt", 5, 3)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(PolicyFileError, match="bad.pt"):
        load_policy(bad, 5, 3)
    torch.save({"w": torch.zeros(2)}, tmp_path / "odd.pt")
    with pytest.raises(PolicyFileError, match="layout"):
        load_policy(tmp_path / "odd.pt", 5, 3)


def test_numpy_export_matches_the_sb3_actor():
    import gymnasium as gym
    from stable_baselines3 import SAC

    from drrl_core.policy_io import from_sb3_actor

    env = gym.make("Pendulum-v1")
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16, 8]}, device="cpu")
    pol = from_sb3_actor(model.actor)
    obs = np.array([0.3, -0.2, 0.5], dtype=np.float32)
    with torch.no_grad():
        ref = model.actor(torch.as_tensor(obs)[None], deterministic=True).numpy()[0]
    np.testing.assert_allclose(pol(obs), ref, atol=1e-5)


@pytest.fixture(scope="module")
def bank_cache(tmp_path_factory):
    """One solved training bank for this module's training runs (IK is their slow part)."""
    return str(tmp_path_factory.mktemp("bank-cache"))


def test_training_smoke_run_resume_and_ship(tmp_path, bank_cache):
    bank = BankCfg(seed=1000, figure8=1, lissajous=1, cache_dir=bank_cache)
    episode = EpisodeCfg(episode_steps=100, warmup_steps=20, bank=bank)
    sac = SACCfg(total_steps=300, net_arch=(16, 16), learning_starts=100, batch_size=32,
                 validate_every=150, checkpoint_every=150, buffer_size=1000)  # fmt: skip
    cfg = ResidualTrainCfg(sac=sac, episode=episode, estimator="extrapolate",
                           residual=ResidualCfg(bound_nm=(0.5,) * 6),
                           validation_episodes=1)  # fmt: skip
    out = tmp_path / "run"
    s = train(cfg, out, progress=False)
    assert s["steps"] == 300 and (out / "checkpoint.zip").is_file()
    assert (out / "best_policy.pt").is_file() and (out / "log.csv").read_text().count("\n") == 3
    # Resume continues to a larger budget from the checkpoint and its replay buffer.
    from dataclasses import replace

    s2 = train(replace(cfg, sac=replace(sac, total_steps=500)), out, resume=True, progress=False)
    assert s2["steps"] == 500
    dest, stage_file = ship(out, tmp_path / "weights" / "residual_policy.pt")
    assert stage_file.name == "residual_sac.pt"  # the SAC stage's own row, drrl-sac
    pol, meta = load_policy(dest, cfg.residual.obs_dim, cfg.residual.act_dim)
    assert meta["estimator"] == "extrapolate" and "run" in meta and "train_config" in meta
    assert meta["reward"]["lambda_p"] == 10.0
    assert meta["zero_residual_validation_return"] < 0
    # The deployed agent reads the bound it was trained with from the file's config.
    from drrl_core.controllers.residual import shipped_policy

    policy, rcfg = shipped_policy(dest)
    assert rcfg.bound_nm == (0.5,) * 6 and policy.obs_dim == rcfg.obs_dim


def test_normalised_reward_counts_the_position_error():
    from dataclasses import replace

    from drrl_core.training.residual import MISMATCH_REWARD

    q = panda.HOME_Q_RAD
    ed = np.zeros(N)
    ed[1] = 1.0  # rad/s: qd_scale_rad_s
    # 20 mm at the tool (tcp_scale_m) and 0.3 rad on joint 7, which the TCP does not show.
    e7 = np.zeros(N)
    e7[6] = 0.3
    rec = replace(record(q + e7, q, lqd=ed), leader_x_m=np.array([0.02, 0.0, 0.0]))
    res = np.array([12.0, 0, 0, 0, 0, 0, 0])  # joint 1 at its bound
    bound = (12.0, 12.0, 8.0, 8.0, 2.0, 2.0)
    r, terms = residual_reward(MISMATCH_REWARD, rec, res, info_with(q), Truth(q), 6, bound)
    assert terms["track"] == pytest.approx(-1.0 - 0.1)  # the TCP error, not joint 7's
    assert terms["reg"] == pytest.approx(-0.5 / 6)
    with pytest.raises(ValueError, match="q_scale_rad"):
        RewardCfg(q_scale_rad=0.0)
    with pytest.raises(ValueError, match="tcp_scale_m"):
        RewardCfg(tcp_scale_m=-1.0)
    # A divergence costs the floor over the horizon: ending early must not pay.
    r_div, _ = residual_reward(MISMATCH_REWARD, replace(rec, diverged=True), res, info_with(q),
                               Truth(q), 6, bound)  # fmt: skip
    assert r_div == pytest.approx(r - 20.0 * 100)


def test_designs_of_the_training_command():
    from drrl_core.controllers.residual import STUDENT_RESIDUAL
    from drrl_core.plants import parse_plant
    from drrl_core.training.residual import MISMATCH_REWARD, ROOM_TRAINING_PLANTS, TRAINING_PLANTS

    mism = ResidualTrainCfg.from_preset("cpu", seed=3)
    assert mism.design == "mismatch" and mism.sac.reward_shift_steps == 14
    assert mism.residual.observe_mismatch and not mism.residual.replay_residual
    assert mism.stage == "bc" and mism.residual == LEARNED_RESIDUAL  # the shipped file's
    assert mism.reward == MISMATCH_REWARD and mism.episode.plant == TRAINING_PLANTS
    # The room student: a torque on the adaptive cancel, trained also on the kinds it
    # cannot represent.
    room_cfg = ResidualTrainCfg.from_preset("cpu", seed=3, student="room")
    assert room_cfg.residual == STUDENT_RESIDUAL
    assert room_cfg.episode.plant == ROOM_TRAINING_PLANTS
    plain, room = room_cfg.episode.plant_choices
    assert plain == TRAINING_PLANTS
    kinds = {t.kind for t in parse_plant(room).terms}
    assert {"tilt", "links", "ripple", "joint-friction"} <= kinds
    assert not kinds & {"gaz-friction", "pickup"}  # held out of training altogether
    sac = ResidualTrainCfg.from_preset("cpu", seed=3, stage="sac")
    assert sac.episode.plant == TRAINING_PLANTS
    # Training ranges hold no evaluation seed and the validation bank no training one.
    assert mism.validation_bank.seed != mism.episode.bank.seed
    paper = ResidualTrainCfg.from_preset("cpu", seed=3, design="paper")
    assert paper.sac.reward_shift_steps == 0 and paper.residual == ResidualCfg()
    assert paper.episode.plant == "nominal" and paper.reward == RewardCfg()
    with pytest.raises(ValueError, match="design"):
        ResidualTrainCfg.from_preset("cpu", design="magic")
    with pytest.raises(ValueError, match="student must be one of"):
        ResidualTrainCfg.from_preset("cpu", student="magic")


def test_a_policy_file_without_the_new_fields_keeps_the_first_design(tmp_path):
    """The first shipped policy's .json predates the mismatch fields: it loads with Sec.
    3.2.1's observation, and a mismatch policy with its own."""
    from drrl_core.controllers.residual import MISMATCH_RESIDUAL, shipped_policy

    for rcfg, name in ((ResidualCfg(bound_nm=(0.5,) * 6), "old"), (MISMATCH_RESIDUAL, "new")):
        d = {"bound_nm": list(rcfg.bound_nm), "history_steps": rcfg.history_steps}
        if name == "new":
            d.update(observe_mismatch=True, replay_residual=False, law_friction=True)
        pol = NumpyPolicy([np.zeros((6, rcfg.obs_dim))], [np.zeros(6)], rcfg.obs_dim, 6)
        save_policy(pol, tmp_path / f"{name}.pt", {"residual": d})
        _, back = shipped_policy(tmp_path / f"{name}.pt")
        assert back.obs_dim == rcfg.obs_dim and back.observe_mismatch == (name == "new")
    assert MISMATCH_RESIDUAL.obs_dim == ResidualCfg().obs_dim + 4 * N + 1 + 6


def test_the_mismatch_observation_carries_the_innovation_block():
    from drrl_core.controllers import AgentContext, AgentObservation
    from drrl_core.controllers.residual import MISMATCH_RESIDUAL, agent_dynamics
    from drrl_core.loop import LoopCfg

    ctx = AgentContext.for_loop(LoopCfg())
    agent = ResidualAgent("t", make_estimator("extrapolate", ctx), ctx.nominal,
                          agent_dynamics(ctx, MISMATCH_RESIDUAL), MISMATCH_RESIDUAL)  # fmt: skip
    assert agent.dyn.cfg.law_friction  # built on drrl-nominal-ff's law
    q0 = panda.HOME_Q_RAD
    agent.reset(q0)
    s = Received(q0, np.zeros(N), 0, 30, True)
    agent.prepare(AgentObservation(5, s, q0, np.zeros(N)))
    agent.command_from_action(np.full(6, 0.5))
    nominal = agent.info.torque_nm["nominal"]
    agent.prepare(AgentObservation(6, s, q0, np.zeros(N)))
    o = agent.policy_observation()
    assert o.shape == (MISMATCH_RESIDUAL.obs_dim,)
    base = ResidualCfg().obs_dim
    assert o[base + 3 * N] == pytest.approx(30 / 50)  # the sample's age, scaled
    np.testing.assert_allclose(o[-6:], 0.5)  # the previous action
    # Not replayed: the predictor's window holds the nominal part of the sent torque only.
    np.testing.assert_allclose(agent._sent[-1], nominal, atol=1e-9)


def test_the_student_observes_the_cancels_torque():
    """``observe_cancel``: the observation ends with the cancel's torque on joints 1-6,
    scaled as the disturbance estimate is (so that their difference is one linear map)."""
    from drrl_core.controllers import AgentContext, AgentObservation
    from drrl_core.controllers.observation import D_HAT_SCALE_PER_NM
    from drrl_core.controllers.residual import STUDENT_RESIDUAL

    with pytest.raises(ValueError, match="observe_cancel needs cancel_bound_nm"):
        ResidualCfg(observe_cancel=True)
    rc = STUDENT_RESIDUAL
    assert rc.obs_dim == replace(rc, observe_cancel=False).obs_dim + 6
    ctx = AgentContext.for_loop(LoopCfg())
    agent = ResidualAgent("t", make_estimator("extrapolate", ctx), ctx.nominal,
                          agent_dynamics(ctx, rc), rc)  # fmt: skip
    q0 = panda.HOME_Q_RAD
    agent.reset(q0)
    agent.prepare(AgentObservation(0, Received(q0, np.zeros(N), 0, 0, True), q0, np.zeros(N)))
    agent.adaptive.theta[:] = [1.0, 0.1, 0.5, 0.2][: len(agent.adaptive.theta)]  # 1 kg, ...
    cancel = agent.cancel_nm()
    assert np.abs(cancel[:6]).max() > 0.1  # a cancel that is there to be observed
    o = agent.policy_observation()
    assert o.shape == (rc.obs_dim,)
    np.testing.assert_allclose(o[-6:], D_HAT_SCALE_PER_NM * cancel[:6], atol=1e-6)


def test_the_cancel_is_bounded_and_needs_the_mismatch_observation():
    from drrl_core.controllers import AgentContext, AgentObservation, make_controller
    from drrl_core.controllers.residual import MISMATCH_RESIDUAL
    from drrl_core.loop import LoopCfg

    with pytest.raises(ValueError, match="needs observe_mismatch"):
        ResidualCfg(cancel_bound_nm=(1.0,) * 6)
    with pytest.raises(ValueError, match="exceed the limits"):
        ResidualCfg(observe_mismatch=True, bound_nm=(1.0,) * 6, cancel_bound_nm=(86.5,) * 6)
    # drrl-nominal-dob is the mismatch residual with a zero policy: minus d_hat, clipped.
    agent = make_controller("drrl-nominal-dob", AgentContext.for_loop(LoopCfg()))
    q0 = panda.HOME_Q_RAD
    agent.reset(q0)
    agent.innovation.d_hat_nm = np.array([-20.0, 3.0, 0.0, -1.0, 0.5, -5.0, 9.0])
    agent.prepare(AgentObservation(0, Received(q0, np.zeros(N), 0, 0, True), q0, np.zeros(N)))
    agent.command_from_action(np.zeros(6))
    cb = MISMATCH_RESIDUAL.cancel_bound_nm
    np.testing.assert_allclose(agent.last_residual_nm, [cb[0], -3.0, 0.0, 1.0, -0.5, cb[5], 0.0])
    np.testing.assert_allclose(agent.last_learned_nm, 0.0)


def test_a_zero_policy_is_a_candidate_of_the_validation(tmp_path, bank_cache):
    """With ``zero_is_candidate`` a checkpoint ships only if it beats a zero correction."""
    bank = BankCfg(seed=1000, figure8=1, lissajous=1, cache_dir=bank_cache)
    episode = EpisodeCfg(episode_steps=60, warmup_steps=20, bank=bank)
    sac = SACCfg(total_steps=200, net_arch=(8, 8), learning_starts=100, batch_size=16,
                 validate_every=100, checkpoint_every=100, buffer_size=500)  # fmt: skip
    cfg = ResidualTrainCfg(sac=sac, episode=episode, estimator="extrapolate",
                           validation_episodes=1, zero_is_candidate=True)  # fmt: skip
    s = train(cfg, tmp_path / "run", progress=False)
    assert s["best_return"] >= s["zero_residual_validation_return"]
    pol, meta = load_policy(tmp_path / "run" / "best_policy.pt", cfg.residual.obs_dim, 6)
    if meta["step"] == 0:
        assert meta["baseline"] and np.all(pol(np.ones(cfg.residual.obs_dim)) == 0)


def test_the_residual_start_is_the_zero_correction(tmp_path, bank_cache):
    """Before its first update the actor of ``residual_start_log_std`` acts as a zero policy:
    its first validation scores what the zero residual scores."""
    import csv

    bank = BankCfg(seed=1000, figure8=1, lissajous=1, cache_dir=bank_cache)
    episode = EpisodeCfg(episode_steps=60, warmup_steps=20, bank=bank)
    sac = SACCfg(total_steps=100, net_arch=(8, 8), learning_starts=100, batch_size=16,
                 validate_every=100, checkpoint_every=100, buffer_size=500,
                 residual_start_log_std=-2.0)  # fmt: skip
    cfg = ResidualTrainCfg(sac=sac, episode=episode, estimator="extrapolate",
                           validation_episodes=1)  # fmt: skip
    s = train(cfg, tmp_path / "run", progress=False)
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert float(rows[0]["validation_return"]) == pytest.approx(
        s["zero_residual_validation_return"], abs=1e-3)  # fmt: skip


def test_a_non_finite_residual_falls_back_to_the_nominal_torque():
    from drrl_core.controllers import AgentContext, AgentObservation
    from drrl_core.loop import LoopCfg

    ctx = AgentContext.for_loop(LoopCfg())
    agent = ResidualAgent("t", make_estimator("extrapolate", ctx), ctx.nominal, ctx.dyn())
    q0 = panda.HOME_Q_RAD
    agent.reset(q0)
    agent.prepare(AgentObservation(0, Received(q0, np.zeros(N), 0, 0, True), q0, np.zeros(N)))
    tau = agent.command_from_action(np.array([np.nan, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(tau, agent.info.torque_nm["nominal"])
    assert np.all(agent.last_residual_nm == 0)


def test_the_law_reuses_the_bases_eq3_at_its_own_state():
    """The adaptive cancel's basis computes Eq. (3) at the law's state; the law takes that
    torque instead of computing it again, so it must be exactly what the law computes."""
    cfg = LoopCfg(plant="payload:0.5")
    ctx = AgentContext.for_loop(cfg)
    rcfg = LEARNED_RESIDUAL
    agent = ResidualAgent("t", make_estimator("extrapolate", ctx), ctx.nominal,
                          agent_dynamics(ctx, rcfg), rcfg)  # fmt: skip
    loop = TeleopLoop(cfg, agent, PathLeader(ev.PathCache().get("lissajous", 0, 400, 0.004)[0]))
    loop.reset(0)
    for _ in range(300):
        loop.step()
        info, est = agent.info, agent.info.leader
        lq = np.clip(est.q, panda.JOINT_RANGE_RAD[:, 0], panda.JOINT_RANGE_RAD[:, 1])
        fresh = NominalAgent.nominal_torque(agent, lq, est.qd, est.qdd, info.follower_q,
                                            info.follower_qd)  # fmt: skip
        np.testing.assert_array_equal(info.torque_nm["nominal"], fresh)
    # Gains given by a caller are not the law's state the basis saw: computed anew.
    assert agent.nominal_torque(lq, est.qd, est.qdd, info.follower_q, info.follower_qd,
                                kp=1.0) is not agent.adaptive.basis.base_nm  # fmt: skip


def test_a_policy_file_keeps_the_cancel_it_was_trained_on():
    """The previous student's file names neither the viscous column nor the joints read:
    it runs on the cancel it was trained with; the shipped policy names both."""
    _, old = shipped_policy(weights.shipped(BC_SCALE_FILE))
    assert not old.viscous_basis and old.cancel_joints == 7 and old.n_basis == 3
    _, new = shipped_policy()
    assert new.viscous_basis and new.cancel_joints == 6 and new.n_basis == 4
    with pytest.raises(ValueError, match="cancel_joints"):
        ResidualCfg(cancel_joints=0)


def test_a_policy_that_reads_nothing_is_run_once_not_every_step():
    """The zero correction (or any first layer of zeros) gives one action whatever the
    observation: the agent takes it without building an observation a step."""
    d = LEARNED_RESIDUAL.obs_dim
    const = NumpyPolicy([np.zeros((1, d))], [np.array([0.3])], d, 1)
    np.testing.assert_allclose(const.constant_action(), [np.tanh(0.3)])
    reads = NumpyPolicy([np.full((1, d), 1e-3)], [np.zeros(1)], d, 1)
    assert reads.constant_action() is None
    cfg = LoopCfg()
    ctx = AgentContext.for_loop(cfg)
    rcfg = LEARNED_RESIDUAL
    agent = ResidualAgent("t", make_estimator("extrapolate", ctx), ctx.nominal,
                          agent_dynamics(ctx, rcfg), rcfg, const)  # fmt: skip

    def no_observation():
        raise AssertionError("a constant policy's observation was built")

    agent.policy_observation = no_observation
    loop = TeleopLoop(cfg, agent, PathLeader(ev.PathCache().get("lissajous", 0, 250, 0.004)[0]))
    loop.reset(0)
    for _ in range(200):  # (the action's 10-step low-pass settles)
        loop.step()
    np.testing.assert_allclose(agent._last_action, [np.tanh(0.3)], rtol=1e-6)

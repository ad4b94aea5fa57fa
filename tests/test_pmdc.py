import json
import sys
from dataclasses import replace

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from drrl_core import panda
from drrl_core.channel import Received
from drrl_core.controllers import AgentContext, controller_names
from drrl_core.controllers.pmdc import PMDCCfg, load_pmdc, using
from drrl_core.dynamics import ArmDynamics
from drrl_core.estimators.sbsp import FastSBSP, SBSPFileError, SBSPNetCfg, save_sbsp
from drrl_core.evaluate import simulate
from drrl_core.loop import LoopCfg, StepRecord
from drrl_core.policy_io import NumpyPolicy, PolicyFileError, save_policy
from drrl_core.training.banks import BankCfg
from drrl_core.training.env import EpisodeCfg, TeleopEnv
from drrl_core.training.pmdc import (
    PMDCTrainCfg,
    RewardCfg,
    SBSPTrainCfg,
    pmdc_reward,
    ship,
    train_pmdc,
)
from drrl_core.training.sac import SACCfg

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from test_sbsp import NET, random_state  # noqa: E402

N = panda.NUM_JOINTS


def test_gains_stay_within_bounds():
    cfg = PMDCCfg()
    rng = np.random.default_rng(0)
    for a in [*rng.uniform(-3, 3, size=(200, 14)), np.full(14, -1.0), np.full(14, 1.0)]:
        kp, kd = cfg.gains(a)
        w = np.sqrt(kp)
        zeta = kd / (2 * w)
        assert np.all((w >= 5 - 1e-9) & (w <= 60 + 1e-9))
        assert np.all((zeta >= 0.5 - 1e-9) & (zeta <= 1.5 + 1e-9))
    kp, kd = cfg.gains(np.full(14, -1.0))
    np.testing.assert_allclose(kp, 25.0)
    np.testing.assert_allclose(kd, 5.0)  # 2 * 0.5 * 5
    kp, kd = cfg.gains(np.concatenate([np.ones(7), -np.ones(7)]))
    np.testing.assert_allclose(kp, 3600.0)
    np.testing.assert_allclose(kd, 60.0)  # 2 * 0.5 * 60
    kp, kd = cfg.gains(np.zeros(14))
    np.testing.assert_allclose(np.sqrt(kp), 32.5)
    np.testing.assert_allclose(kd, 65.0)


def test_cfg_validation():
    with pytest.raises(ValueError, match="w_range"):
        PMDCCfg(w_range_rad_s=(10.0, 5.0))
    with pytest.raises(ValueError, match="zeta_range"):
        PMDCCfg(zeta_range=(0.0, 1.0))
    with pytest.raises(ValueError, match="gain_filter"):
        PMDCCfg(gain_filter=0.0)
    with pytest.raises(ValueError, match="diverge_penalty"):
        RewardCfg(diverge_penalty=1.0)
    assert PMDCCfg.from_dict(json.loads(json.dumps(PMDCCfg().__dict__))) == PMDCCfg()
    # A policy file's block may carry the reward it was trained with: not the agent's.
    assert PMDCCfg.from_dict({"gain_filter": 0.2, "smooth_penalty": 1.0}).gain_filter == 0.2


def _record(err, diverged=False):
    z = np.zeros(N)
    return StepRecord(0, 0.0, z, z, z[:3], z, z, z[:3], err, z, Received(z, z, 0, 0, True),
                      diverged)  # fmt: skip


def test_reward():
    cfg = RewardCfg()
    z = np.zeros(14)
    assert pmdc_reward(cfg, _record(0.0), z) == 1.0
    assert pmdc_reward(cfg, _record(0.025), z) == pytest.approx(0.5)
    assert pmdc_reward(cfg, _record(0.075), z) == pytest.approx(-0.5)
    assert pmdc_reward(cfg, _record(5.0), z) == -1.0
    assert pmdc_reward(cfg, _record(0.0), np.full(14, 2.0)) == pytest.approx(1.0 - 0.25 * 4)
    assert pmdc_reward(cfg, _record(0.01, diverged=True), z) == cfg.diverge_penalty


def _model():
    return FastSBSP(random_state(seed=4), NET)


def _tiny_episode(tmp_path) -> EpisodeCfg:
    bank = BankCfg(seed=1000, figure8=1, lissajous=0, cache_dir=str(tmp_path / "cache"))
    return EpisodeCfg(episode_steps=60, warmup_steps=30, bank=bank)


def _env(model, cfg: PMDCTrainCfg) -> TeleopEnv:
    return TeleopEnv(cfg.task(model), cfg.episode)


def test_command_is_pd_with_the_policy_gains(tmp_path):
    ecfg = _tiny_episode(tmp_path)
    env = _env(_model(), PMDCTrainCfg.make(seed=1, episode=ecfg))
    env.reset(seed=3)
    agent = env.agent
    assert agent.cfg.acceleration_feedforward is False and agent.cfg.follower_predictor
    a = np.linspace(-1, 1, 14)
    beta = PMDCCfg().gain_filter
    kp, kd = PMDCCfg().gains(beta * a)  # the gains follow the filtered action
    info = agent.info
    tau = agent.command_from_action(a)
    est = info.leader
    qdd_ref = kp * (est.q - info.follower_q) + kd * (est.qd - info.follower_qd)
    want = agent.dyn.computed_torque(info.follower_q, info.follower_qd, qdd_ref)
    np.testing.assert_allclose(tau, np.clip(want, -panda.TORQUE_LIMIT_NM, panda.TORQUE_LIMIT_NM))
    np.testing.assert_allclose(agent.last_kp, kp)
    # The previous action is observed and its change priced.
    np.testing.assert_allclose(agent.policy_observation()[-14:], beta * a, rtol=1e-6)
    agent.command_from_action(np.zeros(14))
    np.testing.assert_allclose(agent.action_change, -a)
    for _ in range(200):
        agent.command_from_action(a)
    np.testing.assert_allclose(agent.gain_state, a, atol=1e-6)  # converges to the action
    np.testing.assert_allclose(agent.last_kp, PMDCCfg().gains(a)[0], rtol=1e-5)


def test_env_passes_the_gymnasium_checker(tmp_path):
    ecfg = _tiny_episode(tmp_path)
    env = _env(_model(), PMDCTrainCfg.make(seed=1, episode=ecfg))
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (PMDCCfg.obs_dim,) and np.all(np.isfinite(obs))


def _tiny_train_cfg(tmp_path, total_steps: int) -> PMDCTrainCfg:
    sac = SACCfg(total_steps=total_steps, net_arch=(16, 16), batch_size=16, learning_starts=40,
                 validate_every=50, checkpoint_every=50, buffer_size=2000)  # fmt: skip
    return PMDCTrainCfg.make(
        seed=2,
        net=SBSPNetCfg(window_steps=2, hidden=(8, 8), members=2),
        sbsp=SBSPTrainCfg(updates=10, batch=32),
        sac=sac,
        episode=_tiny_episode(tmp_path),
        validation_episodes=1,
    )


def test_training_smoke_checkpoint_resume_and_ship(tmp_path):
    out = tmp_path / "run"
    s1 = train_pmdc(_tiny_train_cfg(tmp_path, 100), out, progress=False)
    assert s1["steps"] == 100
    for f in ("pmdc_sbsp.pt", "pmdc_sbsp.json", "pmdc_policy.pt", "pmdc_policy.json",
              "checkpoint.zip", "replay_buffer.pkl", "config.json", "log.csv"):  # fmt: skip
        assert (out / f).is_file(), f
    sbsp_bytes = (out / "pmdc_sbsp.pt").read_bytes()
    s2 = train_pmdc(_tiny_train_cfg(tmp_path, 150), out, resume=True, progress=False)
    assert s2["steps"] == 150  # continued from the checkpoint, not from zero
    assert (out / "pmdc_sbsp.pt").read_bytes() == sbsp_bytes  # the predictor was reused
    rows = (out / "log.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["50", "100", "150"]
    wdir = tmp_path / "weights"
    ship(out, wdir / "pmdc_sbsp.pt", wdir / "pmdc_policy.pt")
    model, policy, pcfg = load_pmdc(wdir / "pmdc_sbsp.pt", wdir / "pmdc_policy.pt")
    assert policy.obs_dim == pcfg.obs_dim and policy.act_dim == pcfg.act_dim
    assert model.cfg.window_steps == 2
    meta = json.loads((wdir / "pmdc_policy.json").read_text())
    assert meta["pmdc"]["w_range_rad_s"] == [5.0, 60.0]
    with pytest.raises(FileNotFoundError, match="missing"):
        ship(tmp_path / "nothing", wdir / "a.pt", wdir / "b.pt")


def _policy(act_dim=14, obs_dim=PMDCCfg.obs_dim):
    rng = np.random.default_rng(0)
    return NumpyPolicy([rng.normal(0, 0.1, (act_dim, obs_dim))], [np.zeros(act_dim)], obs_dim,
                       act_dim)  # fmt: skip


def test_bad_weights_files_name_the_file(tmp_path):
    sb, pol = tmp_path / "s.pt", tmp_path / "p.pt"
    save_sbsp(random_state(), NET, sb, {})
    save_policy(_policy(), pol, {"pmdc": PMDCCfg().__dict__})
    assert load_pmdc(sb, pol)[2] == PMDCCfg()
    with pytest.raises(SBSPFileError, match="nope.pt"):
        load_pmdc(tmp_path / "nope.pt", pol)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    (tmp_path / "bad.json").write_text(json.dumps({"pmdc": PMDCCfg().__dict__}))
    with pytest.raises(PolicyFileError, match="bad.pt"):
        load_pmdc(sb, bad)
    small = tmp_path / "small.pt"
    save_policy(_policy(act_dim=6), small, {"pmdc": PMDCCfg().__dict__})
    with pytest.raises(PolicyFileError, match="small.pt fits"):
        load_pmdc(sb, small)
    nometa = tmp_path / "nometa.pt"
    save_policy(_policy(), nometa, {})
    nometa.with_suffix(".json").unlink()
    with pytest.raises(PolicyFileError, match="nometa.json"):
        load_pmdc(sb, nometa)


def test_registered_and_runs_in_the_loop(lissajous_path_10s):
    assert "pmdc" in controller_names()
    with using(_model(), _policy(), PMDCCfg()):
        res = simulate("pmdc", LoopCfg(delay="paper-var"), lissajous_path_10s, 400, seed=0,
                       dyn=ArmDynamics())  # fmt: skip
    assert all(np.isfinite(v) for k, v in res.metrics.items() if k != "diverged")
    ctx = AgentContext.for_loop(replace(LoopCfg()))
    assert ctx.nominal.follower_predictor


def test_fixed_gain_ablation_has_no_policy():
    from drrl_core.controllers import make_controller

    with using(_model(), _policy(), PMDCCfg()):
        adaptive = make_controller("pmdc", AgentContext.for_loop(LoopCfg()))
        fixed = make_controller("pmdc-fixed", AgentContext.for_loop(LoopCfg()))
    assert adaptive.policy is not None and fixed.policy is None
    assert fixed.name == "pmdc-fixed"


def test_cli_resume_without_checkpoint_is_refused(tmp_path, capsys):
    from app.devtools.cli import main

    with pytest.raises(SystemExit) as e:
        main(["train-pmdc", "--out", str(tmp_path / "none"), "--resume"])
    assert e.value.code == 2
    assert "checkpoint.zip" in capsys.readouterr().err

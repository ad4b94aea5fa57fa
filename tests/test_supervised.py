"""The residual's supervised stage on a case whose answer is known: a 1 kg payload the agent's
model lacks, no hand-written cancel, so the right residual is the payload's torque."""

import json

import numpy as np
import pytest

from drrl_core.controllers.residual import ResidualCfg
from drrl_core.controllers.teacher import MismatchTeacher
from drrl_core.training.banks import BankCfg
from drrl_core.training.env import EpisodeCfg, TeleopEnv
from drrl_core.training.residual import MISMATCH_REWARD, ResidualTrainCfg, ship, train
from drrl_core.training.supervised import (
    SupervisedCfg,
    _Teachers,
    pick_device,
    rollout,
    validation_error_m,
    zero_policy,
)

RCFG = ResidualCfg(bound_nm=(8.0, 8.0, 8.0, 8.0, 2.0, 2.0), observe_mismatch=True,
                   replay_residual=False, law_friction=True, observe_in_flight=True)  # fmt: skip


@pytest.fixture(scope="module")
def cfg(tmp_path_factory):
    bank = BankCfg(seed=1000, figure8=1, lissajous=1,
                   cache_dir=str(tmp_path_factory.mktemp("bank-cache")))  # fmt: skip
    episode = EpisodeCfg(episode_steps=400, warmup_steps=300, delays=("paper-var",),
                         receivers=("resample",), bank=bank, plant="payload:1.0")  # fmt: skip
    sup = SupervisedCfg(rounds=2, episodes_per_round=3, episode_steps=None, epochs=60,
                        batch_size=256, lr=3e-3, weight_decay=0.0,
                        validation_episodes=2, device="cpu", net_arch=(64, 64))  # fmt: skip
    return ResidualTrainCfg(estimator="extrapolate", residual=RCFG, reward=MISMATCH_REWARD,
                            episode=episode, design="mismatch", stage="bc", supervised=sup,
                            validation_episodes=2)  # fmt: skip


class TeacherPolicy:
    """The privileged answer (times ``sign``) as an action: reads the env's agent and plant."""

    def __init__(self, env: TeleopEnv, sign: float):
        self.env, self.sign, self._teacher = env, sign, None

    def __call__(self, obs):
        env = self.env
        if self._teacher is None or self._teacher.params != env.loop.plant_params:
            self._teacher = MismatchTeacher(env.loop.plant_params, env.agent.dyn)
        t = self._teacher.for_agent(env.agent)[:6] / np.asarray(RCFG.bound_nm)
        return np.clip(self.sign * t, -1.0, 1.0)


def _return(env, policy, seed):
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(policy(obs))
        total += r
        done = term or trunc
    return total


def test_the_reward_ranks_the_payload_torque_above_zero_above_the_wrong_sign(cfg):
    env = TeleopEnv(cfg.task, cfg.episode)
    zero = zero_policy(cfg.task.obs_dim, cfg.task.act_dim)
    right = _return(env, TeacherPolicy(env, 1.0), 501)
    none = _return(env, zero, 501)
    wrong = _return(env, TeacherPolicy(env, -1.0), 501)
    assert right > none > wrong


def test_a_tiny_supervised_fit_recovers_most_of_the_payload_torques_improvement(cfg, tmp_path):
    out = tmp_path / "bc"
    summary = train(cfg, out, progress=False)
    assert summary["device"] == "cpu"
    meta = json.loads((out / "best_policy.json").read_text())
    assert meta["stage"] == "bc" and meta["round"] >= 0  # a student beat the zero correction
    # Closed loop on the validation seeds: zero, the student, the teacher itself.
    from drrl_core.policy_io import load_policy

    student = load_policy(out / "best_policy.pt", cfg.task.obs_dim, cfg.task.act_dim)[0]
    env = TeleopEnv(cfg.task, cfg.episode, cfg.episode.bank_of(cfg.validation_bank))
    seeds = range(cfg.validation_seed, cfg.validation_seed + 2)
    teachers = _Teachers()
    zero_err = validation_error_m(env, zero_policy(cfg.task.obs_dim, cfg.task.act_dim), seeds,
                                  teachers)  # fmt: skip
    student_err = validation_error_m(env, student, seeds, teachers)
    teacher_err = validation_error_m(env, TeacherPolicy(env, 1.0), seeds, teachers)
    assert teacher_err < 0.5 * zero_err  # the known answer removes most of the sag
    assert zero_err - student_err > 0.5 * (zero_err - teacher_err)
    # The shipped files: drrl's policy and the stage's own, with the run's record.
    weights = tmp_path / "weights"
    shipped = ship(out, weights / "residual_policy.pt")
    assert sorted(p.name for p in shipped) == ["residual_bc.pt", "residual_policy.pt"]
    rec = json.loads((weights / "residual_bc.json").read_text())
    assert rec["train_config"]["stage"] == "bc" and rec["run"]["best_round"] >= 0


def test_labels_are_the_teacher_minus_the_cancel_within_the_bound(cfg):
    env = TeleopEnv(cfg.task, cfg.episode)
    r = rollout(env, zero_policy(cfg.task.obs_dim, cfg.task.act_dim), 7, _Teachers(), 0.95)
    assert r["obs"].shape == (cfg.episode.episode_steps, cfg.task.obs_dim)
    assert r["label"].shape == (cfg.episode.episode_steps, 6)
    assert np.abs(r["label"]).max() <= 0.95
    # 1 kg at the tool: joint 2 needs about 5 Nm of an 8 Nm bound, the same sign throughout
    assert np.median(np.abs(r["label"][:, 1])) > 0.3


def test_device_choice():
    assert pick_device("cpu") == "cpu"
    assert pick_device("auto") in ("cpu", "cuda")
    with pytest.raises(ValueError, match="device must be one of"):
        pick_device("tpu")
    import torch

    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            pick_device("cuda")


def test_bad_supervised_settings_are_refused():
    with pytest.raises(ValueError, match="rounds must be >= 1"):
        SupervisedCfg(rounds=0)
    with pytest.raises(ValueError, match="device must be one of"):
        SupervisedCfg(device="gpu")
    with pytest.raises(ValueError, match="stage must be one of"):
        ResidualTrainCfg(stage="ppo")
    with pytest.raises(ValueError, match="no checkpoint"):
        train(ResidualTrainCfg(stage="bc"), __import__("pathlib").Path("/nonexistent"),
              resume=True)  # fmt: skip


def test_sac_fine_tuning_starts_at_the_student_and_keeps_it_until_a_checkpoint_beats_it(
    cfg, tmp_path
):
    import csv
    from dataclasses import asdict, replace

    import torch

    from drrl_core.policy_io import save_policy
    from drrl_core.training.sac import SACCfg
    from drrl_core.training.supervised import SupervisedCfg, _student, to_numpy_policy

    torch.manual_seed(0)
    net = _student(cfg.task.obs_dim, cfg.task.act_dim, SupervisedCfg(net_arch=(8, 8)))
    torch.nn.init.normal_(net[-1].weight, std=0.01)  # a student that is not zero
    student = to_numpy_policy(net, cfg.task.obs_dim, cfg.task.act_dim)
    path = tmp_path / "student.pt"
    save_policy(student, path, {"residual": asdict(cfg.residual)})
    sac = SACCfg(total_steps=200, net_arch=(8, 8), learning_starts=32, batch_size=32,
                 validate_every=100, checkpoint_every=200, buffer_size=1000,
                 residual_start_log_std=-3.0, freeze_log_std=True, actor_burn_in_steps=150,
                 fixed_alpha=0.0, reward_shift_steps=14)  # fmt: skip
    small = replace(cfg.episode, episode_steps=120, warmup_steps=300)
    ft = replace(cfg, stage="sac", init_policy=str(path), sac=sac, episode=small,
                 supervised=replace(cfg.supervised, validation_episodes=1))  # fmt: skip
    out = tmp_path / "sac"
    summary = train(ft, out, progress=False)
    with open(out / "log.csv") as f:
        rows = list(csv.DictReader(f))
    # Step 100 is inside the critic's burn-in: the actor is still exactly the student.
    assert float(rows[0]["validation_return"]) == pytest.approx(
        summary["student_validation_score"],
        abs=1e-3,  # (the log keeps 3 decimals)
    )
    meta = json.loads((out / "best_policy.json").read_text())
    assert meta["stage"] == "sac" and meta["init_policy"] == str(path)
    # An init file of another residual config is refused, naming the file.
    other = tmp_path / "other.pt"
    save_policy(student, other, {"residual": asdict(replace(cfg.residual, d_hat_filter_steps=5))})
    with pytest.raises(ValueError, match="other.pt: its residual config differs"):
        train(replace(ft, init_policy=str(other)), tmp_path / "x", progress=False)
    # ... and so is one of other sizes
    save_policy(student, other, {"residual": asdict(replace(cfg.residual, history_steps=2))})
    with pytest.raises(ValueError, match="--init: .*other.pt"):
        train(replace(ft, init_policy=str(other)), tmp_path / "y", progress=False)


def test_the_plant_scale_label_is_the_friction_error_and_its_gain_the_cancels_reading(cfg):
    """The shipped student's target on `friction:2` (true size +1): the error of the cancel's
    reading in the size's own units, reachable by gain * tanh; no reading, no weight."""
    from dataclasses import replace

    from drrl_core.controllers.residual import LEARNED_RESIDUAL, PLANT_SCALE_SPAN
    from drrl_core.training.supervised import teacher_label

    episode = replace(cfg.episode, plant="friction:2")
    env = TeleopEnv(replace(cfg, residual=LEARNED_RESIDUAL, episode=episode).task, episode)
    env.reset(seed=501)  # (the reset's warm-up runs the cancel alone)
    teacher = _Teachers()(env)
    for _ in range(60):
        env.step(np.zeros(1))
    theta = env.agent.adaptive.theta[2]
    assert 0.1 < theta < 3.0  # the least squares has read some friction
    label, gain = teacher_label(env, teacher, 0.95)
    assert gain == pytest.approx([PLANT_SCALE_SPAN * theta])
    assert label == pytest.approx([np.clip(1.0 - theta, -0.95 * gain[0], 0.95 * gain[0])])
    env.agent.adaptive.theta[:] = 0.0  # nothing read: no correction to learn, no weight
    assert teacher_label(env, teacher, 0.95) == (pytest.approx([0.0]), pytest.approx([0.0]))


def test_the_gate_label_is_the_teachers_torque_and_its_gain_the_step_to_the_gated_cancel(cfg):
    """The learned gate's target on `tilt:3`: the teacher's torque minus the adaptive cancel,
    reachable by gain * tanh within the step (gain: the gated cancel minus the adaptive one)."""
    from dataclasses import replace

    from drrl_core.controllers.residual_cfg import GATE_RESIDUAL
    from drrl_core.training.supervised import teacher_label

    episode = replace(cfg.episode, plant="tilt:3")
    env = TeleopEnv(replace(cfg, residual=GATE_RESIDUAL, episode=episode).task, episode)
    obs, _ = env.reset(seed=501)
    assert obs.shape == (18,)
    teacher = _Teachers()(env)
    for _ in range(200):
        env.step(np.zeros(6))
    step = env.agent.gate_step_nm()
    want = (teacher.for_agent(env.agent) - env.agent.cancel_nm())[:6]
    label, gain = teacher_label(env, teacher, 0.95)
    assert gain == pytest.approx(step) and np.abs(step).max() > 0.1  # the cancels disagree
    assert label == pytest.approx(np.clip(want, -0.95 * np.abs(step), 0.95 * np.abs(step)))
    # On the tilt the step points where the teacher does, on the joints it is large on.
    big = np.abs(step) > 0.2
    assert np.all(np.sign(step[big]) == np.sign(want[big])), (step, want)


def test_a_learned_gate_ships_as_drrl_gates_file_alone(tmp_path):
    """A gate student's run ships to ``residual_gate.pt`` (``drrl-gate``), never over
    ``drrl``'s policy."""
    from drrl_core.controllers.residual_cfg import GATE_RESIDUAL
    from drrl_core.policy_io import save_policy

    out = tmp_path / "gate"
    out.mkdir()
    cfg = ResidualTrainCfg(residual=GATE_RESIDUAL, stage="bc", design="mismatch")
    (out / "train_config.json").write_text(json.dumps({"stage": "bc", "residual": {
        "action": cfg.residual.action}}))  # fmt: skip
    (out / "summary.json").write_text("{}")
    save_policy(zero_policy(cfg.task.obs_dim, cfg.task.act_dim), out / "best_policy.pt", {})
    weights = tmp_path / "weights"
    shipped = ship(out, weights / "residual_policy.pt")
    assert [p.name for p in shipped] == ["residual_gate.pt"]
    assert not (weights / "residual_policy.pt").exists()

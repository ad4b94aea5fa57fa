import json

import numpy as np
import pytest
import torch

from drrl_core.channel import ChannelCfg, Received, StateChannel
from drrl_core.estimators.base import EstimatorInput
from drrl_core.estimators.sbsp import (
    STATE_DIM,
    FastSBSP,
    SBSPCfg,
    SBSPEstimator,
    SBSPFileError,
    SBSPNetCfg,
    load_sbsp,
    save_sbsp,
)
from drrl_core.ik import LeaderPath
from drrl_core.training.pmdc import SBSPTrainCfg, one_step_data, train_sbsp

N = 7
NET = SBSPNetCfg(window_steps=3, hidden=(8, 8), members=2)


def const_delta_state(delta: np.ndarray, net: SBSPNetCfg = NET) -> dict:
    """Zero weights: every member predicts x(t+1) = x(t) + delta (delta per state entry)."""
    dims = [net.input_dim, *net.hidden, STATE_DIM]
    s = {"x_mean": np.zeros(STATE_DIM), "x_std": np.ones(STATE_DIM), "d_std": np.ones(STATE_DIM)}
    for i in range(len(dims) - 1):
        s[f"w{i}"] = np.zeros((net.members, dims[i + 1], dims[i]))
        s[f"b{i}"] = np.zeros((net.members, dims[i + 1]))
    s[f"b{len(dims) - 2}"][:] = delta
    return s


def random_state(net: SBSPNetCfg = NET, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    s = const_delta_state(np.zeros(STATE_DIM), net)
    for k in s:
        if k.startswith(("w", "b")):
            s[k] = rng.normal(0, 0.3, s[k].shape)
    s["d_std"] = np.full(STATE_DIM, 1e-3)
    return s


def sample(q, qd, sent, step):
    return Received(np.asarray(q, float), np.asarray(qd, float), sent, step - sent, True)


def test_buffer_extends_by_one_model_evaluation_per_step():
    delta = np.full(STATE_DIM, 0.01)
    est = SBSPEstimator(FastSBSP(const_delta_state(delta), NET))
    q0 = np.zeros(N)
    est.reset(q0)
    held = sample(q0, np.zeros(N), -1, 0)
    est.estimate(EstimatorInput(0, held, 13))
    assert est.end == 13
    first = est.model_evals
    for k in range(1, 20):
        est.estimate(EstimatorInput(k, held, 13))
        assert est.model_evals == first + k  # exactly one per control step
    # The model's prediction is x + delta: the buffer is a ramp from the start state.
    np.testing.assert_allclose(est.entry(est.end) - est.entry(est.end - 5), 5 * delta)


def test_recalibration_shifts_the_buffer_by_the_residual():
    est = SBSPEstimator(FastSBSP(random_state(), NET))
    q0 = np.full(N, 0.3)
    est.reset(q0)
    held = sample(q0, np.zeros(N), -1, 0)
    for k in range(30):
        est.estimate(EstimatorInput(k, held, 13))
    before = {t: est.entry(t) for t in range(0, est.end + 1)}
    j = 20
    q_new, qd_new = np.linspace(0.1, 0.7, N), np.linspace(-1, 1, N)
    r = est.recalibrate(j, q_new, qd_new)
    np.testing.assert_allclose(r, np.concatenate([q_new, qd_new]) - before[j])
    assert np.abs(r).max() > 0.05  # a real shift, not a no-op
    for t in range(j, est.end + 1):
        np.testing.assert_allclose(est.entry(t), before[t] + r)
    for t in range(0, j):
        np.testing.assert_allclose(est.entry(t), before[t])  # the past is left alone
    np.testing.assert_allclose(est.entry(j), np.concatenate([q_new, qd_new]))
    assert est.newest == j


def test_output_is_held_between_arrivals_and_jumps_on_news():
    est = SBSPEstimator(FastSBSP(const_delta_state(np.full(STATE_DIM, 1e-3)), NET))
    q0 = np.zeros(N)
    est.reset(q0)
    s = sample(np.full(N, 0.2), np.zeros(N), 5, 40)
    e0 = est.estimate(EstimatorInput(40, s, 13))
    # On arrival the output is the (recalibrated) buffer entry for now + lead.
    np.testing.assert_allclose(np.concatenate([e0.q, e0.qd]), est.entry(53))
    outs = [e0]
    for k in range(41, 50):  # the same sample held, then an older one: no news
        held = s if k < 45 else sample(np.full(N, 9.0), np.zeros(N), 3, k)
        outs.append(est.estimate(EstimatorInput(k, held, 13)))
    for o in outs[1:]:
        np.testing.assert_array_equal(o.q, e0.q)
        np.testing.assert_array_equal(o.qd, e0.qd)
        np.testing.assert_array_equal(o.qdd, np.zeros(N))
    assert est.end == 49 + 13  # the buffer kept extending meanwhile
    e1 = est.estimate(EstimatorInput(50, sample(np.full(N, 0.25), np.zeros(N), 20, 50), 13))
    assert not np.allclose(e1.q, e0.q)  # an arrival refreshes the output: a step
    assert est.last_update_step == 50


def test_outage_stops_predicting_past_the_horizon():
    delta = np.full(STATE_DIM, 0.01)
    est = SBSPEstimator(FastSBSP(const_delta_state(delta), NET), SBSPCfg(max_horizon_steps=20))
    est.reset(np.zeros(N))
    held = sample(np.zeros(N), np.zeros(N), -1, 0)
    for k in range(60):
        e = est.estimate(EstimatorInput(k, held, 13))
    assert np.all(np.isfinite(e.q))
    np.testing.assert_allclose(est.entry(est.end)[:N], est.entry(19)[:N])
    np.testing.assert_allclose(est.entry(est.end)[N:], 0.0)


def test_estimator_runs_on_the_real_channel_without_nan():
    est = SBSPEstimator(FastSBSP(random_state(seed=3), NET))
    t = np.arange(600) * 0.004
    q = 0.3 * np.sin(np.outer(t, np.linspace(1, 2, N)))
    qd = np.gradient(q, 0.004, axis=0)
    ch = StateChannel(ChannelCfg(delay="paper-var"))
    ch.reset(q[0], seed=5)
    est.reset(q[0])
    for k in range(len(q)):
        e = est.estimate(EstimatorInput(k, ch.step(q[k], qd[k]), 13))
        assert np.all(np.isfinite(e.q)) and np.all(np.isfinite(e.qd))


def test_weights_round_trip(tmp_path):
    state = random_state(seed=1)
    f = tmp_path / "sbsp.pt"
    save_sbsp(state, NET, f, {"note": "test"})
    model, meta = load_sbsp(f)
    assert meta["note"] == "test" and SBSPNetCfg.from_dict(meta["net"]) == NET
    win = np.random.default_rng(2).normal(size=(NET.window_steps, STATE_DIM))
    ref = FastSBSP({k: v.astype(np.float32) for k, v in state.items()}, NET)
    np.testing.assert_allclose(model.step(win), ref.step(win), rtol=1e-6, atol=1e-9)


def test_bad_weights_files_name_the_file(tmp_path):
    f = tmp_path / "sbsp.pt"
    with pytest.raises(SBSPFileError, match="sbsp.pt"):
        load_sbsp(f)  # missing
    save_sbsp(random_state(), NET, f, {})
    f.write_bytes(b"not a torch file")
    with pytest.raises(SBSPFileError, match=r"sbsp\.pt is corrupt"):
        load_sbsp(f)
    save_sbsp(random_state(), NET, f, {})
    meta = json.loads(f.with_suffix(".json").read_text())
    meta["net"]["hidden"] = [16, 8]
    f.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(SBSPFileError, match=r"sbsp\.pt does not match .*sbsp\.json"):
        load_sbsp(f)
    f.with_suffix(".json").unlink()
    with pytest.raises(SBSPFileError, match=r"sbsp\.json"):
        load_sbsp(f)
    save_sbsp(random_state(), NET, f, {})
    raw = torch.load(f, weights_only=True)
    raw["w0"][0, 0, 0] = float("nan")
    torch.save(raw, f)
    with pytest.raises(SBSPFileError, match="non-finite"):
        load_sbsp(f)


def _sine_path(steps=800, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * 0.004
    w, ph = rng.uniform(2, 5, N), rng.uniform(0, 6, N)
    q = 0.4 * np.sin(w * t[:, None] + ph)
    qd = 0.4 * w * np.cos(w * t[:, None] + ph)
    z = np.zeros((steps, 3))
    return LeaderPath(0.004, q, qd, np.zeros_like(q), z, z)


def test_one_step_data_pairs_windows_with_the_next_state():
    p = _sine_path(50)
    wins, nxt = one_step_data([p], 3)
    x = np.concatenate([p.q, p.qd], axis=1)
    assert wins.shape == (47, 3, STATE_DIM) and nxt.shape == (47, STATE_DIM)
    np.testing.assert_array_equal(wins[10], x[10:13])
    np.testing.assert_array_equal(nxt[10], x[13])


def test_training_learns_the_one_step_map():
    paths = [_sine_path(seed=s) for s in range(3)]
    net = SBSPNetCfg(window_steps=3, hidden=(32, 32), members=2)
    cfg = SBSPTrainCfg(updates=300, batch=128, lr=3e-3)
    state, loss = train_sbsp(paths, net, cfg, seed=0, progress=False)
    model = FastSBSP(state, net)
    wins, nxt = one_step_data(paths[:1], net.window_steps)
    err = np.array([model.step(w) - n for w, n in zip(wins[::20], nxt[::20], strict=True)])
    hold = nxt[::20] - wins[::20, -1]
    # Far better than holding the last state (whose error is the one-step difference).
    assert np.sqrt(np.mean(err**2)) < 0.2 * np.sqrt(np.mean(hold**2))


def test_after_an_outage_the_first_sample_reanchors_the_buffer():
    """An outage past the horizon leaves the buffer holding at rest; the first new sample
    restarts it from that sample (window at the sample's velocity) instead of shifting the
    held, flat future by a constant."""
    from drrl_core.estimators.sbsp import SBSPCfg
    from drrl_core.timing import CONTROL_PERIOD_S

    est = SBSPEstimator(FastSBSP(random_state(seed=1), NET), SBSPCfg(max_horizon_steps=20))
    q0 = np.full(7, 0.1)
    est.reset(q0)
    for k in range(10):
        est.estimate(EstimatorInput(k, Received(q0, np.zeros(7), k - 2, 2, True), 13))
    held = Received(q0, np.zeros(7), 7, 0, False)
    for k in range(10, 80):  # no news for 70 steps: past the 20-step horizon
        est.estimate(EstimatorInput(k, held, 13))
    assert est.end - est.newest > 20  # the buffer was holding
    q, qd = q0 + 0.4, np.full(7, 0.3)
    out = est.estimate(EstimatorInput(80, Received(q, qd, 78, 2, True), 13))
    np.testing.assert_allclose(est.entry(78), np.concatenate([q, qd]))
    np.testing.assert_allclose(est.entry(77)[:7], q - qd * CONTROL_PERIOD_S)
    assert est.end == 93 and est.newest == 78
    # The output is the model's prediction from the new anchor, not the sample shifted flat.
    assert not np.allclose(out.q, q)

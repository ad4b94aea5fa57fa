"""The LSTM estimator: network structure, fast path, anchored rollout, weights files."""

import json
import math

import numpy as np
import pytest
import torch

from drrl_core.channel import Received
from drrl_core.estimators.base import EstimatorInput
from drrl_core.estimators.lstm import FastARLSTM, LSTMEstimator, LSTMEstimatorCfg
from drrl_core.estimators.lstm_net import (
    INPUT_DIM,
    STATE_DIM,
    LSTMNetCfg,
    Normaliser,
    WeightsError,
    build_torch_net,
    load_weights,
    save_weights,
)
from drrl_core.training.estimator_data import kalman_stream

Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


def _norm():
    rng = np.random.default_rng(3)
    return Normaliser(
        rng.normal(size=14) * 0.3,
        rng.uniform(0.2, 1.0, 14),
        rng.uniform(1e-3, 1e-2, 14),
        rng.uniform(0.1, 0.5, 7),
    )


@pytest.fixture(params=[(16, 1, False), (12, 2, False), (16, 1, True)],
                ids=["1layer", "2layers", "kalman"])  # fmt: skip
def net_cfg(request):
    torch.manual_seed(0)
    h, layers, kalman = request.param
    cfg = LSTMNetCfg(hidden=h, layers=layers, head_hidden=10, window_steps=6,
                     window_jitter_steps=3, kalman_inputs=kalman)  # fmt: skip
    net = build_torch_net(cfg, _norm())
    with torch.no_grad():  # make the increment large enough to see in comparisons
        net.log_alpha.fill_(math.log(3.0))
    return net, cfg


def test_shapes(net_cfg):
    net, cfg = net_cfg
    n = cfg.input_dim
    assert n == INPUT_DIM + (7 if cfg.kalman_inputs else 0)
    out = net(torch.randn(5, 9, n), torch.randn(5, 7))
    assert out.shape == (5, 7, STATE_DIM)
    tf = net(torch.randn(5, 9, n), torch.randn(5, 7), torch.randn(5, 7, 14), 0.5)
    assert tf.shape == (5, 7, STATE_DIM)


def test_zero_head_output_leaves_state_unchanged(net_cfg):
    """Eq. (8): s_k = s_{k-1} + alpha v_k, so v = 0 must keep the anchor's state."""
    net, cfg = net_cfg
    with torch.no_grad():
        net.head[2].weight.zero_()
        net.head[2].bias.zero_()
        net.skip.weight.zero_()
    win = torch.randn(3, 6, cfg.input_dim)
    out = net(win, torch.randn(3, 4))
    assert torch.allclose(out, win[:, -1:, :STATE_DIM].expand(-1, 4, -1))


def test_alpha_scales_the_increment(net_cfg):
    net, cfg = net_cfg
    win, om = torch.randn(2, 5, cfg.input_dim), torch.randn(2, 1)
    d1 = net(win, om)[:, 0] - win[:, -1, :STATE_DIM]
    with torch.no_grad():
        net.log_alpha.add_(math.log(2.0))
    d2 = net(win, om)[:, 0] - win[:, -1, :STATE_DIM]
    assert torch.allclose(d2, 2 * d1, atol=1e-6)
    assert net.alpha.item() > 0


def test_full_teacher_forcing_feeds_the_truth(net_cfg):
    """With teacher probability 1, step i's prediction depends on the truth, not on step
    i-1's prediction: changing the truth at i-1 changes step i only from there on."""
    net, cfg = net_cfg
    win, om, tgt = torch.randn(2, 5, cfg.input_dim), torch.randn(2, 6), torch.randn(2, 6, 14)
    a = net(win, om, tgt, 1.0)
    tgt2 = tgt.clone()
    tgt2[:, 2] += 1.0
    b = net(win, om, tgt2, 1.0)
    assert torch.allclose(a[:, :3], b[:, :3])
    assert not torch.allclose(a[:, 3], b[:, 3])


def test_fast_path_matches_torch(net_cfg):
    net, cfg = net_cfg
    fast = FastARLSTM(net.state_dict(), cfg)
    g = torch.Generator().manual_seed(1)
    win = torch.randn(1, 20, cfg.input_dim, generator=g, dtype=torch.float64)
    om = torch.randn(1, 30, generator=g, dtype=torch.float64)
    with torch.no_grad():
        ref = net.double()(win, om)[0].numpy()
    got = fast.rollout(win[0].numpy(), om[0].numpy())
    assert np.abs(ref).max() > 0.1
    np.testing.assert_allclose(got, ref, atol=1e-5, rtol=0)


def _sample(q, qd, sent, step):
    return Received(np.asarray(q, float), np.asarray(qd, float), sent, step - sent, True)


def _stream(n, rng):
    """A leader path and, per step, the send step of the held sample (ages 3..8)."""
    t = np.arange(n + 20) * 0.004
    q = Q0 + 0.3 * np.sin(2.0 * t)[:, None] * np.linspace(0.5, 1.0, 7)
    qd = 0.6 * np.cos(2.0 * t)[:, None] * np.linspace(0.5, 1.0, 7)
    sent = np.maximum(np.arange(n) - rng.integers(3, 9, size=n), -1)
    return q, qd, sent


def test_estimator_equals_the_torch_rollout_from_the_window(net_cfg):
    """At a re-anchor the estimate is the torch model's rollout from the window of the
    stream ending there (W to W + d - 1 ticks, as in training), ``age + lead`` steps from
    the anchor (Sec. 3.1.2); with ``kalman_inputs`` each input carries the acceleration of
    the training data's Kalman filter (``kalman_stream``) at its anchor."""
    net, cfg = net_cfg
    net = net.double()
    fast = FastARLSTM(net.state_dict(), cfg)
    est = LSTMEstimator(fast, LSTMEstimatorCfg(max_horizon_steps=40))
    est.reset(Q0)
    rng = np.random.default_rng(0)
    q, qd, sent = _stream(25, rng)
    lead = 5
    kal = kalman_stream(q, qd, sent) / fast.accel_std if cfg.kalman_inputs else None
    extra = (lambda k: kal[k] if k >= 0 else np.zeros(7)) if kal is not None else (
        lambda k: np.zeros(0))  # fmt: skip
    if kal is not None:
        assert np.abs(kal).max() > 0.5  # the path accelerates: the input carries something
    # Before step 0 the stream is the rest state (the estimator pre-fills its encoders).
    rest = np.concatenate([fast.normalise(Q0, np.zeros(7)), [cfg.omega_per_step], extra(-1)])
    window = [rest] * 9
    anchor = -1
    checked = set()
    for k in range(25):
        j = int(sent[k])
        fresh = j > anchor
        if fresh:
            anchor = j
        qa, qda = (Q0, np.zeros(7)) if anchor < 0 else (q[anchor], qd[anchor])
        e = est.estimate(EstimatorInput(k, _sample(qa, qda, anchor, k), lead))
        x = np.concatenate([fast.normalise(qa, qda), [(k - anchor) * cfg.omega_per_step], extra(k)])
        window.append(x)
        if fresh and k > 3:  # a re-anchor this step
            age = k - anchor
            h = age + lead
            om = (age - 1 - np.arange(h)) * cfg.omega_per_step
            w_len = est.last_window_steps
            assert 6 <= w_len <= 8
            win = torch.tensor(np.array(window[-w_len:]))[None]
            with torch.no_grad():
                ref = net(win, torch.tensor(om)[None])[0]
            ref = fast.denormalise(ref[-1].numpy())
            np.testing.assert_allclose(e.q, ref[:7], atol=1e-9)
            np.testing.assert_allclose(e.qd, ref[7:], atol=1e-9)
            checked.add(w_len)
    assert len(checked) >= 2  # several window lengths, i.e. several encoders, were used


def test_batched_cell_equals_single_cells(net_cfg):
    net, cfg = net_cfg
    fast = FastARLSTM(net.state_dict(), cfg)
    rng = np.random.default_rng(2)
    h, c = rng.normal(size=(2, cfg.layers, 4, cfg.hidden))
    x = rng.normal(size=cfg.input_dim)
    hb, cb = h.copy(), c.copy()
    fast.cell_batch(x, hb, cb)
    for m in range(4):
        h1, c1 = fast.cell(x, h[:, m], c[:, m])
        np.testing.assert_allclose(hb[:, m], h1, atol=1e-12)
        np.testing.assert_allclose(cb[:, m], c1, atol=1e-12)


def test_reanchoring_discards_the_old_rollout(net_cfg):
    """Two estimators see the same stream but asked for different leads, so their rollouts
    have run to different lengths (the encoder does not depend on the lead). A newer sample
    restarts the rollout at it: from then on both give the same estimate."""
    net, cfg = net_cfg
    fast = FastARLSTM(net.state_dict(), cfg)
    est_a, est_b = LSTMEstimator(fast), LSTMEstimator(fast)
    for e in (est_a, est_b):
        e.reset(Q0)
    for k in range(6):
        s = _sample(Q0 + 0.01 * k, np.zeros(7), -1, k)
        ea = est_a.estimate(EstimatorInput(k, s, 13))
        eb = est_b.estimate(EstimatorInput(k, s, 2))
    # Between arrivals: one step per tick, no re-anchor.
    assert est_a.rollouts == est_b.rollouts == 0
    assert est_a._r_len == 5 + 13 + 1 and est_b._r_len == 5 + 2 + 1
    assert not np.allclose(ea.q, eb.q)
    s = _sample(Q0 + 0.2, np.ones(7), 3, 6)
    ea = est_a.estimate(EstimatorInput(6, s, 13))
    eb = est_b.estimate(EstimatorInput(6, s, 13))
    assert est_a.rollouts == est_b.rollouts == 1
    assert est_a._r_len == 6 + 13 - 3  # from the new anchor to the target
    np.testing.assert_array_equal(ea.q, eb.q)
    np.testing.assert_array_equal(ea.qd, eb.qd)


def test_hold_mode_steps_once_per_arrival(net_cfg):
    net, cfg = net_cfg
    est = LSTMEstimator(FastARLSTM(net.state_dict(), cfg), LSTMEstimatorCfg(mode="hold"))
    est.reset(Q0)
    first = est.estimate(EstimatorInput(0, _sample(Q0, np.zeros(7), 0, 0), 13))
    for k in range(1, 6):
        e = est.estimate(EstimatorInput(k, _sample(Q0, np.zeros(7), 0, k), 13))
        np.testing.assert_array_equal(e.q, first.q)
    assert est._r_len == 1
    est.estimate(EstimatorInput(6, _sample(Q0 + 0.1, np.zeros(7), 5, 6), 13))
    assert est._r_len == 1 and est.rollouts == 2


def test_outage_holds_at_the_horizon_cap_without_nan(net_cfg):
    net, cfg = net_cfg
    with torch.no_grad():
        net.log_alpha.fill_(math.log(50.0))  # an aggressive network
    est = LSTMEstimator(FastARLSTM(net.state_dict(), cfg), LSTMEstimatorCfg(max_horizon_steps=30))
    est.reset(Q0)
    s = _sample(Q0, 0.5 * np.ones(7), 0, 0)
    outs = []
    for k in range(2000):  # 8 s without a new sample
        s.age_steps, s.new = k, k == 0
        outs.append(est.estimate(EstimatorInput(k, s, 13)))
    assert est._r_len == 30
    assert all(np.all(np.isfinite(np.r_[o.q, o.qd, o.qdd])) for o in outs)
    np.testing.assert_array_equal(outs[-1].q, outs[100].q)
    np.testing.assert_array_equal(outs[-1].qdd, np.zeros(7))


def test_weights_round_trip(tmp_path, net_cfg):
    net, cfg = net_cfg
    path = tmp_path / "est.pt"
    save_weights(net, _norm(), cfg, path, {"training": {"seed": 3}})
    sd, cfg2, meta = load_weights(path)
    assert cfg2 == cfg and meta["training"]["seed"] == 3
    for k, v in net.state_dict().items():
        assert torch.equal(sd[k], v)


def test_missing_weights_name_the_file(tmp_path):
    with pytest.raises(WeightsError, match="nope.pt"):
        load_weights(tmp_path / "nope.pt")


def test_corrupt_weights_name_the_file(tmp_path, net_cfg):
    net, cfg = net_cfg
    path = tmp_path / "est.pt"
    save_weights(net, _norm(), cfg, path)
    path.write_bytes(b"not a torch file")
    with pytest.raises(WeightsError, match="est.pt"):
        load_weights(path)
    save_weights(net, _norm(), cfg, path)
    path.with_suffix(".json").write_text("{broken")
    with pytest.raises(WeightsError, match="est.json"):
        load_weights(path)


def test_shape_mismatched_weights_name_the_file(tmp_path, net_cfg):
    net, cfg = net_cfg
    path = tmp_path / "est.pt"
    save_weights(net, _norm(), cfg, path)
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["net"]["hidden"] = cfg.hidden + 4
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match="est.pt.*does not fit"):
        load_weights(path)


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="hidden"):
        LSTMNetCfg(hidden=0)
    with pytest.raises(ValueError, match="alpha_init"):
        LSTMNetCfg(alpha_init=0.0)
    with pytest.raises(ValueError, match="mode"):
        LSTMEstimatorCfg(mode="jump")
    with pytest.raises(ValueError, match="state_std"):
        Normaliser(np.zeros(14), np.zeros(14), np.ones(14))


def test_learned_controllers_load_weights_once_and_name_a_missing_file(tmp_path, net_cfg):
    from drrl_core.controllers import AgentContext, NominalCfg, learned, make_controller

    with pytest.raises(WeightsError, match="absent.pt"):
        learned.shipped_net(tmp_path / "absent.pt")
    net, cfg = net_cfg
    fast = FastARLSTM(net.state_dict(), cfg)
    ctx = AgentContext(NominalCfg())
    with learned.using_net(fast):
        a = make_controller("drrl-nominal", ctx)
        now = make_controller("drrl-nominal-now", ctx)
        hold = make_controller("drrl-nominal-hold", ctx)
    assert a.estimator.correction.net is fast and now.estimator.net is fast
    assert now.lead_steps == 0 and a.lead_steps == 13
    assert hold.estimator.cfg.mode == "hold"
    path = tmp_path / "w.pt"
    save_weights(net, _norm(), cfg, path)
    assert learned.shipped_net(path) is learned.shipped_net(path)  # cached per process


def test_the_reanchor_blend_carries_the_old_estimate_on_and_decays_to_the_rollout(net_cfg):
    """Blended and unblended estimators read one stream. At a re-anchor the blended output
    continues where its previous one was heading (no step for the law), then approaches the
    new rollout by exp(-1 / blend_steps) a tick; without a blend the output is the rollout."""
    net, cfg = net_cfg
    fast = FastARLSTM(net.state_dict(), cfg)
    raw = LSTMEstimator(fast)
    blended = LSTMEstimator(fast, LSTMEstimatorCfg(blend_steps=2.0))
    for e in (raw, blended):
        e.reset(Q0)
    dt = cfg.period_s
    for k in range(6):
        s = _sample(Q0, np.zeros(7), -1, k)
        r, b = raw.estimate(EstimatorInput(k, s, 13)), blended.estimate(EstimatorInput(k, s, 13))
        np.testing.assert_allclose(b.q, r.q, atol=1e-12)  # nothing to blend yet
    prev = b
    s = _sample(Q0 + 0.2, np.ones(7), 4, 6)  # a new anchor far from the old estimate
    r, b = raw.estimate(EstimatorInput(6, s, 13)), blended.estimate(EstimatorInput(6, s, 13))
    np.testing.assert_allclose(b.q, prev.q + prev.qd * dt + 0.5 * prev.qdd * dt * dt, atol=1e-12)
    np.testing.assert_allclose(b.qd, prev.qd + prev.qdd * dt, atol=1e-12)
    gap0 = b.q - r.q
    assert np.linalg.norm(gap0) > 0.1  # the rollout jumped; the blended output did not
    for j in range(1, 8):
        s = _sample(Q0 + 0.2, np.ones(7), 4, 6 + j)
        r = raw.estimate(EstimatorInput(6 + j, s, 13))
        b = blended.estimate(EstimatorInput(6 + j, s, 13))
        np.testing.assert_allclose(b.q - r.q, gap0 * math.exp(-j / 2.0), atol=1e-12)
    with pytest.raises(ValueError, match="blend_steps"):
        LSTMEstimatorCfg(blend_steps=-1.0)

"""Training of the LSTM estimator: data, a tiny smoke run, checkpoints, presets, shipping."""

import json

import numpy as np
import pytest
import torch

from drrl_core.estimators.lstm_net import LSTMNetCfg, load_weights
from drrl_core.training import run
from drrl_core.training.estimator import PRESETS, TrainCfg, ship, solve_bank, train
from drrl_core.training.estimator_data import StreamBuffer, anchor_stream, normaliser_from_bank


def _tiny(**kw) -> TrainCfg:
    base = dict(
        net=LSTMNetCfg(hidden=8, head_hidden=8, window_steps=8),
        rollout_steps=10,
        batch=4,
        updates=20,
        bank_figure8=1,
        bank_lissajous=1,
        bank_circle=0,  # (the operator families' defaults solve 48 paths more: 14 s a bank)
        bank_reaches=0,
        bank_spline=0,
        bank_duration_s=0.8,
        streams=3,
        refresh_every=5,
        val_every=10,
        val_duration_s=0.3,
    )
    base.update(kw)
    return TrainCfg(**base)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def test_presets():
    paper = run.pick_preset(PRESETS, "paper")
    assert (paper.net.hidden, paper.net.layers) == (256, 3)
    assert (paper.net.window_steps, paper.rollout_steps, paper.batch) == (150, 245, 256)
    assert (paper.lr, paper.updates, paper.teacher_decay) == (5e-4, 500_000, 0.99995)
    cpu = run.pick_preset(PRESETS, "cpu", seed=3)
    assert cpu.max_wall_min <= 60 and cpu.rollout_steps >= 73 and cpu.seed == 3
    assert cpu.bank.seed == 3  # the bank is drawn from the run's seed
    with pytest.raises(ValueError, match="unknown preset 'gpu'; presets: cpu, paper"):
        run.pick_preset(PRESETS, "gpu")


def test_bad_train_configs_are_refused():
    with pytest.raises(ValueError, match="batch"):
        _tiny(batch=0)
    with pytest.raises(ValueError, match="teacher_decay"):
        _tiny(teacher_decay=1.5)
    with pytest.raises(ValueError, match="too short"):
        _tiny(bank_duration_s=0.1)
    with pytest.raises(ValueError, match="read_weight"):
        _tiny(read_weight=1.5)
    with pytest.raises(ValueError, match="lead_steps"):
        _tiny(lead_steps=-1)


def test_config_round_trips_through_a_dict():
    cfg = _tiny()
    assert TrainCfg.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_anchor_stream_is_the_newest_sample(cache):
    bank = solve_bank(_tiny(), cache)
    q, qd = bank["q"][0], bank["qd"][0]
    for receiver in ("resample", "newest"):
        newest = anchor_stream(q, qd, "paper-var", receiver, seed=11)
        assert np.all(np.diff(newest) >= 0)  # the anchor never goes back in time
        ages = np.arange(len(q)) - newest
        assert ages[20:].min() >= 10 and ages[20:].max() <= 60  # 40..240 ms, rounded up
    norm = normaliser_from_bank(bank)
    assert np.all(norm.delta_std < norm.state_std)


def test_the_read_mask_marks_the_steps_deployment_reads(cache):
    """Known answer from the anchor stream itself: an item anchored at tick k on the sample
    sent at a is read at ticks k .. k_next - 1 (k_next: the next newer arrival), each at
    tick + lead, i.e. rollout indices k - a + lead - 1 .. k_next - a + lead - 2."""
    cfg = _tiny(rollout_steps=80, lead_steps=3, bank_duration_s=1.6, streams=1)
    bank = solve_bank(cfg, cache)
    buf = StreamBuffer(bank, normaliser_from_bank(bank), cfg, np.random.default_rng(0))
    p, newest, events, _ = buf.items[0]
    _, omega, _, read = buf.sample(64, cfg.net.window_steps)
    assert read.shape == (64, 80) and set(np.unique(read)) <= {0.0, 1.0}
    expected = set()
    for k in events:
        a = newest[k]
        k_next = k + 1 + int(np.nonzero(newest[k + 1 :] > a)[0][0])
        lo, hi = min(k - a + 2, 79), min(k_next - a + 1, 79)
        expected.add((round(float((k - a - 1) * cfg.net.omega_per_step), 6), lo, hi))
    for row_om, row in zip(omega, read, strict=True):
        on = np.nonzero(row)[0]
        assert np.all(np.diff(on) == 1)  # one run of read steps
        assert (round(float(row_om[0]), 6), on[0], on[-1]) in expected
    # Reads start past the shortest age plus the lead, never at the rollout's first step.
    assert read[:, : 10 + 3 - 1].sum() == 0 and (read.sum(1) > 1).any()


def test_smoke_training_and_checkpoint_round_trip(tmp_path, cache):
    out = tmp_path / "run"
    cfg = _tiny()
    summary = train(cfg, out, cache_dir=cache, log=lambda *a: None)
    assert summary["updates"] == 20 and summary["best"]["update"] in (10, 20)
    rows = (out / "log.csv").read_text().splitlines()
    assert rows[0].startswith("update,loss") and len(rows) >= 3
    last = torch.load(out / "last.pt", weights_only=False)
    assert last["update"] == 20
    sd, net_cfg, meta = load_weights(out / "best.pt")
    assert net_cfg == cfg.net and meta["training"]["seed"] == cfg.seed
    # Resume: the saved state is loaded and training continues to the new budget.
    before = {k: v.clone() for k, v in last["model"].items()}
    summary = train(_tiny(updates=25), out, resume=True, cache_dir=cache, log=lambda *a: None)
    assert summary["updates"] == 25
    after = torch.load(out / "last.pt", weights_only=False)
    assert after["update"] == 25
    assert any(not torch.equal(before[k], after["model"][k]) for k in before)
    assert TrainCfg.from_dict(json.loads((out / "config.json").read_text())).updates == 25
    # Shipping copies a loadable file with the run's summary.
    wdir = tmp_path / "weights"
    ship(out, wdir / "estimator.pt")
    _, _, meta = load_weights(wdir / "estimator.pt")
    assert meta["run_summary"]["updates"] == 25 and meta["training"]["seed"] == cfg.seed


def test_resume_without_a_checkpoint_is_refused(tmp_path, cache):
    with pytest.raises(FileNotFoundError, match="last.pt"):
        train(_tiny(), tmp_path / "empty", resume=True, cache_dir=cache)


def test_cli_train_estimator_smoke(tmp_path, monkeypatch):
    from app.devtools.cli import build_parser

    args = build_parser().parse_args(
        ["train-estimator", "--out", str(tmp_path), "--seed", "3", "--updates", "5"]
    )
    assert args.command == "train-estimator" and args.seed == 3 and args.preset == "cpu"
    bad = build_parser()
    with pytest.raises(SystemExit):
        bad.parse_args(["train-estimator", "--preset", "huge"])


def test_cli_read_weight_reaches_the_config_and_a_bad_one_is_named(tmp_path, capsys, monkeypatch):
    from app.devtools.cli import main
    from drrl_core.training import estimator

    with pytest.raises(SystemExit) as e:
        main(["train-estimator", "--out", str(tmp_path), "--read-weight", "1.5"])
    assert e.value.code == 2 and "read_weight must be in [0, 1], got 1.5" in capsys.readouterr().err
    seen = {}
    monkeypatch.setattr(estimator, "train", lambda cfg, *a, **k: seen.setdefault("cfg", cfg) and {})
    main(["train-estimator", "--out", str(tmp_path), "--read-weight", "0.5", "--updates", "3"])
    assert seen["cfg"].read_weight == 0.5 and seen["cfg"].updates == 3
    assert PRESETS["cpu"].read_weight == 0.0  # the shipped weights' uniform loss
    assert seen["cfg"].val_edge is False
    seen.clear()
    main(["train-estimator", "--out", str(tmp_path), "--val-edge", "--updates", "3"])
    assert seen["cfg"].val_edge is True and not PRESETS["cpu"].val_edge


def test_the_edge_reference_has_the_evaluation_curves_speed_and_not_its_path():
    from drrl_core.references import lissajous
    from drrl_core.training.estimator_validation import (
        EDGE_REF,
        edge_lissajous,
        validation_protocol,
        validation_refs,  # fmt: skip
    )

    s = np.linspace(0.0, 200.0, 200_001)  # long enough for every phase to line up
    ev = lissajous().path(s)
    ed = edge_lissajous(np.random.default_rng([300, 0x13])).path(s)
    amp = lambda x: (x.max(0) - x.min(0)) / 2  # noqa: E731
    np.testing.assert_allclose(amp(ed), amp(ev), rtol=1e-3)
    speed = lambda x: np.linalg.norm(np.diff(x, axis=0), axis=1).max() / (s[1] - s[0])  # noqa: E731
    assert speed(ed) == pytest.approx(speed(ev), rel=0.02)
    assert np.abs(ed[:5000] - ev[:5000]).max() > 0.05  # another path at the same speed
    assert validation_refs(_tiny()) == validation_refs(_tiny())[:3]
    assert validation_refs(_tiny(val_edge=True))[-1] == EDGE_REF
    assert validation_protocol(_tiny(val_edge=True)) != validation_protocol(_tiny())
    six = _tiny(val_edge=True, val_edge_draws=6)
    assert validation_refs(six)[3] == EDGE_REF and len(set(validation_refs(six))) == 9
    protocols = {validation_protocol(_tiny(val_edge=True, val_edge_draws=n)) for n in (1, 2, 6)}
    assert len(protocols) == 3  # a resume never keeps a best scored on other draws
    with pytest.raises(ValueError, match="val_edge_draws must be an integer >= 1, got 0"):
        _tiny(val_edge=True, val_edge_draws=0)


@pytest.mark.slow
def test_the_edge_validation_ranks_two_networks_as_the_main_table_does():
    """Known answer: the read-loss network (results/estimator/training-read-loss/seed8) read
    22-37 % worse than the shipped one on the main table while the three validation
    references ranked it 2.5 % better; the edge reference alone must rank it worse. Over
    the edge path's first 4 s (the shipped network reads 0.80 of the other's error there,
    0.795 over the cpu preset's 8 s: half the time, the same margin)."""
    import dataclasses
    from pathlib import Path

    from drrl_core import ik
    from drrl_core.controllers.weights import WEIGHTS_DIR
    from drrl_core.estimators.lstm import FastARLSTM
    from drrl_core.evaluate import LOOKAHEAD_STEPS
    from drrl_core.timing import CONTROL_PERIOD_S, steps_of
    from drrl_core.training.estimator_validation import (
        EDGE_REF,
        EDGE_SEED,
        edge_lissajous,
        validate,
    )

    cfg = dataclasses.replace(PRESETS["cpu"], val_duration_s=4.0)
    ref = edge_lissajous(np.random.default_rng([EDGE_SEED, 0x13]))  # as validation_paths does
    steps = steps_of(cfg.val_duration_s) + LOOKAHEAD_STEPS
    edge = [(EDGE_REF, ik.solve_path(ref, steps, CONTROL_PERIOD_S, ik.LeaderIK()))]
    read = Path(__file__).parents[1] / "results/estimator/training-read-loss/seed8/best.pt"
    score = {
        name: validate(FastARLSTM(*load_weights(f)[:2]), edge, cfg)["val_mean_m"]
        for name, f in (("shipped", WEIGHTS_DIR / "estimator.pt"), ("read", read))
    }
    assert score["shipped"] < 0.9 * score["read"], score


def test_a_fine_tune_starts_from_its_init_and_keeps_its_normaliser(tmp_path, cache):
    first = tmp_path / "first"
    train(_tiny(updates=10), first, cache_dir=cache, log=lambda *a: None)
    init_sd, _, init_meta = load_weights(first / "best.pt")
    # Zero updates past the start: the fine-tune's best checkpoint is its init, to the bit,
    # though its own seed draws another bank (and so another bank normaliser).
    ft = tmp_path / "ft"
    cfg = _tiny(updates=1, lr=1e-12, seed=5, init=str(first / "best.pt"))
    train(cfg, ft, cache_dir=cache, log=lambda *a: None)
    sd, _, meta = load_weights(ft / "best.pt")
    assert meta["normaliser"] == init_meta["normaliser"]
    assert meta["training"]["config"]["init"] == str(first / "best.pt")
    for k in ("state_mean", "state_std", "delta_scale"):
        assert torch.equal(sd[k], init_sd[k])
    drift = max(float((sd[k] - init_sd[k]).abs().max()) for k in sd)
    assert drift < 1e-6
    # A different shape is refused before any bank is solved, naming what differs.
    wide = _tiny(net=LSTMNetCfg(hidden=16, head_hidden=8, window_steps=8), init=cfg.init)
    with pytest.raises(ValueError, match=r"different network .*'hidden': \(8, 16\)"):
        train(wide, tmp_path / "wide", cache_dir=tmp_path / "no-cache", log=lambda *a: None)
    assert not (tmp_path / "no-cache").exists()
    with pytest.raises(ValueError, match="--init: estimator weights file not found"):
        train(_tiny(init=str(tmp_path / "none.pt")), tmp_path / "none", cache_dir=cache)


def test_cli_fine_tune_flags_reach_the_config(tmp_path, monkeypatch):
    from app.devtools.cli import main
    from drrl_core.training import estimator

    seen = {}
    monkeypatch.setattr(estimator, "train", lambda cfg, *a, **k: seen.setdefault("cfg", cfg) and {})
    main(["train-estimator", "--out", str(tmp_path), "--init", "w.pt", "--lr", "2e-4",
          "--teacher-decay", "0.99", "--updates", "3"])  # fmt: skip
    c = seen["cfg"]
    assert (c.init, c.lr, c.teacher_decay, c.updates) == ("w.pt", 2e-4, 0.99, 3)
    assert PRESETS["cpu"].init is None
    seen.clear()
    main(["train-estimator", "--out", str(tmp_path), "--val-edge", "--val-edge-draws", "6"])
    assert (seen["cfg"].val_edge, seen["cfg"].val_edge_draws) == (True, 6)
    assert seen["cfg"].bank.drag == 0  # the shipped weights' bank
    seen.clear()
    main(["train-estimator", "--out", str(tmp_path), "--bank-drag", "12"])
    assert seen["cfg"].bank_drag == 12 and seen["cfg"].bank.counts["drag"] == 12


def test_cli_edge_draws_without_the_edge_validation_are_refused(tmp_path, capsys):
    from app.devtools.cli import main

    with pytest.raises(SystemExit) as e:
        main(["train-estimator", "--out", str(tmp_path), "--val-edge-draws", "6"])
    assert e.value.code == 2 and "--val-edge-draws needs --val-edge" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["train-estimator", "--out", str(tmp_path), "--init", "w.pt", "--ray"])
    assert e.value.code == 2 and "Ray tasks are not sent" in capsys.readouterr().err


def test_the_kalman_stream_reads_a_constant_acceleration():
    """Known answer: on q = q0 + a t^2 / 2 (per joint a), every newly fused sample moves the
    filter's acceleration toward a; a tick holding an old sample keeps the last value."""
    from drrl_core.training.estimator_data import kalman_stream

    a = np.linspace(-2.0, 3.0, 7)
    t = np.arange(600) * 0.004
    q, qd = 0.1 + 0.5 * a * t[:, None] ** 2, a * t[:, None]
    newest = np.maximum(np.arange(600) - 20, -1)
    newest[300:310] = newest[299]  # an outage: no news for ten ticks
    acc = kalman_stream(q, qd, newest)
    assert np.all(acc[:21] == 0.0)  # nothing received yet: the filter rests
    np.testing.assert_allclose(acc[-1], a, atol=0.02 * np.abs(a).max())
    assert np.all(acc[300:310] == acc[299])


def test_a_kalman_input_network_trains_and_runs_as_an_estimator(tmp_path, cache):
    from drrl_core import ik
    from drrl_core.controllers import learned
    from drrl_core.estimators.lstm import FastARLSTM
    from drrl_core.evaluate import simulate
    from drrl_core.loop import LoopCfg
    from drrl_core.references import parse_trajectory

    net = LSTMNetCfg(hidden=8, head_hidden=8, window_steps=8, kalman_inputs=True)
    cfg = _tiny(net=net, updates=12)
    train(cfg, tmp_path, cache_dir=cache, log=lambda *a: None)
    sd, net_cfg, meta = load_weights(tmp_path / "best.pt")
    assert net_cfg.kalman_inputs and len(meta["normaliser"]["accel_std"]) == 7
    assert sd["lstm.weight_ih_l0"].shape[1] == 22
    fast = FastARLSTM(sd, net_cfg)
    path = ik.solve_path(parse_trajectory("figure8", 0), 400, 0.004, ik.LeaderIK())
    with learned.using_net(fast):
        r = simulate("drrl-nominal-lstm", LoopCfg(), path, 300, 0)
    assert r.metrics["steps"] == 300 and np.isfinite(r.metrics["mean_m"])

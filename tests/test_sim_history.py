"""The readers' side of the loop: snapshots wrapping the loop's records, and the stats ring."""

import numpy as np
import pytest

from app.sim.history import History, Snapshot, rest_record
from drrl_core.channel import Received
from drrl_core.controllers import AgentContext, make_controller
from drrl_core.kinematics import TcpKinematics
from drrl_core.leader import LiveLeader
from drrl_core.loop import LoopCfg, StepRecord, TeleopLoop
from drrl_core.operator import TargetGenerator
from drrl_core.timing import CONTROL_PERIOD_S

DT = CONTROL_PERIOD_S


def _record(k: int, error_m: float, age_steps: int) -> StepRecord:
    z = np.zeros(7)
    sample = Received(q=z, qd=z, sent_step=k - age_steps, age_steps=age_steps, new=True)
    x = np.array([0.4, 0.0, 0.4])
    return StepRecord(k, k * DT, z, z, x, z, z, x, error_m, z, sample, False)


class _FakeFk:
    def __init__(self):
        self.calls = 0

    def tcp_m(self, q):
        self.calls += 1
        return np.asarray(q[:3], dtype=float) + 1.0


def test_snapshot_wraps_the_record_and_computes_the_belief_tcps_once():
    fk = _FakeFk()
    rec = _record(5, 0.01, age_steps=30)
    est = np.arange(7.0)
    snap = Snapshot.of_step(rec, est, fk, DT, t_s=2.0, step=500)
    assert snap.record is rec and fk.calls == 2
    assert snap.sample_age_ms == pytest.approx(120.0)
    assert snap.sample_tcp_m == pytest.approx([1.0, 1.0, 1.0])
    assert snap.estimate_tcp_m == pytest.approx([1.0, 2.0, 3.0])
    live = snap.live(paused=True, divergences=2, target_m=np.ones(3))
    assert live.record is rec and live.paused and live.divergences == 2 and fk.calls == 2
    assert not snap.paused  # the per-step snapshot is left as it was
    assert Snapshot.of_step(rec, None, fk, DT, 0.0, 0).estimate_tcp_m is None


def test_rest_record_is_the_loop_at_rest_before_its_next_step():
    cfg = LoopCfg()
    leader = LiveLeader(TargetGenerator(), cfg.period_s, cfg.action_delay_steps)
    loop = TeleopLoop(cfg, make_controller("hold", AgentContext.for_loop(cfg)), leader)
    rec = rest_record(loop)
    assert rec.step == 0 and rec.sample.age_steps == 0 and not rec.diverged
    assert rec.follower_q == pytest.approx(rec.leader_q) and rec.error_m < 1e-6
    assert np.all(rec.follower_qd == 0)
    fk = TcpKinematics()
    assert fk.tcp_m(rec.leader_q) == pytest.approx(rec.leader_x_m, abs=1e-9)
    for _ in range(10):
        loop.step()
    assert rest_record(loop).step == 10


def test_history_keeps_the_window_oldest_first_and_its_stats_match_numpy():
    h = History(DT, window_s=0.04)  # 10 steps
    assert h.n == 10 and h.stats()["samples"] == 0 and h.stats()["mean_error_m"] is None
    rng = np.random.default_rng(0)
    errors, costs = rng.uniform(0, 0.05, 25), rng.uniform(0.1, 2.0, 25)
    fk = _FakeFk()
    for k in range(25):
        snap = Snapshot.of_step(_record(k, errors[k], k % 7), None, fk, DT, (k + 1) * DT, k + 1)
        h.push(snap, costs[k])
    t, e, a, c, ce = h.ordered()
    assert np.isnan(ce).all() and h.stats()["compare_mean_error_m"] is None  # no compare
    assert t == pytest.approx(np.arange(16, 26) * DT)  # the last 10, oldest first
    assert e == pytest.approx(errors[15:]) and c == pytest.approx(costs[15:])
    assert a == pytest.approx([(k % 7) * DT * 1000 for k in range(15, 25)])
    s = h.stats()
    assert s["samples"] == 10 and s["window_s"] == pytest.approx(0.04)
    assert s["mean_error_m"] == pytest.approx(errors[15:].mean())
    assert s["max_error_m"] == pytest.approx(errors[15:].max())
    assert s["p95_error_m"] == pytest.approx(np.sort(errors[15:])[8] * 0.45 +
                                             np.sort(errors[15:])[9] * 0.55)  # fmt: skip
    assert s["step_cost_median_ms"] == pytest.approx(np.median(costs[15:]))
    tc, ec, ac, cc, fc = h.chart(max_points=5)
    assert len(tc) == 5 and tc == pytest.approx(t[::2]) and ec == pytest.approx(e[::2])
    h.clear()
    assert h.stats()["samples"] == 0 and len(h.chart()[0]) == 0


def test_the_newest_received_age_keeps_the_freshest_sample_and_restarts_with_the_loop():
    """Held samples sent at steps -7, 1, 3, 1, -4: the newest received is the one sent at 3
    from step 4 on, however old the held one; a rebuilt loop (its steps restart) forgets
    it."""
    fk = _FakeFk()
    h = History(DT, window_s=1.0)
    for k, age in ((3, 10), (3, 2), (4, 1), (5, 4), (6, 10), (0, 5)):
        h.push(Snapshot.of_step(_record(k, 0.0, age), None, fk, DT, t_s=k * DT, step=k), 0.1)
    got = h.newest_age_ms[:6] / (DT * 1e3)
    np.testing.assert_allclose(got, [10, 2, 1, 2, 3, 5])
    np.testing.assert_allclose(h.stats()["mean_newest_age_ms"], np.mean(got) * DT * 1e3)


def test_the_residual_chart_keeps_the_cancel_and_the_learned_part_apart():
    h = History(DT, window_s=10 * DT)
    fk = _FakeFk()
    z = np.zeros(7)
    plain = {"nominal": z}  # a controller without a residual
    sac = {"nominal": z, "residual": np.full(7, 0.5), "bound": np.ones(7)}  # no cancel
    split = {"nominal": z, "residual": np.full(7, 3.0), "bound": np.ones(7),
             "cancel": np.full(7, 2.0), "learned": np.full(7, 1.0)}  # fmt: skip
    for k, tq in enumerate((plain, sac, split, split)):
        h.push(Snapshot.of_step(_record(k, 0.01, 1), None, fk, DT, t_s=k * DT, step=k,
                                torque_nm=tq), cost_ms=1.0)  # fmt: skip
    t, cancel, learned = h.residual_chart()
    np.testing.assert_allclose(t, np.arange(4) * DT)
    assert cancel.shape == learned.shape == (4, 7)
    assert np.isnan(learned[0]).all() and np.isnan(cancel[:2]).all()
    np.testing.assert_allclose(learned[1:, 0], [0.5, 1.0, 1.0])
    np.testing.assert_allclose(cancel[2:, 3], [2.0, 2.0])

"""What the playground's readers see of the loop: the latest step and the last 10 s of them.

:class:`Snapshot` wraps the loop's own :class:`StepRecord` and adds what only the live
playground knows. The TCPs of what the agent believes (its delayed sample, its estimator's
prediction) are computed here, once per step, so the API and the 3D view show the same
numbers without each running forward kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np

from drrl_core import panda
from drrl_core.channel import Packet, Received
from drrl_core.kinematics import TcpKinematics
from drrl_core.loop import StepRecord, TeleopLoop

STATS_WINDOW_S = 10.0
"""Mean / P95 error and the charts cover the last 10 s of simulated time."""


@dataclass(frozen=True)
class Snapshot:
    """The latest step, for readers (API, stream, viewer)."""

    record: StepRecord
    """The loop's step: both robots, their TCPs and error, the agent's sample."""
    t_s: float
    """Simulated time since the playground started (loop rebuilds do not restart it)."""
    step: int
    """Steps since the playground started."""
    sample_age_ms: float
    sample_tcp_m: np.ndarray
    """TCP of the delayed sample the agent holds (leader base frame)."""
    estimate_tcp_m: np.ndarray | None
    """TCP of the estimator's prediction; None for a controller without one."""
    target_m: np.ndarray | None = None
    paused: bool = False
    realtime_factor: float = 0.0
    divergences: int = 0
    last_divergence: dict | None = None
    run_divergences: int = 0
    torque_nm: dict | None = None
    """The command's parts (AgentInfo.torque_nm) and, for a residual, its ``bound``."""
    gains: dict | None = None
    """Per-joint ``kp`` and ``kd`` where a policy sets them (PMDC)."""
    estimate_q: np.ndarray | None = None
    """The estimator's prediction (joints), for the view's belief arm."""
    compare: dict | None = None
    """The compare follower (A/B) at this step: ``controller``, ``q``, ``qd``, ``x_m``,
    ``error_m``; None when off."""
    recording: dict | None = None
    """The recording running (``id``, ``t_s``, ``steps``), if any."""
    replay: dict | None = None
    """The replay running (:meth:`app.sim.replay.Replay.status`), if any."""

    @classmethod
    def of_step(
        cls,
        rec: StepRecord,
        estimate_q: np.ndarray | None,
        fk: TcpKinematics,
        period_s: float,
        t_s: float,
        step: int,
        torque_nm: dict | None = None,
        gains: dict | None = None,
        compare: dict | None = None,
    ) -> Snapshot:
        return cls(
            record=rec,
            estimate_q=estimate_q,
            compare=compare,
            torque_nm=torque_nm,
            gains=gains,
            t_s=t_s,
            step=step,
            sample_age_ms=rec.sample.age_steps * period_s * 1000.0,
            sample_tcp_m=fk.tcp_m(rec.sample.q),
            estimate_tcp_m=None if estimate_q is None else fk.tcp_m(estimate_q),
        )

    def live(self, **live_fields) -> Snapshot:
        """This step with the runner's current target, pause, pace and counters."""
        return replace(self, **live_fields)


def rest_record(loop: TeleopLoop) -> StepRecord:
    """The loop before its next step as a record: both robots at rest where they are, the
    agent holding the leader's own state (after a build, reset or divergence)."""
    k = loop.step_index
    lq, lqd, _ = loop.leader.state(k)
    lx = loop.leader.tcp_m(k)
    fx = loop.follower_tcp_m()
    sample = Received(q=lq.copy(), qd=lqd.copy(), sent_step=k, age_steps=0, new=True)
    return StepRecord(
        step=k,
        t_s=k * loop.cfg.period_s,
        leader_q=lq.copy(),
        leader_qd=lqd.copy(),
        leader_x_m=np.array(lx),
        follower_q=loop.data.qpos.copy(),
        follower_qd=loop.data.qvel.copy(),
        follower_x_m=fx,
        error_m=float(np.linalg.norm(lx - fx)),
        tau_cmd_nm=np.zeros_like(lq),
        sample=sample,
        diverged=False,
    )


def compare_view(loop: TeleopLoop) -> dict | None:
    """The loop's compare follower as :attr:`Snapshot.compare` (None without one): the
    record of the step just run, or its state at rest (after a start or a reset)."""
    c = loop.compare
    if c is None:
        return None
    rec = loop.compare_record
    if rec is not None:
        return {"controller": c.name, "q": rec.follower_q, "qd": rec.follower_qd,
                "x_m": rec.follower_x_m, "error_m": rec.error_m}  # fmt: skip
    mujoco.mj_kinematics(c.model, c.data)
    x = c.data.site_xpos[c._site].copy()
    error_m = float(np.linalg.norm(loop.leader.tcp_m(loop.step_index) - x))
    return {"controller": c.name, "q": c.data.qpos.copy(), "qd": c.data.qvel.copy(),
            "x_m": x, "error_m": error_m}  # fmt: skip


def _residual_parts(torque: dict | None) -> tuple[np.ndarray, np.ndarray]:
    """(cancel, learned) of one step's torque parts: NaN where the controller has no
    residual; a residual with no hand-written cancel is all learned."""
    nan = np.full(panda.NUM_JOINTS, np.nan)
    if torque is None or torque.get("bound") is None:
        return nan, nan
    if "learned" not in torque:
        return nan, np.asarray(torque["residual"], float)
    return np.asarray(torque["cancel"], float), np.asarray(torque["learned"], float)


class History:
    """A ring of per-step (t, error, sample age, step cost, compare error, fault) over the
    stats window (the compare error is NaN while no compare follower runs), and each step's
    packet (:class:`~drrl_core.channel.Packet`: its send and arrival as step offsets from the
    step, and whether it was lost) for the delay charts (:mod:`app.sim.network`)."""

    def __init__(self, period_s: float, window_s: float = STATS_WINDOW_S):
        self.period_s = period_s
        self.n = int(round(window_s / period_s))
        self.t_s = np.zeros(self.n)
        self.error_m = np.zeros(self.n)
        self.age_ms = np.zeros(self.n)
        self.newest_age_ms = np.zeros(self.n)
        self.cost_ms = np.zeros(self.n)
        self.compare_m = np.full(self.n, np.nan)
        self.fault = np.zeros(self.n, bool)
        self.sent_off = np.zeros(self.n, np.int64)
        self.arrival_off = np.zeros(self.n, np.int64)
        self.lost = np.zeros(self.n, bool)
        # A residual agent's hand-written cancel and learned correction per joint (Nm; NaN
        # for a controller without one, and the cancel for a residual without one).
        self.cancel_nm = np.full((self.n, panda.NUM_JOINTS), np.nan)
        self.learned_nm = np.full((self.n, panda.NUM_JOINTS), np.nan)
        self.count = 0
        self._newest_sent = None  # (loop step, newest send step received by then)

    def clear(self) -> None:
        self.count = 0
        self._newest_sent = None

    def _newest_received_age_steps(self, rec) -> int:
        """The age of the newest sample received so far (by send time; a rebuilt loop
        restarts its steps and its memory): under ``resample`` the receiver hands over
        samples of every age, but a predictor can keep the newest it has seen."""
        k, sent = rec.step, rec.sample.sent_step
        last = self._newest_sent
        if last is not None and k >= last[0]:
            sent = max(sent, last[1])
        self._newest_sent = (k, sent)
        return k - sent

    def push(self, snap: Snapshot, cost_ms: float, packet: Packet | None = None,
             fault: bool = False) -> None:  # fmt: skip
        i = self.count % self.n
        self.t_s[i] = snap.t_s
        self.error_m[i] = snap.record.error_m
        self.age_ms[i] = snap.sample_age_ms
        self.newest_age_ms[i] = self._newest_received_age_steps(snap.record) * self.period_s * 1e3
        self.cost_ms[i] = cost_ms
        self.compare_m[i] = np.nan if snap.compare is None else snap.compare["error_m"]
        self.fault[i] = fault
        k = snap.record.step
        if packet is None:  # no packet logged: one sent and delivered at once
            packet = Packet(k, k, False)
        self.sent_off[i] = packet.sent_step - k
        self.arrival_off[i] = packet.arrival_step - k
        self.lost[i] = packet.lost
        self.cancel_nm[i], self.learned_nm[i] = _residual_parts(snap.torque_nm)
        self.count += 1

    def _index(self, window_steps: int | None = None) -> np.ndarray:
        m = min(self.count, self.n, self.n if window_steps is None else window_steps)
        return np.arange(self.count - m, self.count) % self.n

    def ordered(self) -> tuple[np.ndarray, ...]:
        """(t s, error m, sample age ms, step cost ms, compare error m), oldest first."""
        idx = self._index()
        return (self.t_s[idx], self.error_m[idx], self.age_ms[idx], self.cost_ms[idx],
                self.compare_m[idx])  # fmt: skip

    def chart(self, max_points: int = 500) -> tuple[np.ndarray, ...]:
        """(t s, error m, sample age ms, compare error m, fault), thinned to about
        ``max_points``; ``fault`` marks the points where a fault acted in the stride they
        stand for (a short burst is not thinned away)."""
        idx = self._index()
        stride = max(1, len(idx) // max_points)
        fault = self.fault[idx]
        if stride > 1 and len(idx):
            pad = (-len(fault)) % stride
            fault = np.concatenate([fault, np.zeros(pad, bool)]).reshape(-1, stride).any(1)
        else:
            fault = fault[::stride]
        take = idx[::stride]
        return (self.t_s[take], self.error_m[take], self.age_ms[take], self.compare_m[take],
                fault[: len(take)])  # fmt: skip

    def residual_chart(self, max_points: int = 500) -> tuple[np.ndarray, ...]:
        """(t s, cancel Nm (points, joints), learned Nm (points, joints)) over the window,
        thinned to about ``max_points``: the residual's two parts as time series."""
        idx = self._index()
        take = idx[:: max(1, len(idx) // max_points)]
        return self.t_s[take], self.cancel_nm[take], self.learned_nm[take]

    def packets(self, window_s: float) -> tuple[np.ndarray, ...]:
        """(t s, send offset, arrival offset, lost) of the steps of the last ``window_s``."""
        idx = self._index(int(round(window_s / self.period_s)))
        return self.t_s[idx], self.sent_off[idx], self.arrival_off[idx], self.lost[idx]

    def ages_steps(self) -> np.ndarray:
        """The held samples' ages over the window, in whole control periods."""
        return np.rint(self.age_ms[self._index()] / (self.period_s * 1000.0)).astype(np.int64)

    def stats(self) -> dict:
        """Mean / P95 / max error, mean sample age (held, and of the newest sample received
        so far) and step cost over the window, and the
        compare follower's mean / P95 error over the steps it ran (None without one)."""
        t, e, a, c, ce = self.ordered()
        if len(e) == 0:
            return {"window_s": 0.0, "samples": 0, "mean_error_m": None, "p95_error_m": None,
                    "max_error_m": None, "mean_sample_age_ms": None,
                    "mean_newest_age_ms": None,
                    "step_cost_median_ms": None, "step_cost_p99_ms": None,
                    "compare_mean_error_m": None, "compare_p95_error_m": None}  # fmt: skip
        ce = ce[np.isfinite(ce)]
        return {
            "compare_mean_error_m": float(np.mean(ce)) if len(ce) else None,
            "compare_p95_error_m": float(np.percentile(ce, 95)) if len(ce) else None,
            "window_s": float(t[-1] - t[0] + self.period_s),
            "samples": int(len(e)),
            "mean_error_m": float(np.mean(e)),
            "p95_error_m": float(np.percentile(e, 95)),
            "max_error_m": float(np.max(e)),
            "mean_sample_age_ms": float(np.mean(a)),
            "mean_newest_age_ms": float(np.mean(self.newest_age_ms[self._index()])),
            "step_cost_median_ms": float(np.median(c)),
            "step_cost_p99_ms": float(np.percentile(c, 99)),
        }

"""The estimator's training data: delay realisations over a bank of leader paths, replayed.

Each stream pairs a bank path with one of the paper's three delay settings under one of the
two receivers and a new channel seed, run through the project's own
:class:`~drrl_core.channel.StateChannel`. A circular buffer holds ``streams`` of them; one is
replaced every ``refresh_every`` updates (the paper's on-the-fly collection at constant
memory). An item is an anchor event (a tick at which a newer sample arrived): the window of
``window_steps`` stream inputs ending there and the true leader states of the
``rollout_steps`` steps after the anchor's send time, the autoregressive targets, and a mask
of the rollout steps the deployed estimator reads from that anchor: at each tick until the
next newer sample arrives, the step at the tick plus the lead (the time the torque acts).
Under the paper's delays (40-240 ms) these are steps 23-73 of the 80; the first 22 are
never read.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Protocol

import numpy as np

from drrl_core.channel import PAPER_DELAYS, RECEIVERS, ChannelCfg, StateChannel
from drrl_core.estimators.kalman import KalmanExtrapolator
from drrl_core.estimators.lstm_net import INPUT_DIM, STATE_DIM, LSTMNetCfg, Normaliser
from drrl_core.panda import NUM_JOINTS
from drrl_core.timing import CONTROL_PERIOD_S


class StreamCfg(Protocol):
    """What the buffer reads of the training config
    (:class:`~drrl_core.training.estimator.TrainCfg`)."""

    net: LSTMNetCfg
    rollout_steps: int
    seed: int
    streams: int
    lead_steps: int


def normaliser_from_bank(bank: dict, kalman_inputs: bool = False) -> Normaliser:
    """Joint-wise statistics of the bank (with ``kalman_inputs``, its accelerations' spread
    too: the unit of the Kalman input)."""
    s = np.concatenate([bank["q"], bank["qd"]], axis=-1).astype(np.float64)
    d = np.diff(s, axis=1).reshape(-1, STATE_DIM)
    s = s.reshape(-1, STATE_DIM)
    accel_std = None
    if kalman_inputs:
        qdd = d[:, NUM_JOINTS:] / CONTROL_PERIOD_S
        accel_std = qdd.std(0) + 1e-6
    return Normaliser(s.mean(0), s.std(0) + 1e-6, d.std(0) + 1e-9, accel_std)


def kalman_stream(q: np.ndarray, qd: np.ndarray, newest: np.ndarray) -> np.ndarray:
    """(T, 7): the acceleration of the deployed Kalman filter after it has fused the newest
    sample of each tick (what :class:`~drrl_core.estimators.lstm.LSTMEstimator` feeds a
    ``kalman_inputs`` network), from a filter at rest in ``q[0]``."""
    kf = KalmanExtrapolator(period_s=CONTROL_PERIOD_S)
    kf.reset(np.asarray(q[0], np.float64))
    out = np.zeros((len(newest), q.shape[1]))
    for k, a in enumerate(newest):
        if a > kf.t_step:
            kf.observe(SimpleNamespace(sent_step=int(a), q=q[a].astype(np.float64),
                                       qd=qd[a].astype(np.float64)))  # fmt: skip
        out[k] = kf.x[:, 2]
    return out


def anchor_stream(q: np.ndarray, qd: np.ndarray, delay: str, receiver: str, seed: int):
    """Send step of the newest sample received by each tick (the estimator's anchor)."""
    ch = StateChannel(ChannelCfg(delay, receiver, 0.0, CONTROL_PERIOD_S), dim=q.shape[1])
    ch.reset(q[0], seed)
    newest = np.empty(len(q), dtype=np.int64)
    best = -1
    for k in range(len(q)):
        best = max(best, ch.step(q[k], qd[k]).sent_step)
        newest[k] = best
    return newest


class StreamBuffer:
    """Circular replay buffer of delay realisations over the bank (see the module doc)."""

    def __init__(self, bank: dict, norm: Normaliser, cfg: StreamCfg, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.q, self.qd = bank["q"], bank["qd"]
        s = np.concatenate([self.q, self.qd], axis=-1).astype(np.float64)
        self.s = ((s - norm.state_mean) / norm.state_std).astype(np.float32)  # (P, T, 14)
        self.T = self.s.shape[1]
        self.w = cfg.net.omega_per_step
        self.accel_std = norm.accel_std if cfg.net.kalman_inputs else None
        if cfg.net.kalman_inputs and self.accel_std is None:
            raise ValueError("kalman_inputs needs the normaliser's accel_std")
        self.items: list[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]] = []
        self._next = 0
        self._count = 0
        for _ in range(cfg.streams):
            self.refresh()

    def refresh(self) -> None:
        """Replace the oldest stream (or add one) with a fresh realisation."""
        p = int(self.rng.integers(len(self.s)))
        delay = list(PAPER_DELAYS)[int(self.rng.integers(len(PAPER_DELAYS)))]
        receiver = RECEIVERS[int(self.rng.integers(len(RECEIVERS)))]
        seed = 10_000 + self.cfg.seed * 1_000_003 + self._count  # never an evaluation seed
        self._count += 1
        newest = anchor_stream(self.q[p], self.qd[p], delay, receiver, seed)
        k = np.arange(self.T)
        lo = self.cfg.net.window_steps + self.cfg.net.window_jitter_steps - 2
        hi = self.T - self.cfg.rollout_steps - 1
        event = np.nonzero((np.diff(newest, prepend=-2) > 0) & (k >= lo) & (k < hi))[0]
        kal = None
        if self.accel_std is not None:
            acc = kalman_stream(self.q[p], self.qd[p], newest) / self.accel_std
            kal = acc.astype(np.float32)
        item = (p, newest, event, kal)
        if len(self.items) < self.cfg.streams:
            self.items.append(item)
        else:
            self.items[self._next] = item
            self._next = (self._next + 1) % self.cfg.streams

    def sample(self, batch: int, window_steps: int):
        """(window (B, W, input_dim), omega_roll (B, H), target (B, H, 14), read (B, H)) as
        float32 arrays; ``read`` is 1 on the rollout steps deployment reads (the module doc)."""
        W, H = window_steps, self.cfg.rollout_steps
        idx = self.rng.integers(len(self.items), size=batch)
        win = np.empty((batch, W, self.cfg.net.input_dim), np.float32)
        omega = np.empty((batch, H), np.float32)
        tgt = np.empty((batch, H, STATE_DIM), np.float32)
        read = np.zeros((batch, H), np.float32)
        for b, i in enumerate(idx):
            p, newest, event, kal = self.items[i]
            k = int(event[self.rng.integers(len(event))])
            ticks = np.arange(k - W + 1, k + 1)
            j = newest[ticks]
            win[b, :, :STATE_DIM] = self.s[p, np.maximum(j, 0)]
            win[b, :, STATE_DIM] = (ticks - j) * self.w
            if kal is not None:
                win[b, :, INPUT_DIM:] = kal[ticks]
            a = int(newest[k])
            age = k - a
            omega[b] = (age - 1 - np.arange(H)) * self.w
            tgt[b] = self.s[p, a + 1 : a + 1 + H]
            # Ticks k .. k_next - 1 read the state at tick + lead: rollout index tick + lead
            # - a - 1 (pred[i] is the state at a + 1 + i), capped as the estimator caps it.
            later = np.nonzero(newest[k + 1 :] > a)[0]
            k_next = k + 1 + (int(later[0]) if len(later) else 0)
            lo = min(age + self.cfg.lead_steps - 1, H - 1)
            hi = min(k_next - 1 - a + self.cfg.lead_steps - 1, H - 1)
            read[b, lo : hi + 1] = 1.0
        return win, omega, tgt, read

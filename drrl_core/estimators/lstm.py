"""The LSTM autoregressive leader-state estimator of DR-RL (Section 3.1), run in real time.

The network is :mod:`drrl_core.estimators.lstm_net`; this module runs it beside the follower.

The stream (our formulation of Z(t)). At every control tick the encoder reads one sample:
the newest leader state ever received (by send time), with its current age. Under the
paper's ``resample`` receiver the held sample's age is redrawn each step and can jump back
in time; an older sample carries no news (as in the ``extrapolate`` baseline), so the anchor
is the newest one. The stream advances one sample per tick, so the encoder's state is kept
incrementally instead of re-encoding a window at every anchor (64 LSTM steps, about 3 ms
here). One LSTM run over the whole stream is not the state training produced (windows
from a zero state): its estimate error was 3x the windowed one. So the estimator keeps
``ceil((W + d) / d)`` staggered encoders (17 for W = 64, d = 4), each restarted from zero
every ``P = 17 d`` ticks at offsets d apart, advanced together by one matrix product per
tick; at any tick one of them has read exactly the last W to W + d - 1 ticks, and training
jitters its window length over that range.

Anchored rollout (Sec. 3.1.2). When a newer sample arrives, the old rollout is discarded
and a new one starts from that anchor, with the LSTM state of the window ending at it, and
runs at the control rate to the target time (now + ``lead_steps``: the time the torque
acts; the paper's "now" is lead 0). Between arrivals the rollout advances one step per tick.
The horizon from the anchor is capped (``max_horizon_steps``: the maximum delay plus the
lead); past it the estimate holds, so an outage stays safe. During the rollout the input's
omega is the predicted state's age relative to the anchor's arrival tick (negative past
"now"). The acceleration for Eq. (4)'s feed-forward is the rollout's last finite difference
of qd. A network trained with ``kalman_inputs`` also reads the acceleration of a Kalman filter
(:class:`~drrl_core.estimators.kalman.KalmanExtrapolator`, its own instance, fed the same
samples) at the anchor, with every stream input and held through the rollout, as in
training.

``FastARLSTM`` is the same network as fused numpy matrix-vector products (one ``tanh`` for
all four gates, one stacked projection of each input for the gates, head and skip, alpha
and the scales folded into the head), for real-time inference: ``drrl bench`` measures the
estimator at 0.13 ms median per step under ``paper-var`` + ``resample``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drrl_core.estimators.base import EstimatorInput, LeaderEstimate
from drrl_core.estimators.blend import ReanchorBlend
from drrl_core.estimators.kalman import KalmanExtrapolator
from drrl_core.estimators.lstm_net import INPUT_DIM, KALMAN_DIM, STATE_DIM, LSTMNetCfg


class FastARLSTM:
    """The trained network as fused float64 numpy matrix-vector products, batch 1.

    Per LSTM layer the input and recurrent weights are stacked into one matrix; the rows of
    the i, f, o gates are pre-scaled by 1/2 so one ``tanh`` gives every gate
    (sigmoid(x) = (1 + tanh(x/2)) / 2). alpha and the increment's scale are folded into the
    head's last layer and the skip.
    """

    def __init__(self, state_dict: dict, cfg: LSTMNetCfg):
        self.cfg = cfg
        H = cfg.hidden
        sd = {k: np.asarray(v.detach().cpu().numpy(), np.float64) for k, v in state_dict.items()}
        gate_scale = np.concatenate([np.full(H, 0.5), np.full(H, 0.5), np.ones(H), np.full(H, 0.5)])
        self.W, self.b = [], []
        for layer in range(cfg.layers):
            w = np.hstack([sd[f"lstm.weight_ih_l{layer}"], sd[f"lstm.weight_hh_l{layer}"]])
            b = sd[f"lstm.bias_ih_l{layer}"] + sd[f"lstm.bias_hh_l{layer}"]
            self.W.append(np.ascontiguousarray(w * gate_scale[:, None]))
            self.b.append(b * gate_scale)
        n_in = [cfg.input_dim] + [H] * (cfg.layers - 1)
        self._Wx = [w[:, :n] for w, n in zip(self.W, n_in, strict=True)]
        self._WhT = [np.ascontiguousarray(w[:, n:].T) for w, n in zip(self.W, n_in, strict=True)]
        W1, self.b1 = sd["head.0.weight"], sd["head.0.bias"]
        scale = math.exp(float(sd["log_alpha"])) * sd["delta_scale"]
        self.W2 = sd["head.2.weight"] * scale[:, None]
        self.b2 = sd["head.2.bias"] * scale
        wskip = sd["skip.weight"] * scale[:, None]
        self.state_mean, self.state_std = sd["state_mean"], sd["state_std"]
        self.accel_std = sd.get("accel_std")  # with kalman_inputs: the Kalman input's unit
        self._Wh = [np.ascontiguousarray(w[:, n:]) for w, n in zip(self.W, n_in, strict=True)]
        self._W1h = np.ascontiguousarray(W1[:, :H])
        # Every matrix that reads an input x (layer 0's gates, the head's first layer, the
        # skip) stacked: one matrix-vector product per input.
        self._P = np.ascontiguousarray(np.vstack([self._Wx[0], W1[:, H:], wskip]))
        self._n_gate, self._n_head = 4 * H, 4 * H + cfg.head_hidden

    def zero_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(h, c), each (layers, hidden)."""
        L, H = self.cfg.layers, self.cfg.hidden
        return np.zeros((L, H)), np.zeros((L, H))

    def project(self, x: np.ndarray) -> np.ndarray:
        """The input's projections: (layer-0 gates, head layer 1, skip)."""
        return self._P @ x

    def cell_p(self, px: np.ndarray, h: np.ndarray, c: np.ndarray):
        """One LSTM step of every layer from ``px = project(x)``; new (h, c) arrays."""
        H = self.cfg.hidden
        h_new, c_new = np.empty_like(h), np.empty_like(c)
        zx = px[: self._n_gate]
        for layer in range(self.cfg.layers):
            if layer:
                zx = self._Wx[layer] @ h_new[layer - 1]
            t = np.tanh(zx + self._Wh[layer] @ h[layer] + self.b[layer])
            g = 0.5 * t + 0.5  # sigmoid of the i, f, o gates (rows pre-scaled by 1/2)
            c_new[layer] = g[H : 2 * H] * c[layer] + g[:H] * t[2 * H : 3 * H]
            h_new[layer] = g[3 * H :] * np.tanh(c_new[layer])
        return h_new, c_new

    def increment_p(self, h_top: np.ndarray, px: np.ndarray) -> np.ndarray:
        """alpha * v (Eq. 8) in normalised state units, from ``px = project(x)``."""
        a = self._W1h @ h_top + px[self._n_gate : self._n_head] + self.b1
        # Mish(a) = a tanh(softplus(a)) = a n / (n + 2) with n = e^a (e^a + 2); past a = 20
        # the ratio is 1 to double precision (torch's softplus is linear there too).
        e = np.exp(np.minimum(a, 20.0))
        n = e * (e + 2.0)
        return self.W2 @ (a * n / (n + 2.0)) + self.b2 + px[self._n_head :]

    def cell(self, x: np.ndarray, h: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One LSTM step of every layer; returns new (h, c) arrays (inputs are not changed)."""
        return self.cell_p(self.project(x), h, c)

    def increment(self, h_top: np.ndarray, x: np.ndarray) -> np.ndarray:
        """alpha * v (Eq. 8) in normalised state units."""
        return self.increment_p(h_top, self.project(x))

    def cell_batch(self, x: np.ndarray, h: np.ndarray, c: np.ndarray) -> None:
        """One LSTM step of M encoders that read the same input ``x`` (15,); ``h`` and ``c``
        are (layers, M, hidden), updated in place. One matrix product for all of them."""
        H = self.cfg.hidden
        for layer in range(self.cfg.layers):
            zx = self._Wx[layer] @ x if layer == 0 else h[layer - 1] @ self._Wx[layer].T
            t = np.tanh(h[layer] @ self._WhT[layer] + zx + self.b[layer])
            g = 0.5 * t + 0.5
            c[layer] = g[:, H : 2 * H] * c[layer] + g[:, :H] * t[:, 2 * H : 3 * H]
            h[layer] = g[:, 3 * H :] * np.tanh(c[layer])

    def normalise(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return (np.concatenate((q, qd)) - self.state_mean) / self.state_std

    def kalman_input(self, qdd: np.ndarray) -> np.ndarray:
        """The Kalman acceleration as the network reads it (empty without kalman_inputs)."""
        if self.accel_std is None:
            return np.zeros(0)
        return np.asarray(qdd, float) / self.accel_std

    def denormalise(self, s: np.ndarray) -> np.ndarray:
        return s * self.state_std + self.state_mean

    def rollout(self, window: np.ndarray, omega_roll: np.ndarray) -> np.ndarray:
        """The torch ``forward`` without teacher forcing, for one window (W, input_dim)."""
        h, c = self.zero_state()
        for x in window:
            h, c = self.cell(x, h, c)
        x = window[-1]
        s, held = x[:STATE_DIM], x[INPUT_DIM:]
        out = []
        for i in range(len(omega_roll)):
            s = s + self.increment(h[-1], x)
            out.append(s)
            if i == len(omega_roll) - 1:
                break
            x = np.concatenate((s, omega_roll[i : i + 1], held))
            h, c = self.cell(x, h, c)
        return np.array(out)


@dataclass(frozen=True)
class LSTMEstimatorCfg:
    """How the trained network is run as an estimator."""

    max_horizon_steps: int = 73
    """Cap of the rollout's length from its anchor: the largest paper delay (240 ms = 60
    steps) plus the 13-step lead. Past it the estimate holds (an outage stays safe)."""
    mode: str = "rollout"
    """``rollout`` (Sec. 3.1.2) or ``hold``: one step forward per arrival, held in between
    (the single-step predictor the paper argues against; an ablation)."""
    blend_steps: float = 0.0
    """Time constant (control periods) of the re-anchor blend: at a re-anchor the gap between
    the old estimate (carried one step on) and the new rollout's decays as exp(-j / this) over
    the j ticks since, instead of reaching the law as one torque step. 0: no blend."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.blend_steps) and self.blend_steps >= 0):
            raise ValueError(f"blend_steps must be >= 0, got {self.blend_steps}")
        if not (isinstance(self.max_horizon_steps, int) and self.max_horizon_steps >= 1):
            raise ValueError(
                f"max_horizon_steps must be an integer >= 1, got {self.max_horizon_steps}"
            )
        if self.mode not in ("rollout", "hold"):
            raise ValueError(f"mode must be 'rollout' or 'hold', got {self.mode!r}")


class LSTMEstimator:
    """The Estimator protocol over :class:`FastARLSTM` (see the module docstring)."""

    privileged = False

    def __init__(self, net: FastARLSTM, cfg: LSTMEstimatorCfg = LSTMEstimatorCfg(), name="lstm"):
        self.net = net
        self.cfg = cfg
        self.name = name
        self._dt = net.cfg.period_s
        self._w = net.cfg.omega_per_step
        self._blend = ReanchorBlend(cfg.blend_steps, self._dt)

    def reset(self, q0: np.ndarray) -> None:
        q0 = np.asarray(q0, float)
        nc = self.net.cfg
        self._dof = len(q0)
        self._d, self._win = nc.window_jitter_steps, nc.window_steps
        self._period = nc.encoders * self._d
        shape = (nc.layers, nc.encoders, nc.hidden)
        self._eh, self._ec = np.zeros(shape), np.zeros(shape)
        self._anchor_step = -1  # the pre-filled start state counts as sent at step -1
        self._anchor = self.net.normalise(q0, np.zeros_like(q0))
        self._anchor_q, self._anchor_qd = q0.copy(), np.zeros_like(q0)
        self._kf = KalmanExtrapolator(period_s=self._dt) if nc.kalman_inputs else None
        if self._kf is not None:
            self._kf.reset(q0)
        self._held = self.net.kalman_input(np.zeros(KALMAN_DIM)) if self._kf else np.zeros(0)
        # Before step 0 the leader rests in q0: fill the encoders with that stream.
        x_rest = np.concatenate((self._anchor, [self._w], self._held))
        for t in range(-self._period, 0):
            self._encode(t, x_rest)
        self._start_rollout(0)
        self.rollouts = 0  # re-anchors so far (for tests and diagnostics)
        self._blend.reset(self._dof)

    def _encode(self, k: int, x: np.ndarray) -> None:
        """Staggered encoders: encoder m restarts from a zero state at the ticks k with
        (k - m d) mod P = 0, so at every tick one of them has read a window of W to W + d - 1
        ticks, the lengths training used (an LSTM run over the whole stream drifts away
        from the windowed states it was trained on)."""
        m = (k % self._period) // self._d
        if k % self._d == 0:
            self._eh[:, m] = 0.0
            self._ec[:, m] = 0.0
        self.net.cell_batch(x, self._eh, self._ec)

    def _window_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(h, c) of the encoder whose window ending at tick k is W to W + d - 1 long."""
        u = (k - self._win + 1) % self._period
        m = u // self._d
        self.last_window_steps = self._win + u % self._d
        return self._eh[:, m].copy(), self._ec[:, m].copy()

    def _start_rollout(self, step: int) -> None:
        """Discard the old rollout and restart it at the anchor (Sec. 3.1.2)."""
        self._r_h, self._r_c = self._window_state(step)  # the window ending at the anchor
        self._r_x = np.concatenate(
            (self._anchor, [(step - self._anchor_step) * self._w], self._held)
        )
        self._r_s = self._anchor
        self._r_prev = self._anchor
        self._r_len = 0  # steps rolled past the anchor
        self._r_origin = (
            step  # the tick the anchor arrived (omega of rollout inputs is relative to it)
        )

    def _advance(self) -> None:
        """One autoregressive step: Eq. (8) on the running rollout."""
        if self._r_len > 0:
            # The input of step i is the predicted state i with its age at the anchor tick.
            age = self._r_origin - (self._anchor_step + self._r_len)
            self._r_x = np.concatenate((self._r_s, [age * self._w], self._held))
            px = self.net.project(self._r_x)
            self._r_h, self._r_c = self.net.cell_p(px, self._r_h, self._r_c)
        else:
            px = self.net.project(self._r_x)
        self._r_prev = self._r_s
        self._r_s = self._r_s + self.net.increment_p(self._r_h[-1], px)
        self._r_len += 1

    @property
    def reanchor_gap_q(self) -> np.ndarray:
        """The part of the last re-anchor's jump (rad per joint) the blend still holds back:
        what a residual sees of how far the new anchor moved the estimate."""
        return self._blend.gap[0]

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate:
        return self._blend.apply(*self._estimate(inp))

    def _estimate(self, inp: EstimatorInput) -> tuple[LeaderEstimate, bool]:
        """The rollout's estimate, and whether it re-anchored this tick."""
        s = inp.sample
        k = inp.step
        new = s.sent_step > self._anchor_step
        if new:
            self._anchor_step = s.sent_step
            self._anchor_q, self._anchor_qd = np.asarray(s.q, float), np.asarray(s.qd, float)
            self._anchor = self.net.normalise(self._anchor_q, self._anchor_qd)
            if self._kf is not None:
                self._kf.observe(s)
                self._held = self.net.kalman_input(self._kf.x[:, 2])
        # The stream: the newest sample with its age now, one LSTM step per tick.
        age_in = [(k - self._anchor_step) * self._w]
        self._encode(k, np.concatenate((self._anchor, age_in, self._held)))
        if new:
            self._start_rollout(k)
            self.rollouts += 1
        if self.cfg.mode == "hold":
            if self._r_len == 0:
                self._advance()  # one step forward per arrival, then held
            target = self._r_len
        else:
            target = min(k + inp.lead_steps - self._anchor_step, self.cfg.max_horizon_steps)
            while self._r_len < target:
                self._advance()
        if self._r_len == 0:
            est = LeaderEstimate(self._anchor_q.copy(), self._anchor_qd.copy(), np.zeros(self._dof))
            return est, new
        st = self.net.denormalise(self._r_s)
        prev = self.net.denormalise(self._r_prev)
        n = self._dof
        if self._r_len >= self.cfg.max_horizon_steps and self.cfg.mode == "rollout":
            qdd = np.zeros(n)  # held at the cap: no acceleration to feed forward
        else:
            qdd = (st[n:] - prev[n:]) / self._dt
        return LeaderEstimate(st[:n], st[n:], qdd), new

"""The LSTM autoregressive leader-state estimator of DR-RL (Section 3.1), and its fast path.

Network (Sec. 3.1.1). An LSTM reads the stream of received samples s = (q, qd, omega_s)
(15 numbers; omega_s is the sample's age in units of 100 ms). A feed-forward head with Mish
maps the hidden state to a velocity-like increment v_k, composed with the previous state by
the explicit Euler update of Eq. (8): s_hat_k = s_{k-1} + alpha * v_k, alpha learnable
(init 0.1). Two choices of ours, both to make a small CPU-trained network precise:

- The increment is expressed in units of the joint-wise standard deviation of the one-step
  change of (q, qd) in the training data (``delta_std``), so v is O(1) for every joint.
- The head also sees the input state (concatenated to h, plus a linear skip), so the
  kinematic part of the increment (q += qd dt) is a linear map of the input and needs no
  trip through the LSTM's saturating gates.

Inputs are normalised with joint-wise statistics saved with the weights.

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
of qd.

``FastARLSTM`` is the same network as fused numpy matrix-vector products (one ``tanh`` for
all four gates, one stacked projection of each input for the gates, head and skip, alpha
and the scales folded into the head), for real-time inference: ``drrl bench`` measures the
estimator at 0.13 ms median per step under ``paper-var`` + ``resample``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from drrl_core.estimators.base import EstimatorInput, LeaderEstimate

NUM_JOINTS = 7
STATE_DIM = 2 * NUM_JOINTS  # (q, qd)
INPUT_DIM = STATE_DIM + 1  # (q, qd, omega)
OMEGA_UNIT_S = 0.1  # omega_s in units of 100 ms (Sec. 3.1.1)
WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
WEIGHTS_FILE = WEIGHTS_DIR / "estimator.pt"
CONFIG_FILE = WEIGHTS_DIR / "estimator.json"


class WeightsError(RuntimeError):
    """A weights file that is missing, unreadable, or does not fit the network."""


@dataclass(frozen=True)
class LSTMNetCfg:
    """Shape of the estimator network."""

    hidden: int = 96
    """LSTM hidden size (paper: 256)."""
    layers: int = 1
    """LSTM layers (paper: 3)."""
    head_hidden: int = 96
    """Width of the Mish feed-forward head."""
    alpha_init: float = 0.1
    """Initial value of the learnable step scale alpha of Eq. (8)."""
    period_s: float = 0.004
    """Control period the rollout runs at."""
    window_steps: int = 64
    """Shortest encoded window of stream inputs before an anchor (paper: 150)."""
    window_jitter_steps: int = 4
    """Windows are ``window_steps`` to ``window_steps + window_jitter_steps - 1`` long, in
    training and at run time (the staggered encoders of :class:`LSTMEstimator`)."""

    def __post_init__(self) -> None:
        for k in ("hidden", "layers", "head_hidden", "window_steps", "window_jitter_steps"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"LSTMNetCfg.{k} must be an integer >= 1, got {v!r}")
        if not self.alpha_init > 0:
            raise ValueError(f"LSTMNetCfg.alpha_init must be > 0, got {self.alpha_init}")
        if not self.period_s > 0:
            raise ValueError(f"LSTMNetCfg.period_s must be > 0, got {self.period_s}")

    @property
    def omega_per_step(self) -> float:
        """One control period in omega's unit (100 ms)."""
        return self.period_s / OMEGA_UNIT_S

    @property
    def encoders(self) -> int:
        """Staggered encoders needed so that one always holds a window in range."""
        d = self.window_jitter_steps
        return -(-(self.window_steps + d) // d)


@dataclass
class Normaliser:
    """Joint-wise statistics of the training data (saved with the weights)."""

    state_mean: np.ndarray
    """Mean of (q, qd), 14 numbers."""
    state_std: np.ndarray
    """Standard deviation of (q, qd)."""
    delta_std: np.ndarray
    """Standard deviation of the one-step change of (q, qd): the unit of the increment."""

    def __post_init__(self) -> None:
        for k in ("state_mean", "state_std", "delta_std"):
            v = np.asarray(getattr(self, k), dtype=np.float64)
            if v.shape != (STATE_DIM,) or not np.all(np.isfinite(v)):
                raise ValueError(f"Normaliser.{k} must be {STATE_DIM} finite numbers")
            setattr(self, k, v)
        if np.any(self.state_std <= 0) or np.any(self.delta_std <= 0):
            raise ValueError("Normaliser state_std and delta_std must be > 0")

    @property
    def delta_scale(self) -> np.ndarray:
        """The increment's unit in normalised state units."""
        return self.delta_std / self.state_std


def _torch():
    import torch

    return torch


def build_torch_net(cfg: LSTMNetCfg, norm: Normaliser):
    """The torch module of the estimator (training and reference implementation)."""
    torch = _torch()
    nn = torch.nn

    class ARLSTM(nn.Module):
        """LSTM + Mish head + Euler update (Eq. 8), in normalised state units."""

        def __init__(self):
            super().__init__()
            self.cfg = cfg
            self.lstm = nn.LSTM(INPUT_DIM, cfg.hidden, cfg.layers, batch_first=True)
            self.head = nn.Sequential(
                nn.Linear(cfg.hidden + INPUT_DIM, cfg.head_hidden),
                nn.Mish(),
                nn.Linear(cfg.head_hidden, STATE_DIM),
            )
            self.skip = nn.Linear(INPUT_DIM, STATE_DIM, bias=False)
            # alpha > 0 (Eq. 8): learned through its logarithm.
            self.log_alpha = nn.Parameter(torch.tensor(math.log(cfg.alpha_init)))
            f32 = torch.float32
            self.register_buffer("state_mean", torch.as_tensor(norm.state_mean, dtype=f32))
            self.register_buffer("state_std", torch.as_tensor(norm.state_std, dtype=f32))
            self.register_buffer("delta_scale", torch.as_tensor(norm.delta_scale, dtype=f32))

        @property
        def alpha(self):
            return self.log_alpha.exp()

        def increment(self, h, x):
            """Delta s_k = alpha * v_k (Eq. 8), normalised units; x is the input (B, 15)."""
            v = self.head(torch.cat([h, x], dim=-1)) + self.skip(x)
            return self.alpha * v * self.delta_scale

        def cell(self, x, hs: list, cs: list):
            """One step of every layer with the LSTM's weights (``lstm_cell`` is several
            times cheaper than a length-1 ``nn.LSTM`` call); updates hs, cs in place."""
            inp = x
            for layer in range(self.cfg.layers):
                hs[layer], cs[layer] = torch.lstm_cell(
                    inp,
                    (hs[layer], cs[layer]),
                    getattr(self.lstm, f"weight_ih_l{layer}"),
                    getattr(self.lstm, f"weight_hh_l{layer}"),
                    getattr(self.lstm, f"bias_ih_l{layer}"),
                    getattr(self.lstm, f"bias_hh_l{layer}"),
                )
                inp = hs[layer]
            return inp

        def normalise(self, qqd):
            return (qqd - self.state_mean) / self.state_std

        def denormalise(self, s):
            return s * self.state_std + self.state_mean

        def forward(self, window, omega_roll, teacher=None, teacher_prob: float = 0.0):
            """Encode ``window`` (B, W, 15; normalised (q, qd) and omega) and roll
            ``omega_roll.shape[1]`` steps from its last sample (the anchor).

            ``omega_roll[:, i]`` is the omega fed with the i-th predicted state. With
            ``teacher`` (B, H, 14) each input is the true state with probability
            ``teacher_prob`` (scheduled sampling, Appendix A). Returns (B, H, 14).
            """
            out, (hn, cn) = self.lstm(window)
            h, x = out[:, -1], window[:, -1]
            hs, cs = list(hn), list(cn)
            s = x[:, :STATE_DIM]
            preds = []
            horizon = omega_roll.shape[1]
            for i in range(horizon):
                s_next = s + self.increment(h, x)  # Eq. (8)
                preds.append(s_next)
                if i == horizon - 1:
                    break
                s = s_next
                if teacher is not None and teacher_prob > 0:
                    use = torch.rand(s.shape[0], 1) < teacher_prob
                    s = torch.where(use, teacher[:, i], s_next)
                x = torch.cat([s, omega_roll[:, i : i + 1]], dim=-1)
                h = self.cell(x, hs, cs)
            return torch.stack(preds, dim=1)

    return ARLSTM()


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
        n_in = [INPUT_DIM] + [H] * (cfg.layers - 1)
        self._Wx = [w[:, :n] for w, n in zip(self.W, n_in, strict=True)]
        self._WhT = [np.ascontiguousarray(w[:, n:].T) for w, n in zip(self.W, n_in, strict=True)]
        W1, self.b1 = sd["head.0.weight"], sd["head.0.bias"]
        scale = math.exp(float(sd["log_alpha"])) * sd["delta_scale"]
        self.W2 = sd["head.2.weight"] * scale[:, None]
        self.b2 = sd["head.2.bias"] * scale
        wskip = sd["skip.weight"] * scale[:, None]
        self.state_mean, self.state_std = sd["state_mean"], sd["state_std"]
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

    def denormalise(self, s: np.ndarray) -> np.ndarray:
        return s * self.state_std + self.state_mean

    def rollout(self, window: np.ndarray, omega_roll: np.ndarray) -> np.ndarray:
        """The torch ``forward`` without teacher forcing, for one window (W, 15)."""
        h, c = self.zero_state()
        for x in window:
            h, c = self.cell(x, h, c)
        x = window[-1]
        s = x[:STATE_DIM]
        out = []
        for i in range(len(omega_roll)):
            s = s + self.increment(h[-1], x)
            out.append(s)
            if i == len(omega_roll) - 1:
                break
            x = np.concatenate((s, omega_roll[i : i + 1]))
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

    def __post_init__(self) -> None:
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
        # Before step 0 the leader rests in q0: fill the encoders with that stream.
        x_rest = np.concatenate((self._anchor, [self._w]))
        for t in range(-self._period, 0):
            self._encode(t, x_rest)
        self._start_rollout(0)
        self.rollouts = 0  # re-anchors so far (for tests and diagnostics)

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
        self._r_x = np.concatenate((self._anchor, [(step - self._anchor_step) * self._w]))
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
            self._r_x = np.concatenate((self._r_s, [age * self._w]))
            px = self.net.project(self._r_x)
            self._r_h, self._r_c = self.net.cell_p(px, self._r_h, self._r_c)
        else:
            px = self.net.project(self._r_x)
        self._r_prev = self._r_s
        self._r_s = self._r_s + self.net.increment_p(self._r_h[-1], px)
        self._r_len += 1

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate:
        s = inp.sample
        k = inp.step
        new = s.sent_step > self._anchor_step
        if new:
            self._anchor_step = s.sent_step
            self._anchor_q, self._anchor_qd = np.asarray(s.q, float), np.asarray(s.qd, float)
            self._anchor = self.net.normalise(self._anchor_q, self._anchor_qd)
        # The stream: the newest sample with its age now, one LSTM step per tick.
        self._encode(k, np.concatenate((self._anchor, [(k - self._anchor_step) * self._w])))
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
            return LeaderEstimate(
                self._anchor_q.copy(), self._anchor_qd.copy(), np.zeros(self._dof)
            )
        st = self.net.denormalise(self._r_s)
        prev = self.net.denormalise(self._r_prev)
        n = self._dof
        if self._r_len >= self.cfg.max_horizon_steps and self.cfg.mode == "rollout":
            qdd = np.zeros(n)  # held at the cap: no acceleration to feed forward
        else:
            qdd = (st[n:] - prev[n:]) / self._dt
        return LeaderEstimate(st[:n], st[n:], qdd)


# ---------------------------------------------------------------------------------------
# Weights files


def save_weights(net, norm: Normaliser, cfg: LSTMNetCfg, path: Path, meta: dict | None = None):
    """``path`` (.pt: the state dict, loadable with ``weights_only=True``) and the config
    beside it (.json)."""
    torch = _torch()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: v.detach().cpu() for k, v in net.state_dict().items()}, path)
    info = {"net": asdict(cfg), "normaliser": _norm_dict(norm), **(meta or {})}
    path.with_suffix(".json").write_text(json.dumps(info, indent=1) + "\n")


def _norm_dict(norm: Normaliser) -> dict:
    return {
        k: np.round(getattr(norm, k), 8).tolist() for k in ("state_mean", "state_std", "delta_std")
    }


def load_weights(path: Path = WEIGHTS_FILE):
    """(state_dict, LSTMNetCfg, meta) from ``path`` and its .json; raises ``WeightsError``
    naming the file when either is missing, unreadable or does not fit."""
    torch = _torch()
    path = Path(path)
    cfg_path = path.with_suffix(".json")
    for p in (path, cfg_path):
        if not p.is_file():
            raise WeightsError(
                f"estimator weights file not found: {p} (train with `drrl train-estimator`)"
            )
    try:
        meta = json.loads(cfg_path.read_text())
        cfg = LSTMNetCfg(**meta["net"])
        norm = Normaliser(**meta["normaliser"])
    except (ValueError, KeyError, TypeError) as e:
        raise WeightsError(f"estimator config file {cfg_path} is unreadable: {e}") from e
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a corrupt file
        raise WeightsError(f"estimator weights file {path} is corrupt or unreadable: {e}") from e
    if not isinstance(sd, dict):
        raise WeightsError(f"estimator weights file {path} does not hold a state dict")
    net = build_torch_net(cfg, norm)
    try:
        net.load_state_dict(sd)
    except RuntimeError as e:
        raise WeightsError(
            f"estimator weights file {path} does not fit the network of {cfg_path}: {e}"
        ) from e
    if not all(torch.isfinite(v).all() for v in sd.values() if v.is_floating_point()):
        raise WeightsError(f"estimator weights file {path} holds non-finite values")
    return net.state_dict(), cfg, meta

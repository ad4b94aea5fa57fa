"""The LSTM network of DR-RL's estimator (Section 3.1.1), in torch, and its weights files.

An LSTM reads the stream of received samples s = (q, qd, omega_s) (15 numbers; omega_s is the
sample's age in units of 100 ms). A feed-forward head with Mish maps the hidden state to a
velocity-like increment v_k, composed with the previous state by the explicit Euler update
of Eq. (8): s_hat_k = s_{k-1} + alpha * v_k, alpha learnable (init 0.1). Two choices of ours,
both to make a small CPU-trained network precise:

- The increment is expressed in units of the joint-wise standard deviation of the one-step
  change of (q, qd) in the training data (``delta_std``), so v is O(1) for every joint.
- The head also sees the input state (concatenated to h, plus a linear skip), so the
  kinematic part of the increment (q += qd dt) is a linear map of the input and needs no
  trip through the LSTM's saturating gates.

With ``kalman_inputs`` every input also carries the Kalman filter's acceleration at the
anchor (:mod:`drrl_core.estimators.kalman`, 7 numbers in units of the training data's
acceleration spread ``accel_std``), held through the rollout: the estimator issue's "the
Kalman filter's acceleration" as an input (its velocity is the sample's, which the input
carries already).

Inputs are normalised with joint-wise statistics saved with the weights. The real-time
estimator (:mod:`drrl_core.estimators.lstm`) runs the same network as fused numpy products;
torch is needed only to train and to read a weights file.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from drrl_core.panda import NUM_JOINTS
from drrl_core.timing import CONTROL_PERIOD_S

STATE_DIM = 2 * NUM_JOINTS  # (q, qd)
INPUT_DIM = STATE_DIM + 1  # (q, qd, omega)
KALMAN_DIM = NUM_JOINTS  # the Kalman filter's acceleration at the anchor (kalman_inputs)
OMEGA_UNIT_S = 0.1  # omega_s in units of 100 ms (Sec. 3.1.1)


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
    period_s: float = CONTROL_PERIOD_S
    """Control period the rollout runs at."""
    window_steps: int = 64
    """Shortest encoded window of stream inputs before an anchor (paper: 150)."""
    window_jitter_steps: int = 4
    """Windows are ``window_steps`` to ``window_steps + window_jitter_steps - 1`` long, in
    training and at run time (the staggered encoders of :class:`LSTMEstimator`)."""
    kalman_inputs: bool = False
    """Append the Kalman filter's acceleration at the anchor to every input (the module
    doc). False: the paper's inputs (the shipped weights)."""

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
    def input_dim(self) -> int:
        """Numbers per input: (q, qd, omega), and the Kalman acceleration with
        ``kalman_inputs``."""
        return INPUT_DIM + (KALMAN_DIM if self.kalman_inputs else 0)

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
    accel_std: np.ndarray | None = None
    """Standard deviation of the joint accelerations (rad/s^2, 7 numbers): the unit of the
    Kalman input (``kalman_inputs``); None without it."""

    def __post_init__(self) -> None:
        for k in ("state_mean", "state_std", "delta_std"):
            v = np.asarray(getattr(self, k), dtype=np.float64)
            if v.shape != (STATE_DIM,) or not np.all(np.isfinite(v)):
                raise ValueError(f"Normaliser.{k} must be {STATE_DIM} finite numbers")
            setattr(self, k, v)
        if np.any(self.state_std <= 0) or np.any(self.delta_std <= 0):
            raise ValueError("Normaliser state_std and delta_std must be > 0")
        if self.accel_std is not None:
            a = np.asarray(self.accel_std, dtype=np.float64)
            if a.shape != (KALMAN_DIM,) or not np.all(np.isfinite(a) & (a > 0)):
                raise ValueError(f"Normaliser.accel_std must be {KALMAN_DIM} finite numbers > 0")
            self.accel_std = a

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
            n_in = cfg.input_dim
            self.lstm = nn.LSTM(n_in, cfg.hidden, cfg.layers, batch_first=True)
            self.head = nn.Sequential(
                nn.Linear(cfg.hidden + n_in, cfg.head_hidden),
                nn.Mish(),
                nn.Linear(cfg.head_hidden, STATE_DIM),
            )
            self.skip = nn.Linear(n_in, STATE_DIM, bias=False)
            # alpha > 0 (Eq. 8): learned through its logarithm.
            self.log_alpha = nn.Parameter(torch.tensor(math.log(cfg.alpha_init)))
            f32 = torch.float32
            self.register_buffer("state_mean", torch.as_tensor(norm.state_mean, dtype=f32))
            self.register_buffer("state_std", torch.as_tensor(norm.state_std, dtype=f32))
            self.register_buffer("delta_scale", torch.as_tensor(norm.delta_scale, dtype=f32))
            if cfg.kalman_inputs:
                if norm.accel_std is None:
                    raise ValueError("kalman_inputs needs the normaliser's accel_std")
                self.register_buffer("accel_std", torch.as_tensor(norm.accel_std, dtype=f32))

        @property
        def alpha(self):
            return self.log_alpha.exp()

        def increment(self, h, x):
            """Delta s_k = alpha * v_k (Eq. 8), normalised units; x is the input (B, 15 or
            22)."""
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
            """Encode ``window`` (B, W, input_dim; normalised (q, qd), omega and, with
            ``kalman_inputs``, the Kalman acceleration) and roll ``omega_roll.shape[1]``
            steps from its last sample (the anchor), the anchor's Kalman input held.

            ``omega_roll[:, i]`` is the omega fed with the i-th predicted state. With
            ``teacher`` (B, H, 14) each input is the true state with probability
            ``teacher_prob`` (scheduled sampling, Appendix A). Returns (B, H, 14).
            """
            out, (hn, cn) = self.lstm(window)
            h, x = out[:, -1], window[:, -1]
            hs, cs = list(hn), list(cn)
            s = x[:, :STATE_DIM]
            held = x[:, INPUT_DIM:]  # the anchor's Kalman acceleration (empty without)
            preds = []
            horizon = omega_roll.shape[1]
            for i in range(horizon):
                s_next = s + self.increment(h, x)  # Eq. (8)
                preds.append(s_next)
                if i == horizon - 1:
                    break
                s = s_next
                if teacher is not None and teacher_prob > 0:
                    use = torch.rand(s.shape[0], 1, device=s.device) < teacher_prob
                    s = torch.where(use, teacher[:, i], s_next)
                x = torch.cat([s, omega_roll[:, i : i + 1], held], dim=-1)
                h = self.cell(x, hs, cs)
            return torch.stack(preds, dim=1)

    return ARLSTM()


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
    keys = ("state_mean", "state_std", "delta_std") + (
        () if norm.accel_std is None else ("accel_std",)
    )
    return {k: np.round(getattr(norm, k), 8).tolist() for k in keys}


def load_weights(path: Path):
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
    try:
        net = build_torch_net(cfg, norm)
    except ValueError as e:
        raise WeightsError(f"estimator config file {cfg_path} is unreadable: {e}") from e
    try:
        net.load_state_dict(sd)
    except RuntimeError as e:
        raise WeightsError(
            f"estimator weights file {path} does not fit the network of {cfg_path}: {e}"
        ) from e
    if not all(torch.isfinite(v).all() for v in sd.values() if v.is_floating_point()):
        raise WeightsError(f"estimator weights file {path} holds non-finite values")
    return net.state_dict(), cfg, meta

"""``sbsp``: PMDC's State-Buffer based State Prediction (McCutcheon et al., IROS 2023), as the
DR-RL paper describes it (Related Work; Experimental Setup, "PMDC").

The model. An ensemble of ``members`` feed-forward one-step models (PMDC's setup: 5 members,
two hidden layers of 128, ReLU, Huber loss), each mapping a fixed-length window of
``window_steps`` consecutive leader states x = (q, qd) to the next one, x(t+1). The input is
the newest state of the window (normalised) and the window's ``window_steps - 1`` one-step
differences; the output is the difference x(t+1) - x(t); both are scaled by statistics of
the training data. The prediction is the ensemble mean. Inference runs in numpy (the members
stacked into batched matrix products); training is in torch (:mod:`drrl_core.training.pmdc`).

The buffer. A time-indexed buffer of predicted leader states runs ahead of the newest
sample, to the target time now + lead. It is updated incrementally, never re-simulated
(re-simulating from every sample would be ABSP, which PMDC avoids):

- extension: each control step the target time advances by one and *one* model evaluation
  appends one state, computed from the buffer's own last ``window_steps`` entries;
- recalibration: when a sample newer than every sample used so far arrives (sent at step j),
  the residual between it and the buffer's prediction for step j is added to every buffer
  entry from j on (a constant shift of the whole predicted future: q and qd alike);
- the output (the buffer entry for now + lead) is read only on such an arrival and held
  until the next one. Between arrivals it is constant; at an arrival it jumps. These are
  the step-like discontinuities the DR-RL paper blames for PMDC's chatter (Related Work).

A sample older than the newest already used carries no news and is skipped (as in
:mod:`drrl_core.estimators.kalman`), so under ``resample`` the buffer is anchored on the
newest sample ever received. The acceleration output is zero: PMDC's law is a PD law and
SBSP predicts no acceleration. Past ``max_horizon_steps`` beyond the newest sample (an
outage) the buffer stops predicting and holds its last position at rest.

After such a hold, the first new sample re-anchors the buffer instead of shifting it (ours,
not PMDC's): its window is rebuilt from the sample at constant velocity and the future
re-predicted from there. A constant shift would keep the held, flat future (qd = 0) and
only move it: the output then jumps by the leader's whole motion during the outage and
stays at rest while the leader moves, a step that PMDC's learned gains amplified past a
joint limit in one of three outage trials (docs/robustness.md, "Network faults").
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from drrl_core.estimators.base import EstimatorInput, LeaderEstimate
from drrl_core.panda import NUM_JOINTS
from drrl_core.timing import CONTROL_PERIOD_S

STATE_DIM = 2 * NUM_JOINTS


class SBSPFileError(RuntimeError):
    """An SBSP weights file that cannot be used (the message names the file)."""


@dataclass(frozen=True)
class SBSPNetCfg:
    """Shape of the one-step ensemble."""

    window_steps: int = 4
    """Consecutive leader states in the model's input (the fixed-length input)."""
    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer sizes of every member (PMDC: two layers of 128)."""
    members: int = 5
    """Ensemble size (PMDC: 5)."""

    def __post_init__(self) -> None:
        if self.window_steps < 1:
            raise ValueError(f"SBSPNetCfg.window_steps must be >= 1, got {self.window_steps}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"SBSPNetCfg.hidden needs positive sizes, got {self.hidden}")
        if self.members < 1:
            raise ValueError(f"SBSPNetCfg.members must be >= 1, got {self.members}")

    @property
    def input_dim(self) -> int:
        return STATE_DIM * self.window_steps

    @classmethod
    def from_dict(cls, d: dict) -> SBSPNetCfg:
        d = dict(d)
        d["hidden"] = tuple(d["hidden"])
        return cls(**d)


def window_features(win: np.ndarray, x_mean, x_std, d_std) -> np.ndarray:
    """Model input of windows ``win`` (..., window_steps, 14), oldest first: the newest state
    normalised and the window's one-step differences scaled by ``d_std``."""
    newest = (win[..., -1, :] - x_mean) / x_std
    diffs = np.diff(win, axis=-2) / d_std
    return np.concatenate([newest, diffs.reshape(*win.shape[:-2], -1)], axis=-1)


class FastSBSP:
    """The ensemble in numpy: ``step(window) -> next state`` (the ensemble mean)."""

    def __init__(self, state: dict[str, np.ndarray], cfg: SBSPNetCfg):
        self.cfg = cfg
        n = len(cfg.hidden) + 1
        self.w = [np.asarray(state[f"w{i}"], np.float64) for i in range(n)]  # (M, out, in)
        self.b = [np.asarray(state[f"b{i}"], np.float64) for i in range(n)]  # (M, out)
        self.x_mean = np.asarray(state["x_mean"], np.float64)
        self.x_std = np.asarray(state["x_std"], np.float64)
        self.d_std = np.asarray(state["d_std"], np.float64)
        # The ensemble mean of the linear output layer is one linear layer on the stacked
        # hidden states: fold it (one product instead of M).
        m = cfg.members
        self._w_out = np.concatenate(list(self.w[-1]), axis=1) / m  # (14, M * h)
        self._b_out = self.b[-1].mean(axis=0)

    def step(self, win: np.ndarray) -> np.ndarray:
        """x(t+1) from the window x(t - L + 1 .. t), shape (L, 14)."""
        f = window_features(win, self.x_mean, self.x_std, self.d_std)
        h = np.maximum(self.w[0] @ f + self.b[0], 0.0)  # (M, h1)
        for w, b in zip(self.w[1:-1], self.b[1:-1], strict=True):
            h = np.maximum(np.matmul(w, h[:, :, None])[:, :, 0] + b, 0.0)
        delta = self._w_out @ h.ravel() + self._b_out
        return win[-1] + delta * self.d_std


@dataclass(frozen=True)
class SBSPCfg:
    """The state buffer."""

    max_horizon_steps: int = 120
    """Most steps the buffer predicts past the newest sample (the largest paper delay, 60
    steps, plus the lead of 13, with margin); past it the buffer holds (an outage)."""
    buffer_steps: int = 4096
    """Ring length of the buffer; longer than any sample age the channel can deliver."""

    def __post_init__(self) -> None:
        if self.max_horizon_steps < 1:
            raise ValueError(
                f"SBSPCfg.max_horizon_steps must be >= 1, got {self.max_horizon_steps}"
            )
        if self.buffer_steps < 2 * self.max_horizon_steps:
            raise ValueError("SBSPCfg.buffer_steps must be at least 2 * max_horizon_steps")


class SBSPEstimator:
    """The state buffer over a one-step model (see the module docstring)."""

    name = "sbsp"
    privileged = False

    def __init__(self, model: FastSBSP, cfg: SBSPCfg = SBSPCfg()):
        self.model = model
        self.cfg = cfg
        self._L = model.cfg.window_steps
        self.reset(np.zeros(NUM_JOINTS))

    def reset(self, q0: np.ndarray) -> None:
        q0 = np.asarray(q0, float)
        self.buf = np.zeros((self.cfg.buffer_steps, STATE_DIM))
        self.buf[:, :NUM_JOINTS] = q0  # at rest in q0 at every step before 0
        self.end = -1  # newest step the buffer holds
        self.newest = -1  # send step of the newest sample used
        self.last_update_step = 0  # control step of the last recalibration
        self.model_evals = 0
        self._out = LeaderEstimate(q0.copy(), np.zeros(NUM_JOINTS), np.zeros(NUM_JOINTS))

    def entry(self, t: int) -> np.ndarray:
        """The buffer's state for step ``t`` (a copy)."""
        return self.buf[t % self.cfg.buffer_steps].copy()

    def _extend(self, target: int) -> None:
        n, L = self.cfg.buffer_steps, self._L
        while self.end < target:
            t = self.end
            if t - self.newest >= self.cfg.max_horizon_steps:
                nxt = self.buf[t % n].copy()
                nxt[NUM_JOINTS:] = 0.0  # an outage: hold the position, at rest
            else:
                idx = np.arange(t - L + 1, t + 1) % n
                nxt = self.model.step(self.buf[idx])
                self.model_evals += 1
            self.buf[(t + 1) % n] = nxt
            self.end = t + 1

    def recalibrate(self, sent_step: int, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Shift every buffer entry from ``sent_step`` on by the residual between the sample
        and the buffer's prediction for its time; returns the residual."""
        n = self.cfg.buffer_steps
        j = sent_step
        r = np.concatenate([q, qd]) - self.buf[j % n]
        idx = np.arange(j, self.end + 1) % n
        self.buf[idx] += r
        self.newest = j
        return r

    def reanchor(self, sent_step: int, q: np.ndarray, qd: np.ndarray) -> None:
        """Restart the buffer at a sample after an outage: the model's window before it at
        the sample's velocity, the future re-predicted from it on the next extension."""
        n, j = self.cfg.buffer_steps, sent_step
        back = np.arange(self._L - 1, -1, -1)[:, None] * CONTROL_PERIOD_S
        window = np.concatenate([q - back * qd, np.tile(qd, (self._L, 1))], axis=1)
        self.buf[np.arange(j - self._L + 1, j + 1) % n] = window
        self.end = j
        self.newest = j

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate:
        target = inp.step + inp.lead_steps
        self._extend(target)  # one model evaluation per control step in steady state
        s = inp.sample
        if s.sent_step > self.newest:  # news: recalibrate, refresh the held output
            if self.end - self.newest > self.cfg.max_horizon_steps:
                self.reanchor(s.sent_step, s.q, s.qd)  # the buffer was holding: an outage
                self._extend(target)
            else:
                self._extend(s.sent_step)
                self.recalibrate(s.sent_step, s.q, s.qd)
            x = self.buf[target % self.cfg.buffer_steps]
            n = NUM_JOINTS
            self._out = LeaderEstimate(x[:n].copy(), x[n:].copy(), np.zeros(n))
            self.last_update_step = inp.step
        o = self._out
        return LeaderEstimate(o.q.copy(), o.qd.copy(), o.qdd)


# ---------------------------------------------------------------------------------------
# Weights files: ``.pt`` (a dict of tensors) + ``.json`` (the net config and metadata)

SBSP_KEYS = ("x_mean", "x_std", "d_std")


def save_sbsp(state: dict[str, np.ndarray], cfg: SBSPNetCfg, path: Path, meta: dict) -> None:
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: torch.from_numpy(np.asarray(v, np.float32)) for k, v in state.items()}, path)
    meta = {**meta, "net": asdict(cfg)}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")


def load_sbsp(path: Path) -> tuple[FastSBSP, dict]:
    """Load and check an SBSP ensemble; a missing, corrupt or mismatched file raises
    :class:`SBSPFileError` naming it."""
    import torch

    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.is_file():
        raise SBSPFileError(f"SBSP weights file not found: {path}")
    if not meta_path.is_file():
        raise SBSPFileError(f"SBSP config file not found: {meta_path} (it goes with {path})")
    try:
        meta = json.loads(meta_path.read_text())
        cfg = SBSPNetCfg.from_dict(meta["net"])
    except (ValueError, KeyError, TypeError) as e:
        raise SBSPFileError(f"SBSP config file {meta_path} is unreadable: {e}") from None
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
        state = {k: v.double().numpy() for k, v in raw.items()}
    except Exception as e:  # torch raises several types for a damaged file
        raise SBSPFileError(f"SBSP weights file {path} is corrupt or not a weights file: "
                            f"{e}") from None  # fmt: skip
    dims = [cfg.input_dim, *cfg.hidden, STATE_DIM]
    expect = {k: (STATE_DIM,) for k in SBSP_KEYS}
    for i in range(len(dims) - 1):
        expect[f"w{i}"] = (cfg.members, dims[i + 1], dims[i])
        expect[f"b{i}"] = (cfg.members, dims[i + 1])
    for k, shape in expect.items():
        got = state.get(k)
        if got is None or got.shape != shape:
            got_s = None if got is None else tuple(got.shape)
            raise SBSPFileError(
                f"SBSP weights file {path} does not match {meta_path}: {k} has shape "
                f"{got_s}, expected {shape}"
            )
    if not all(np.all(np.isfinite(v)) for v in state.values()):
        raise SBSPFileError(f"SBSP weights file {path} holds non-finite values")
    return FastSBSP(state, cfg), meta

"""Learned policies as small numpy MLPs: export from Stable-Baselines3, save, load, run.

The agent runs its policy every 4 ms control step; a torch forward pass costs tens of
microseconds of framework overhead at batch 1, so the deterministic actor (Linear + ReLU
layers, a linear mean head, tanh squashing: SAC's deterministic action) is exported to plain
arrays and evaluated with numpy. Files are torch ``state_dict``-style dictionaries of tensors,
loaded with ``torch.load(..., weights_only=True)``; a missing, corrupt or mismatched file
raises :class:`PolicyFileError` naming the file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

WEIGHTS_DIR = Path(__file__).parent / "weights"


class PolicyFileError(RuntimeError):
    """A policy file that cannot be used."""


@dataclass
class NumpyPolicy:
    """a = tanh(W_n relu(... relu(W_1 x + b_1) ...) + b_n), on a normalised observation."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    obs_dim: int
    act_dim: int

    def constant_action(self) -> np.ndarray | None:
        """The action, when the first layer reads nothing of the observation (all its
        weights zero: the zero correction a training run ships when no round beats it), so
        that it is the same whatever the observation; None otherwise."""
        if np.any(self.weights[0]):
            return None
        return self(np.zeros(self.obs_dim))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        h = np.asarray(obs, dtype=np.float64)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = w @ h + b
            if i < last:
                np.maximum(h, 0.0, out=h)
        return np.tanh(h)


def from_sb3_actor(actor) -> NumpyPolicy:
    """The deterministic action of an SB3 SAC ``Actor`` (ReLU latent layers + ``mu``)."""
    import torch

    layers = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)] + [actor.mu]
    for m in actor.latent_pi:
        if not isinstance(m, (torch.nn.Linear, torch.nn.ReLU)):
            raise PolicyFileError(f"unsupported actor layer {type(m).__name__}: use ReLU MLPs")
    ws = [m.weight.detach().cpu().double().numpy().copy() for m in layers]
    bs = [m.bias.detach().cpu().double().numpy().copy() for m in layers]
    return NumpyPolicy(ws, bs, ws[0].shape[1], ws[-1].shape[0])


def save_policy(policy: NumpyPolicy, path: Path, meta: dict) -> None:
    """``path`` (.pt tensors) and ``path`` with suffix .json (``meta`` plus the shapes)."""
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    state = {}
    for i, (w, b) in enumerate(zip(policy.weights, policy.biases, strict=True)):
        state[f"layer{i}.weight"] = torch.from_numpy(w.astype(np.float32))
        state[f"layer{i}.bias"] = torch.from_numpy(b.astype(np.float32))
    torch.save(state, path)
    meta = {**meta, "obs_dim": policy.obs_dim, "act_dim": policy.act_dim,
            "layers": [list(w.shape) for w in policy.weights]}  # fmt: skip
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")


def load_policy(path: Path, obs_dim: int, act_dim: int) -> tuple[NumpyPolicy, dict]:
    """Load and check a policy against the observation and action sizes it must fit."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"policy weights file not found: {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a damaged file
        raise PolicyFileError(f"policy weights file {path} is corrupt or not a weights file: "
                              f"{e}") from None  # fmt: skip
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    n = len(state) // 2 if isinstance(state, dict) else 0
    expected = {f"layer{i}.{p}" for i in range(n) for p in ("weight", "bias")}
    if n < 1 or set(state) != expected:
        raise PolicyFileError(
            f"policy weights file {path} has an unexpected layout: keys "
            f"{sorted(state)[:6] if isinstance(state, dict) else type(state).__name__}"
        )
    try:
        ws = [state[f"layer{i}.weight"].double().numpy() for i in range(n)]
        bs = [state[f"layer{i}.bias"].double().numpy() for i in range(n)]
    except (AttributeError, TypeError) as e:
        raise PolicyFileError(f"policy weights file {path} has an unexpected layout: {e}") from None
    if ws[0].ndim != 2 or ws[0].shape[1] != obs_dim or ws[-1].shape[0] != act_dim:
        got = (ws[0].shape[-1], ws[-1].shape[0])
        raise PolicyFileError(
            f"policy weights file {path} fits (obs, act) = {got}, expected {(obs_dim, act_dim)}"
        )
    for i in range(1, n):
        if ws[i].shape[1] != ws[i - 1].shape[0]:
            raise PolicyFileError(f"policy weights file {path}: layer {i} does not chain")
    return NumpyPolicy(ws, bs, obs_dim, act_dim), meta

"""A student shared across joints: one small MLP reads one joint's own features (and which
joint it is) and outputs that joint's action, the same weights for every joint.

Why: the gate's question is the same on every joint (has the adaptive cancel's predicted
change come true here, and how large is the step to the gated cancel), but one plant kind
moves some joints and not others. A dense MLP over all 18 inputs learned the wrist's answer
only from the few plants that move the wrist: fitted on the room family's zero-correction
rollouts, it left 62 % of the label's energy on `links:0.2:1`'s rollouts, this shared net 26 %
(``tools/gate_student_fit.py``; closed loop it is no better: docs/residual.md, "Why the first
gate under-shared the wrist"). The observation must be grouped feature by feature,
``act_dim`` joints each (the gate's: w, the step, d_hat and, for ``gate-memory``, the step's
mean size).

The deployed policy stays a :class:`~drrl_core.policy_io.NumpyPolicy`: shared weights
expand, exactly, into block-diagonal dense layers (:func:`to_numpy_policy`), so the agent and
the weights file do not know how the student was trained.
"""

from __future__ import annotations

import numpy as np
import torch

from drrl_core.policy_io import NumpyPolicy

GATE_INPUT_SCALES = (1.0, 25.0, 1.0, 25.0)
"""Per feature group of the gate observations, what the net multiplies it by: w as it is
(in [0, 1]); the step (observed at 0.2 per Nm, so 5 per Nm here: the 0.05-1 Nm steps that
matter read 0.25-5 instead of 0.01-0.2); d_hat as observed (0.2 per Nm, a few Nm); for
``gate-memory``, the step's 2 s mean size as the step."""
GATE_CONTEXT_GROUPS = (0, 3)
"""Feature groups every joint also reads whole: w and the step's mean size on all joints (a
plant the cancel misreads shows on several joints at once; a joint alone cannot tell a
misreading from a noisy window)."""


class PerJointNet(torch.nn.Module):
    """``act_dim`` joints, ``len(scales)`` features each; the input of joint j is its
    features (scaled), a one-hot of j and the ``context`` groups of every joint."""

    def __init__(self, obs_dim: int, act_dim: int, arch: tuple[int, ...],
                 scales: tuple[float, ...] = GATE_INPUT_SCALES,
                 context: tuple[int, ...] = GATE_CONTEXT_GROUPS):  # fmt: skip
        super().__init__()
        groups = obs_dim // act_dim
        if obs_dim != act_dim * groups or not 1 <= groups <= len(scales):
            raise ValueError(f"a per-joint student needs 1 to {len(scales)} feature groups of "
                             f"{act_dim} joints: obs_dim {obs_dim}")  # fmt: skip
        if not arch:
            raise ValueError("a per-joint student needs at least one hidden layer")
        scales = tuple(scales[:groups])
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.context = tuple(c for c in context if c < groups)
        self.register_buffer("scales", torch.tensor(scales, dtype=torch.float32))
        layers, n = [], len(scales) + act_dim * (1 + len(self.context))
        for h in arch:
            layers += [torch.nn.Linear(n, h), torch.nn.ReLU()]
            n = h
        head = torch.nn.Linear(n, 1)
        torch.nn.init.zeros_(head.weight)  # the first student is the zero correction
        torch.nn.init.zeros_(head.bias)
        self.net = torch.nn.Sequential(*layers, head)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, k = x.shape[0], self.act_dim
        groups = x.reshape(n, -1, k) * self.scales[:, None]  # (n, features, joints)
        which = torch.eye(k, dtype=x.dtype, device=x.device).expand(n, k, k)
        ctx = [groups[:, c][:, None, :].expand(n, k, k) for c in self.context]
        return self.net(torch.cat([groups.transpose(1, 2), which, *ctx], -1)).squeeze(-1)


def to_numpy_policy(net: PerJointNet) -> NumpyPolicy:
    """The shared net as dense layers: joint j's hidden units are block j; the first layer
    reads j's features (times their scale) and folds the one-hot into the bias."""
    lin = [m for m in net.net if isinstance(m, torch.nn.Linear)]
    ws = [m.weight.detach().cpu().double().numpy() for m in lin]
    bs = [m.bias.detach().cpu().double().numpy() for m in lin]
    k, scales = net.act_dim, net.scales.cpu().double().numpy()
    g = len(scales)
    dense_w, dense_b = [], []
    for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
        rows, cols = w.shape
        if i == 0:
            big = np.zeros((k * rows, net.obs_dim))
            bias = np.zeros(k * rows)
            for j in range(k):
                blk = slice(j * rows, (j + 1) * rows)
                for f in range(g):
                    big[blk, f * k + j] = w[:, f] * scales[f]
                bias[blk] = b + w[:, g + j]
                for ci, c in enumerate(net.context):  # every joint's block reads all of c
                    at = g + k * (1 + ci)
                    big[blk, c * k : (c + 1) * k] += w[:, at : at + k] * scales[c]
        else:
            big = np.zeros((k * rows, k * cols))
            for j in range(k):
                big[j * rows : (j + 1) * rows, j * cols : (j + 1) * cols] = w
            bias = np.tile(b, k)
        dense_w.append(big)
        dense_b.append(bias)
    return NumpyPolicy(dense_w, dense_b, net.obs_dim, k)

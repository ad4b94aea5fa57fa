"""What the agent believes, for the view: the estimator's rollout as tool positions.

The estimators keep their state, not the trajectory they rolled, so the view rebuilds it
from what they do keep (attributes read, nothing asked of them), at the view's rate only:

- the Kalman filter (``extrapolate``) keeps its constant-acceleration state at the newest
  sample it fused (``x``, ``t_step``); rolled forward without noise that is exactly the
  rollout it extrapolates (to its horizon cap, past which it holds);
- an anchored estimator (the LSTM's ``_anchor_q``, ``_anchor_qd``, ``_anchor_step``) and any
  other one: a cubic Hermite curve in joint space from the anchor (or the held sample) to
  the estimate at its target step, matching both ends' positions and velocities: the
  endpoints are exact, the inside an approximation of the network's rollout.

Each point is then the TCP by forward kinematics (leader base frame).
"""

from __future__ import annotations

import numpy as np

from drrl_core.kinematics import TcpKinematics

ROLLOUT_POINTS = 12
"""Points of the polyline (forward kinematics each, at the view's rate)."""


def _hermite(q0, qd0, q1, qd1, span_s: float, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * q0 + h10 * span_s * qd0 + h01 * q1 + h11 * span_s * qd1


def rollout_joints(controller, sample, period_s: float, n: int = ROLLOUT_POINTS) -> dict | None:
    """The estimator's rollout as joint configurations from its anchor to the target step:
    ``{"kind", "anchor_step", "target_step", "q" (n, joints)}``; None without an estimate."""
    info = controller.info
    est = info.leader
    if est is None:
        return None
    target = int(info.target_step)
    estimator = getattr(controller, "estimator", None)
    x, t_step = getattr(estimator, "x", None), getattr(estimator, "t_step", None)
    if isinstance(x, np.ndarray) and x.ndim == 2 and x.shape[1] == 3 and t_step is not None:
        cap = int(getattr(estimator, "_max_h", target - t_step))
        h = np.linspace(0, max(0, min(target - t_step, cap)), n)[:, None] * period_s
        q = x[:, 0] + x[:, 1] * h + 0.5 * x[:, 2] * h**2
        return {"kind": "kalman", "anchor_step": int(t_step), "target_step": target, "q": q}
    if hasattr(estimator, "_anchor_q") and hasattr(estimator, "_anchor_step"):
        kind, step = "anchor", int(estimator._anchor_step)
        q0, qd0 = np.asarray(estimator._anchor_q), np.asarray(estimator._anchor_qd)
    else:
        kind, step = "sample", int(sample.sent_step)
        q0, qd0 = np.asarray(sample.q), np.asarray(sample.qd)
    span = max(0, target - step) * period_s
    q = _hermite(q0, qd0, np.asarray(est.q), np.asarray(est.qd), span, n)
    return {"kind": kind, "anchor_step": step, "target_step": target, "q": q}


def rollout_tcp(controller, sample, period_s: float, fk: TcpKinematics) -> dict | None:
    """:func:`rollout_joints` with the TCP of each point (``tcp_m``, (n, 3))."""
    r = rollout_joints(controller, sample, period_s)
    if r is None:
        return None
    r["tcp_m"] = np.array([fk.tcp_m(q) for q in r["q"]])
    return r

"""The leader's operator side: differential inverse kinematics of the reference with ``mink``.

The leader is kinematic: each control step its joints are the IK solution of the reference's
tool-centre-point position with the tool pointing down and the null space pulled to the home
configuration (docs/benchmark.md, "The experiment"). Its velocity and acceleration are central
finite differences of the solved path, so they are consistent with the positions, not lagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from drrl_core import panda
from drrl_core.operator import check_reachable
from drrl_core.references import Reference, ReferenceError

# Tool pointing down: the TCP frame at the home configuration (z axis along -z of the base).
TOOL_DOWN_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class IKCfg:
    """Differential IK of the leader."""

    position_cost: float = 1.0
    """Weight of the TCP position task."""
    orientation_cost: float = 0.3
    """Weight of the tool-down orientation task."""
    posture_cost: float = 1e-2
    """Weight of the posture task pulling the null space to the home configuration."""
    damping: float = 1e-4
    """Levenberg-Marquardt damping of the QP."""
    iterations: int = 2
    """IK iterations per control step (warm-started from the previous step)."""
    tolerance_m: float = 2e-3
    """A reference point the solution misses by more than this is refused as unreachable."""
    solver: str = "daqp"
    """QP solver passed to ``mink.solve_ik``."""


class LeaderIK:
    """Stateful differential IK, warm-started from its last solution."""

    def __init__(self, cfg: IKCfg = IKCfg()):
        self.cfg = cfg
        self.model = panda.arm_model(panda.PandaCfg(visual_meshes=False), actuated=False)
        self.configuration = mink.Configuration(self.model)
        self.frame_task = mink.FrameTask(
            panda.TCP_SITE,
            "site",
            position_cost=cfg.position_cost,
            orientation_cost=cfg.orientation_cost,
        )
        self.posture_task = mink.PostureTask(self.model, cost=cfg.posture_cost)
        self.posture_task.set_target(panda.HOME_Q_RAD)
        self.tasks = [self.frame_task, self.posture_task]
        self.limits = [mink.ConfigurationLimit(self.model)]
        self._rot = mink.SO3.from_matrix(TOOL_DOWN_ROTATION)
        self._site = self.model.site(panda.TCP_SITE).id
        self.reset()

    def reset(self, q: np.ndarray | None = None) -> None:
        self.configuration.update(panda.HOME_Q_RAD if q is None else np.asarray(q, float))

    @property
    def q(self) -> np.ndarray:
        return self.configuration.q.copy()

    def tcp_position(self) -> np.ndarray:
        return self.configuration.data.site_xpos[self._site].copy()

    def solve(self, target_m: np.ndarray, iterations: int | None = None, dt_s: float = 1.0):
        """Move the IK state toward ``target_m`` and return the joint solution.

        ``dt_s`` only scales the QP's velocity variable; with a unit step each iteration is a
        damped Gauss-Newton step toward the target.
        """
        self.frame_task.set_target(
            mink.SE3.from_rotation_and_translation(self._rot, np.asarray(target_m, float))
        )
        for _ in range(iterations or self.cfg.iterations):
            v = mink.solve_ik(
                self.configuration,
                self.tasks,
                dt_s,
                self.cfg.solver,
                damping=self.cfg.damping,
                limits=self.limits,
            )
            self.configuration.integrate_inplace(v, dt_s)
        return self.q


@dataclass
class LeaderPath:
    """The leader's joint path at the control rate, with consistent derivatives.

    Index ``k`` is control step k (time k * dt); the path extends ``extra`` steps past the end
    so that estimators that look ahead (``oracle-ahead``) always have a truth.
    """

    dt_s: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    x_m: np.ndarray
    x_ref_m: np.ndarray

    @property
    def num_steps(self) -> int:
        return len(self.q)

    def peak_speed_rad_s(self) -> np.ndarray:
        return np.abs(self.qd).max(axis=0)


def solve_path(reference: Reference, num_steps: int, dt_s: float, ik: LeaderIK | None = None):
    """Solve IK for every control step 0..num_steps-1 of ``reference``.

    Raises ``ReferenceError`` naming the first time and point the arm cannot reach.
    """
    ik = ik or LeaderIK()
    t = np.arange(num_steps) * dt_s
    x_ref = reference.position_m(t)
    if not np.all(np.isfinite(x_ref)):
        i = int(np.nonzero(~np.isfinite(x_ref).all(axis=1))[0][0])
        raise ReferenceError(f"reference is not finite at t={t[i]:.3f} s")
    _check_workspace(t, x_ref)
    ik.reset()
    # Converge on the start point from home before the clock starts.
    ik.solve(x_ref[0], iterations=200)
    q = np.empty((num_steps, panda.NUM_JOINTS))
    x = np.empty((num_steps, 3))
    for k in range(num_steps):
        q[k] = ik.solve(x_ref[k], iterations=ik.cfg.iterations if k else 20)
        x[k] = ik.tcp_position()
        miss = np.linalg.norm(x[k] - x_ref[k])
        if miss > ik.cfg.tolerance_m:
            p = np.array2string(x_ref[k], precision=3, separator=", ")
            raise ReferenceError(
                f"reference unreachable at t={t[k]:.3f} s: point {p} m is missed by "
                f"{miss * 1000:.1f} mm (tool pointing down, joint limits)"
            )
    # Central differences; before t = 0 the leader rests, after the end it extrapolates.
    qp = np.vstack([q[:1], q, 2 * q[-1:] - q[-2:-1]])
    qd = (qp[2:] - qp[:-2]) / (2 * dt_s)
    qdd = (qp[2:] - 2 * qp[1:-1] + qp[:-2]) / dt_s**2
    return LeaderPath(dt_s=dt_s, q=q, qd=qd, qdd=qdd, x_m=x, x_ref_m=x_ref)


def _check_workspace(t: np.ndarray, x: np.ndarray) -> None:
    """Refuse points no configuration reaches, before running IK over them (the workspace
    and its reaches live in :mod:`drrl_core.operator`, shared with the playground)."""
    check_reachable(t, x)


def tcp_positions(model: mujoco.MjModel, q_path: np.ndarray) -> np.ndarray:
    """Forward kinematics of the TCP site along a joint path (for checks and plots)."""
    d = mujoco.MjData(model)
    site = model.site(panda.TCP_SITE).id
    out = np.empty((len(q_path), 3))
    for k, q in enumerate(q_path):
        d.qpos[: len(q)] = q
        mujoco.mj_kinematics(model, d)
        out[k] = d.site_xpos[site]
    return out

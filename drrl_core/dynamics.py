"""The agent's own copy of the arm's rigid-body model: M(q), C(q, qd) qd + g(q), D, forward
kinematics, and the follower-side predictor's roll-out.

The agent never touches the follower's physics model: it builds its own ``MjModel``s
(identified inertia, viscous damping and, for the predictor, Coulomb friction; no joint stops,
no meshes), so a model mismatch can be dialled in later without touching the plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from drrl_core import panda
from drrl_core.timing import CONTROL_PERIOD_S


@dataclass(frozen=True)
class DynamicsCfg:
    """The agent's nominal model."""

    timestep_s: float = CONTROL_PERIOD_S
    """Integration step of the predictor's roll-out: one step per control period."""
    law_friction: bool = False
    """Feed the identified Coulomb friction forward in the control law. Off: the paper's
    nominal law, Eq. (3), models only the viscous D and leaves friction to d(q, qd)."""
    predictor_friction: bool = True
    """Roll the follower-side predictor out with the identified Coulomb friction (the model
    of the plant the agent has). With it the predicted state matches the plant, and
    ``oracle-ahead`` reproduces the independent 0.0019 m of docs/benchmark.md; without it the
    unmodelled friction biases every prediction (about 5x the error)."""

    def __post_init__(self) -> None:
        if not (0 < self.timestep_s <= 0.01):
            raise ValueError(f"DynamicsCfg.timestep_s must be in (0, 0.01] s: {self.timestep_s}")


class ArmDynamics:
    """Rigid-body terms of the Panda from the agent's model."""

    def __init__(self, cfg: DynamicsCfg = DynamicsCfg()):
        self.cfg = cfg
        self.model = self._build(cfg.law_friction)
        self.pred_model = self._build(cfg.predictor_friction)
        self.data = mujoco.MjData(self.model)
        self._roll = mujoco.MjData(self.pred_model)
        self._site = self.model.site(panda.TCP_SITE).id
        self.damping = self.model.dof_damping.copy()
        self._M = np.zeros((self.model.nv, self.model.nv))

    def _build(self, friction: bool) -> mujoco.MjModel:
        model = panda.arm_model(
            panda.PandaCfg(
                visual_meshes=False,
                coulomb_friction=friction,
                joint_limits=False,
                timestep_s=min(self.cfg.timestep_s, CONTROL_PERIOD_S),
            )
        )
        model.opt.timestep = self.cfg.timestep_s
        # The predictor must not clip: the torques it replays were already clipped.
        model.actuator_ctrllimited[:] = 0
        return model

    def _set(self, d: mujoco.MjData, q, qd=None) -> None:
        d.qpos[:] = q
        d.qvel[:] = 0.0 if qd is None else qd

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), 7x7."""
        self._set(self.data, q)
        mujoco.mj_fwdPosition(self.model, self.data)
        mujoco.mj_fullM(self.model, self.data, self._M)
        return self._M.copy()

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, qd) qd + g(q), without damping."""
        self._set(self.data, q, qd)
        mujoco.mj_fwdPosition(self.model, self.data)
        mujoco.mj_fwdVelocity(self.model, self.data)
        return self.data.qfrc_bias.copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q)."""
        return self.bias(q, np.zeros(panda.NUM_JOINTS))

    def computed_torque(self, q: np.ndarray, qd: np.ndarray, qdd_ref: np.ndarray) -> np.ndarray:
        """The paper's Eq. (3): M(q) qdd_ref + C(q, qd) qd + D qd + g(q).

        The law's model has no stops and no contacts, so ``mj_inverse`` returns
        M qacc + qfrc_bias - qfrc_passive (the passive force of a viscous joint is -D qd),
        plus the friction-loss force when ``law_friction`` is on.
        """
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = qd
        d.qacc[:] = qdd_ref
        mujoco.mj_inverse(self.model, d)
        return d.qfrc_inverse.copy()

    def tcp_position(self, q: np.ndarray) -> np.ndarray:
        """Forward kinematics of the tool centre point (m, base frame)."""
        self._set(self.data, q)
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self._site].copy()

    def rollout(
        self, q: np.ndarray, qd: np.ndarray, torques: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The follower-side (Smith) predictor: integrate the nominal model from (q, qd) over
        ``torques`` (one row per control period, oldest first). Returns the final (q, qd).

        One semi-implicit step per control period keeps the 26-step roll-out cheap (about
        3 us a step); its accuracy against the 1 ms plant is checked in the tests.
        """
        d = self._roll
        d.qpos[:] = q
        d.qvel[:] = qd
        d.time = 0.0
        for tau in torques:
            d.ctrl[:] = tau
            mujoco.mj_step(self.pred_model, d)
        return d.qpos.copy(), d.qvel.copy()

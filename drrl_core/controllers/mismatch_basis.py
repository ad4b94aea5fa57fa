"""The torques a known kind of mismatch would ask for, per unit of it: the residual's
physical features.

A payload at the tool centre point, a uniform change of link mass and a change of joint
friction each add to the inverse dynamics a torque linear in its size,

    tau_mis(q, qd, qdd) = Y(q, qd, qdd) theta,   theta = (payload kg, mass scale - 1,
                                                          friction scale - 1),

and Y is computable from the agent's own model (no privileged knowledge: its columns are
hypothetical plants of unit size, built once). The residual observes Y at the state the
torque will act on, and Y filtered the way the disturbance estimate d_hat is
(:mod:`drrl_core.controllers.innovation`): d_hat ~= -Y_filt theta, so the plant's theta is
readable from the two, and Y_now theta is the torque to add.
"""

from __future__ import annotations

import itertools
import math
from collections import deque

import mujoco
import numpy as np

from drrl_core.dynamics import ArmDynamics
from drrl_core.plants import PlantParams, follower_spec

UNIT_PLANTS = (
    PlantParams(payload_kg=1.0),
    PlantParams(mass_scale=2.0),
    PlantParams(friction_scale=2.0),
)
"""theta's units: 1 kg of payload, +100 % link mass, +100 % joint friction."""
N_BASIS = len(UNIT_PLANTS)


def plant_model(params: PlantParams, dyn: ArmDynamics) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The rigid-body model of a plant with ``params``, built as the agent's own is (its
    integration step, which the soft friction constraint's force depends on; no stops)."""
    model = follower_spec(params, dyn.cfg.timestep_s, joint_limits=False).compile()
    return model, mujoco.MjData(model)


def inverse_nm(model: mujoco.MjModel, data: mujoco.MjData, q, qd, qdd) -> np.ndarray:
    """The model's inverse dynamics at (q, qd, qdd) (Nm)."""
    data.qpos[:], data.qvel[:], data.qacc[:] = q, qd, qdd
    mujoco.mj_inverse(model, data)
    return data.qfrc_inverse.copy()


class MismatchBasis:
    """Y(q, qd, qdd) from the agent's model, and its filtered lagged copy."""

    def __init__(self, dyn: ArmDynamics, horizon_steps: int, filter_steps: float):
        self.dyn = dyn
        self._plants = [plant_model(p, dyn) for p in UNIT_PLANTS]
        self.horizon_steps = horizon_steps
        self._decay = math.exp(-1.0 / filter_steps) if filter_steps > 0 else 0.0

    def reset(self, n: int) -> None:
        self.now = np.zeros((N_BASIS, n))
        self.filtered = np.zeros((N_BASIS, n))
        # The basis at each command's acting state, newest last. d_hat of step j averages
        # what acted over the innovation's window, the torques commanded at steps
        # j - 2h + 1 .. j - h: the older half of these 2h.
        self._sent: deque[np.ndarray] = deque(maxlen=2 * self.horizon_steps)
        self._window_sum = np.zeros((N_BASIS, n))  # of the older half (a running sum)

    def at(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Y at (q, qd, qdd): one row per unit plant (Nm)."""
        return self._at(q, qd, qdd)[0]

    def _at(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray]:
        base = self.dyn.computed_torque(q, qd, qdd)
        out = np.empty((N_BASIS, len(q)))
        for i, (m, d) in enumerate(self._plants):
            out[i] = inverse_nm(m, d, q, qd, qdd) - base
        return out, base

    def step(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        """This step's acting state (the law's q_f, qd_f, qdd_ref). ``base_nm`` keeps the
        agent's own model's torque there: Eq. (3) at the law's state, which the law need not
        compute again."""
        self.now, self.base_nm = self._at(q, qd, qdd)
        sent, h = self._sent, self.horizon_steps
        if len(sent) == 2 * h:
            self._window_sum -= sent[0]  # leaves the older half as the new one arrives
            sent.append(self.now)
            self._window_sum += sent[h - 1]  # (the newest of the older half)
        else:
            sent.append(self.now)
            if len(sent) <= h:
                self._window_sum += self.now
        if len(sent) == 2 * h:
            if not np.isfinite(self._window_sum).all():
                # a non-finite row must leave the sum with its row
                self._window_sum = np.sum(np.stack(list(itertools.islice(sent, h))), axis=0)
            self.filtered = self.low_pass(self.filtered, self._window_sum / h)

    def low_pass(self, filtered: np.ndarray, window: np.ndarray) -> np.ndarray:
        """One step of the filter d_hat has (:mod:`drrl_core.controllers.innovation`), for a
        row of the basis or anything regressed beside it (the adaptive cancel's lag)."""
        return self._decay * filtered + (1.0 - self._decay) * window

"""The torques a known kind of mismatch would ask for, per unit of it: the residual's
physical features.

A payload at the tool centre point, a uniform change of link mass and a change of joint
friction each add to the inverse dynamics a torque linear in its size,

    tau_mis(q, qd, qdd) = Y(q, qd, qdd) theta,   theta = (payload kg, mass scale - 1,
                                                          friction scale - 1),

or, with the viscous column (``viscous=True``), the friction split into its two identified
parts, theta = (payload kg, mass scale - 1, Coulomb scale - 1, viscous scale - 1): a plant
whose viscous friction alone differs (`damping:3`) then reads on its own column instead of
as friction of both kinds (`tools/residual_known_answer.py`),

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
COULOMB_UNIT = PlantParams(friction_scale=2.0, damping_scale=0.5)
"""+100 % Coulomb friction, the viscous part unchanged (the plants scale the viscous
friction by friction x damping)."""
VISCOUS_UNIT = PlantParams(damping_scale=2.0)
"""+100 % viscous friction; its column is D qd (the model's identified D), computed directly."""
VISCOUS_COLUMN = N_BASIS
"""The viscous column's index in theta (after payload, mass and Coulomb friction)."""


def unit_plants(viscous: bool) -> tuple[PlantParams, ...]:
    """The basis's columns: payload, mass, friction; or, ``viscous``, payload, mass,
    Coulomb friction, viscous friction."""
    return (*UNIT_PLANTS[:2], COULOMB_UNIT, VISCOUS_UNIT) if viscous else UNIT_PLANTS


def plant_sizes(params: PlantParams, viscous: bool) -> np.ndarray:
    """A plant's theta along :func:`unit_plants` (what a plant's teacher knows)."""
    base = [params.payload_kg, params.mass_scale - 1.0, params.friction_scale - 1.0]
    if not viscous:
        return np.array(base)
    return np.array([*base, params.friction_scale * params.damping_scale - 1.0])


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

    def __init__(self, dyn: ArmDynamics, horizon_steps: int, filter_steps: float,
                 viscous: bool = False):  # fmt: skip
        self.dyn = dyn
        self.viscous = viscous
        self.n = len(unit_plants(viscous))
        # (the viscous column needs no model of its own: D qd)
        self._plants = [plant_model(p, dyn) for p in unit_plants(viscous)[:3]]
        self.horizon_steps = horizon_steps
        self._decay = math.exp(-1.0 / filter_steps) if filter_steps > 0 else 0.0

    def reset(self, n: int) -> None:
        self.now = np.zeros((self.n, n))
        self.filtered = np.zeros((self.n, n))
        # The basis at each command's acting state, newest last. d_hat of step j averages
        # what acted over the innovation's window, the torques commanded at steps
        # j - 2h + 1 .. j - h: the older half of these 2h.
        self._sent: deque[np.ndarray] = deque(maxlen=2 * self.horizon_steps)
        self._window_sum = np.zeros((self.n, n))  # of the older half (a running sum)

    def at(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Y at (q, qd, qdd): one row per unit plant (Nm)."""
        return self._at(q, qd, qdd)[0]

    def _at(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray]:
        base = self.dyn.computed_torque(q, qd, qdd)
        out = np.empty((self.n, len(q)))
        for i, (m, d) in enumerate(self._plants):
            out[i] = inverse_nm(m, d, q, qd, qdd) - base
        if self.viscous:
            out[VISCOUS_COLUMN] = self.dyn.damping * qd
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

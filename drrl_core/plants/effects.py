"""A plant's run-time effects: torques that depend on the follower's state (Gaz et al.'s
sigmoid friction, torque ripple), a payload picked up during the run, actuator lag and noise.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from drrl_core.plants.model import GAZ_JOINTS, PAYLOAD_BODY
from drrl_core.plants.spec import PlantParams

# Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, "Dynamic Identification of the Franka Emika
# Panda Robot With Retrieval of Feasible Parameters Using Penalty-Based Optimization", IEEE
# RA-L 4(4), 2019: the identified friction of each joint,
#   tau_f,i = phi1_i / (1 + exp(-phi2_i (qd_i + phi3_i))) - phi1_i / (1 + exp(-phi2_i phi3_i)),
# with their published phi (Nm, s/rad, rad/s). Smooth, asymmetric, zero at rest.
GAZ_PHI1_NM = np.array([0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489])
GAZ_PHI2_S_RAD = np.array([5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336])
GAZ_PHI3_RAD_S = np.array([0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047,
                           0.0035526])  # fmt: skip


def gaz_friction_nm(qd: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Gaz et al.'s friction torque at joint velocities ``qd`` (it opposes the motion: the
    plant applies minus this), times ``scale``, on joints 1-6 (:data:`GAZ_JOINTS`)."""
    p1, p2, p3 = GAZ_PHI1_NM, GAZ_PHI2_S_RAD, GAZ_PHI3_RAD_S
    n = min(len(qd), GAZ_JOINTS)
    out = np.zeros(len(qd))
    x = np.clip(-p2[:n] * (np.asarray(qd)[:n] + p3[:n]), -50.0, 50.0)  # (no overflow)
    out[:n] = scale * (p1[:n] / (1.0 + np.exp(x)) - p1[:n] / (1.0 + np.exp(-p2[:n] * p3[:n])))
    return out


def ripple_phases(run_seed: int, dof: int) -> np.ndarray:
    """The ripple's phase per joint (rad), drawn from the run's seed."""
    return np.random.default_rng([run_seed, 0x419]).uniform(0.0, 2 * math.pi, dof)


def state_torque_nm(params: PlantParams, q: np.ndarray, qd: np.ndarray,
                    phases: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """The torque the plant adds to the motors' as a function of its state: minus the sigmoid
    friction and the ripple NM sin(PER_RAD q_i + phase_i) (zero for other plants)."""
    out = np.zeros(len(q))
    if params.gaz_friction_scale > 0:
        out -= gaz_friction_nm(qd, params.gaz_friction_scale)
    if params.ripple_nm > 0:
        ph = ripple_phases(params.run_seed, len(q)) if phases is None else phases
        out += params.ripple_nm * np.sin(params.ripple_per_rad * np.asarray(q) + ph)
    return out


class PlantEffects:
    """The plant's run-time effects: the state-dependent torques and a pickup's mass on the
    follower's physics, actuator lag and noise on the applied torque, sensor noise on the
    agent's measurement. Deterministic for a reset seed."""

    def __init__(self, params: PlantParams, physics_dt_s: float, seed: int, dof: int):
        self.params = params
        self._rng = np.random.default_rng([seed, 0x91A7])
        self._lag = params.torque_lag_ms / 1000.0
        # Exact discretisation of d(tau)/dt = (u - tau) / T over one physics step.
        self._alpha = 1.0 - math.exp(-physics_dt_s / self._lag) if self._lag > 0 else 1.0
        self._tau = None
        self._dof = dof
        self.state_torques = params.state_torques
        self._phases = ripple_phases(params.run_seed, dof) if params.ripple_nm > 0 else None

    def reset(self, tau0: np.ndarray) -> None:
        self._tau = np.array(tau0, dtype=float)

    def command(self, tau_cmd: np.ndarray) -> np.ndarray:
        """The torque this control step asks of the actuators: the command plus noise."""
        if self.params.torque_noise_nm > 0:
            return tau_cmd + self._rng.normal(0.0, self.params.torque_noise_nm, self._dof)
        return tau_cmd

    def actuate(self, tau_cmd: np.ndarray) -> np.ndarray:
        """The torque of one physics step after the actuator's lag."""
        if self._lag <= 0:
            return tau_cmd
        self._tau = self._tau + self._alpha * (tau_cmd - self._tau)
        return self._tau

    def carry(self, model: mujoco.MjModel, t_s: float) -> None:
        """Put a pickup's payload on the follower from its time on (``t_s``: the run's time)."""
        if self.params.pickup_kg > 0:
            model.body_mass[model.body(PAYLOAD_BODY).id] = self.params.payload_at(t_s)

    def apply_state_torques(self, data: mujoco.MjData) -> None:
        """Before a physics step: the state-dependent torques at the follower's state."""
        if self.state_torques:
            n = self._dof
            data.qfrc_applied[:n] = state_torque_nm(
                self.params, data.qpos[:n], data.qvel[:n], self._phases
            )

    def sense(self, q: np.ndarray) -> np.ndarray:
        """The measured joint positions (what the observation carries)."""
        if self.params.sensor_noise_rad > 0:
            return q + self._rng.normal(0.0, self.params.sensor_noise_rad, self._dof)
        return q

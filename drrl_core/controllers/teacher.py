"""The privileged teacher of the residual: the torque the follower plant needs that the
agent's model does not give.

In simulation the plant is known. At the state and acceleration the law asks of the follower
when its torque acts (the predicted follower q_f, qd_f and Eq. (4)'s qdd_ref), the plant's
inverse dynamics minus the agent's is exactly the residual that makes the plant do what the
law computed:

    tau_teacher = ID_plant(q_f, qd_f, qdd_ref) - ID_agent(q_f, qd_f, qdd_ref)

(a payload's J^T m g at rest, a heavier arm's (M_p - M) qdd + (h_p - h), more friction's
extra friction force, a tilted base's gravity). A plant that adds a torque s(q, qd) to the
motors' (Gaz et al.'s sigmoid friction, a ripple; :func:`~drrl_core.plants.state_torque_nm`)
needs that much less: the teacher subtracts it. A pickup is read at the step's time.
Effects that are not a function of the state (actuator lag, noise) have no such torque and
the teacher leaves them alone. A student on the deployable
observation regresses it (:mod:`drrl_core.training.supervised`); privileged, it is also the
bound ``drrl-teacher`` of the mismatch table (:class:`TeacherAgent`).
"""

from __future__ import annotations

import numpy as np

from drrl_core import panda
from drrl_core.controllers.mismatch_basis import inverse_nm, plant_model
from drrl_core.controllers.registry import AgentContext, register
from drrl_core.controllers.residual import (
    ResidualAgent,
    ResidualCfg,
    agent_dynamics,
    make_estimator,
)
from drrl_core.dynamics import ArmDynamics
from drrl_core.plants import PlantParams, ripple_phases, state_torque_nm
from drrl_core.timing import CONTROL_PERIOD_S

TEACHER_RESIDUAL = ResidualCfg(replay_residual=False, law_friction=True)
"""The teacher's law: the friction feed-forward one the learned residual builds on; its
torque cancels the plant's, so the follower-side predictor does not replay it."""


class MismatchTeacher:
    """ID_plant - ID_agent at a state and acceleration, for one plant's parameters."""

    def __init__(self, params: PlantParams, agent_dyn: ArmDynamics):
        self.params = params
        """The plant (its structure built in; its state torques read from it at each call,
        so a caller may swap in another run's params of the same structure)."""
        self.agent_dyn = agent_dyn
        self.model, self.data = plant_model(params, agent_dyn)
        self._phases: tuple[int, np.ndarray] | None = None

    def torque_nm(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        plant = inverse_nm(self.model, self.data, q, qd, qdd)
        out = plant - self.agent_dyn.computed_torque(q, qd, qdd)
        p = self.params
        if p.state_torques:
            if self._phases is None or self._phases[0] != p.run_seed:
                self._phases = (p.run_seed, ripple_phases(p.run_seed, len(q)))
            out -= state_torque_nm(p, q, qd, self._phases[1])
        return out

    def for_agent(self, agent) -> np.ndarray:
        """The teacher at ``agent``'s prepared step (a :class:`NominalAgent`)."""
        return self.torque_nm(*agent.law_state())


class TeacherAgent(ResidualAgent):
    """The privileged bound of the residual: the law plus the teacher's torque, read from
    the true plant (``AgentObservation.plant``) at every step; no cancel, no policy."""

    def __init__(self, name, estimator, cfg, dyn, rcfg, period_s: float = CONTROL_PERIOD_S):
        super().__init__(name, estimator, cfg, dyn, rcfg)
        self._teacher: MismatchTeacher | None = None
        self.period_s = period_s

    def act(self, obs) -> np.ndarray:
        self.prepare(obs)
        params = (obs.plant or PlantParams()).at(obs.step * self.period_s)
        t = self._teacher
        if t is None or t.params.structural != params.structural:
            t = self._teacher = MismatchTeacher(params, self.dyn)
        t.params = params
        res = np.clip(t.for_agent(self), -panda.TORQUE_LIMIT_NM, panda.TORQUE_LIMIT_NM)
        res[6:] = 0.0
        return self.command(residual=res)


@register("drrl-teacher", "drrl-nominal-ff plus the privileged teacher: the torque the true "
          "plant needs that the agent's model lacks, at the state the law targets (a bound, "
          "not a controller; what the learned residual regresses)", privileged=True,
          weights=("estimator.pt",))  # fmt: skip
def _drrl_teacher(ctx: AgentContext) -> TeacherAgent:
    rcfg = TEACHER_RESIDUAL
    est = make_estimator("lstm", ctx)
    dyn = agent_dynamics(ctx, rcfg)
    return TeacherAgent("drrl-teacher", est, ctx.nominal, dyn, rcfg, ctx.period_s)

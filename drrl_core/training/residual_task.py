"""The residual agent as the training environment's task (a ``PolicyTask`` of
:mod:`drrl_core.training.env`): the agent built from a :class:`ResidualCfg`, and the reward
of each step (:mod:`drrl_core.training.reward`), with SAC fine-tuning's trust region toward a
student."""

from __future__ import annotations

from dataclasses import dataclass, field

from drrl_core.controllers.registry import AgentContext
from drrl_core.controllers.residual import (
    ResidualAgent,
    ResidualCfg,
    agent_dynamics,
    make_estimator,
)
from drrl_core.loop import StepRecord
from drrl_core.policy_io import NumpyPolicy
from drrl_core.training.reward import RewardCfg, regulariser, residual_reward


@dataclass(frozen=True)
class ResidualTask:
    """The residual agent in the training environment (a ``PolicyTask``)."""

    residual: ResidualCfg = field(default_factory=ResidualCfg)
    reward_cfg: RewardCfg = field(default_factory=RewardCfg)
    estimator: str = "lstm"
    policy: NumpyPolicy | None = None
    anchor: NumpyPolicy | None = None
    """SAC fine-tuning: the supervised student the actor starts at; the regulariser then
    costs the distance to its action, lambda_bc mean((a - a_student)^2), instead of the
    action's size (a trust region toward the student, in the reward)."""
    bc_lambda: float = 0.5

    @property
    def obs_dim(self) -> int:
        return self.residual.obs_dim

    @property
    def act_dim(self) -> int:
        return self.residual.act_dim

    @property
    def decision_steps(self) -> int:
        """Control steps one environment step holds the action for."""
        return self.residual.decision_steps

    def make_agent(self, ctx: AgentContext) -> ResidualAgent:
        est = make_estimator(self.estimator, ctx)
        dyn = agent_dynamics(ctx, self.residual)
        agent = ResidualAgent("drrl", est, ctx.nominal, dyn, self.residual, self.policy)
        agent.anchor = self.anchor
        return agent

    def reward(self, agent: ResidualAgent, record: StepRecord, action, leader) -> float:
        r = residual_reward(self.reward_cfg, record, agent.last_learned_nm, agent.info,
                            leader, 6, self.residual.bound_nm)[0]  # fmt: skip
        if self.anchor is None or record.diverged:
            return r
        return r - self._size_reg(agent) + self._anchor_reg(agent)

    def _size_reg(self, agent: ResidualAgent) -> float:
        # (on the torque of joints 1-6, whatever the action's own form)
        return regulariser(self.reward_cfg, agent.last_learned_nm, 6, self.residual.bound_nm)

    def _anchor_reg(self, agent: ResidualAgent) -> float:
        return -self.bc_lambda * agent.anchor_gap

    def divergence_reward(self) -> float:
        low = self.reward_cfg.reward_clip[0]
        return low * (1 + self.reward_cfg.divergence_steps)

    def own_reward(self, agent: ResidualAgent) -> float:
        return self._size_reg(agent) if self.anchor is None else self._anchor_reg(agent)

"""Hand-written cancels of what the nominal model gets wrong, registered as controllers: the
residual's design with no policy (the strongest hand-written rivals of the learned residual).
"""

from __future__ import annotations

from dataclasses import replace

from drrl_core.controllers.registry import AgentContext, register
from drrl_core.controllers.residual import ResidualAgent, agent_dynamics, make_estimator
from drrl_core.controllers.residual_cfg import LEARNED_RESIDUAL, MISMATCH_RESIDUAL, ResidualCfg

GATED_CANCEL = replace(LEARNED_RESIDUAL, cancel="gated")
"""``drrl-nominal-gated``'s residual: :data:`LEARNED_RESIDUAL`'s with the gated cancel."""


def _cancel_agent(name: str, rcfg: ResidualCfg, ctx: AgentContext) -> ResidualAgent:
    """A hand-written cancel alone: ``rcfg``'s residual with no policy."""
    est = make_estimator("lstm", ctx)
    return ResidualAgent(name, est, ctx.nominal, agent_dynamics(ctx, rcfg), rcfg)


@register("drrl-nominal-dob", "drrl-nominal-ff plus minus the follower-side predictor's "
          "disturbance estimate as the residual (hand-written: drrl-sac's cancel with a "
          "zero policy)", weights=("estimator.pt",))  # fmt: skip
def _drrl_nominal_dob(ctx: AgentContext) -> ResidualAgent:
    return _cancel_agent("drrl-nominal-dob", MISMATCH_RESIDUAL, ctx)


@register("drrl-nominal-adapt", "drrl-nominal-ff plus a hand-written adaptive cancel: the "
          "plant's payload, mass and friction read from the disturbance estimate by least "
          "squares with forgetting on the mismatch basis, their torque fed forward (drrl's "
          "cancel with a zero policy)", weights=("estimator.pt",))  # fmt: skip
def _drrl_nominal_adapt(ctx: AgentContext) -> ResidualAgent:
    return _cancel_agent("drrl-nominal-adapt", LEARNED_RESIDUAL, ctx)


@register("drrl-nominal-gated", "drrl-nominal-dob plus, per joint, the change of the "
          "disturbance that the adaptive cancel's reading predicts, as far as that prediction "
          "has come true (hand-written: the dob where the reading is a misread, near the "
          "adaptive cancel where it is right)", weights=("estimator.pt",))  # fmt: skip
def _drrl_nominal_gated(ctx: AgentContext) -> ResidualAgent:
    return _cancel_agent("drrl-nominal-gated", GATED_CANCEL, ctx)

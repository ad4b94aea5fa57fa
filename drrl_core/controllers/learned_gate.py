"""``drrl-gate``: the learned residual posed as a gate between the two hand-written cancels.

On top of the adaptive cancel (``drrl-nominal-adapt``), the policy outputs per joint the
share of the step to the gated cancel (``drrl-nominal-gated``) that the residual adds
(:data:`~drrl_core.controllers.residual_cfg.GATE_RESIDUAL`): a plant the adaptive cancel's
basis spans wants none of it (the gated cancel's horizon-old base costs 5-13 % there), one it
misreads (a tilted base, per-link errors) wants all of it. The policy observes what tells them
apart, the gate's weight, the step and the disturbance estimate, and is the supervised student
of the privileged teacher (``drrl train-residual --student gate``), fitted in torque.
"""

from __future__ import annotations

from drrl_core.controllers.registry import AgentContext, register
from drrl_core.controllers.residual import ResidualAgent, policy_agent

GATE_FILE = "residual_gate.pt"


@register("drrl-gate", "drrl's adaptive cancel plus a learned gate: per joint, the share of "
          "the step to the gated cancel, the supervised student of the privileged teacher "
          "(drrl train-residual --student gate)", weights=("estimator.pt", GATE_FILE))  # fmt: skip
def _drrl_gate(ctx: AgentContext) -> ResidualAgent:
    return policy_agent("drrl-gate", GATE_FILE, ctx)

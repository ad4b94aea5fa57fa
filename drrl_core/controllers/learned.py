"""Controllers with the trained LSTM estimator (DR-RL Section 3.1) and the nominal law.

- ``drrl-nominal``: the LSTM estimator's anchored rollout to the time the torque acts, the
  follower-side predictor and Eq. (3)-(4); no residual policy.
- ``drrl-nominal-now``: the same network estimating the paper's "now" (lead 0).
- ``drrl-nominal-hold``: the same network as a single-step predictor: one step forward per
  arrival, held in between (what Section 3.1.2 argues against).

The shipped weights (``drrl_core/weights/estimator.pt``) are loaded once per process
(:mod:`drrl_core.controllers.weights`); the training code swaps in the network being trained
with :func:`using_net`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from drrl_core.controllers import weights
from drrl_core.controllers.nominal import NominalAgent
from drrl_core.controllers.registry import AgentContext, register
from drrl_core.estimators.lstm import FastARLSTM, LSTMEstimator, LSTMEstimatorCfg
from drrl_core.estimators.lstm_net import load_weights

ESTIMATOR_CAP_STEPS = 60
"""The rollout's horizon cap before the lead: the largest paper delay (240 ms, 60 steps)."""

ESTIMATOR_WEIGHTS = ("estimator.pt",)


def shipped_net(path: Path | None = None) -> FastARLSTM:
    """The network of ``path`` (default: the shipped one), loaded once per process (or the one
    training validates)."""
    path = Path(path or weights.shipped("estimator.pt")).resolve()
    return weights.cached("estimator", path, lambda: FastARLSTM(*load_weights(path)[:2]))


def using_net(net: FastARLSTM):
    """Build the learned controllers on ``net`` instead of the shipped weights (training's
    closed-loop validation)."""
    return weights.override("estimator", net)


def lstm_estimator(ctx: AgentContext, name: str, lead_steps: int | None = None,
                   mode: str = "rollout") -> LSTMEstimator:  # fmt: skip
    """The shipped LSTM run to ``lead_steps`` past now (None: the time the torque acts)."""
    lead = ctx.nominal.action_delay_steps if lead_steps is None else lead_steps
    cfg = LSTMEstimatorCfg(max_horizon_steps=ESTIMATOR_CAP_STEPS + lead, mode=mode)
    return LSTMEstimator(shipped_net(), cfg, name)


def _agent(name: str, ctx: AgentContext, mode: str, lead_steps: int | None) -> NominalAgent:
    est = lstm_estimator(ctx, name, lead_steps, mode)
    return NominalAgent(name, est, replace(ctx.nominal, lead_steps=lead_steps), ctx.dyn())


@register("drrl-nominal", "Eq. (3)-(4) on the LSTM estimator's anchored autoregressive rollout "
          "(Sec. 3.1) to the time the torque acts, with the follower-side predictor",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal(ctx: AgentContext):
    return _agent("drrl-nominal", ctx, "rollout", None)


@register("drrl-nominal-now", "drrl-nominal with the estimate for the paper's 'now' (lead 0) "
          "instead of the time the torque acts (ablation)",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal_now(ctx: AgentContext):
    return _agent("drrl-nominal-now", ctx, "rollout", 0)


@register("drrl-nominal-hold", "drrl-nominal with one LSTM step per arrival, held in between "
          "(a single-step predictor; ablation)",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal_hold(ctx: AgentContext):
    return _agent("drrl-nominal-hold", ctx, "hold", None)

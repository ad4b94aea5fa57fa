"""Controllers with the trained LSTM estimator (DR-RL Section 3.1) and the nominal law.

The agent's estimator (:func:`agent_estimator`) is the LSTM's anchored rollout fused with
the Kalman ``extrapolate`` by their recent innovations (:mod:`drrl_core.estimators.fusion`):
the network where it has been predicting the samples better, the Kalman filter where that
has (a leader at rest, a slow path).

- ``drrl-nominal``: the agent's estimator to the time the torque acts, the follower-side
  predictor and Eq. (3)-(4); no residual policy.
- ``drrl-nominal-lstm``: the network alone (the paper's estimator; ablation).
- ``drrl-nominal-now``: the network alone estimating the paper's "now" (lead 0).
- ``drrl-nominal-hold``: the network alone as a single-step predictor: one step forward per
  arrival, held in between (what Section 3.1.2 argues against).
- ``drrl-nominal-unblended``: ``drrl-nominal`` whose network re-anchors reach the law as steps.
- ``drrl-nominal-ff``: ``drrl-nominal`` whose law feeds the identified Coulomb friction
  forward: the strongest hand-written rival of the residual (the mismatch issue).
- ``drrl-nominal-select``: ``drrl-nominal`` whose fusion follows the best-predicting of its
  least-squares weight, the Kalman filter and the network over the last 0.1 s of samples.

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
from drrl_core.dynamics import ArmDynamics, DynamicsCfg
from drrl_core.estimators.fusion import FusionCfg, InnovationFusion
from drrl_core.estimators.kalman import KalmanExtrapolator
from drrl_core.estimators.lstm import FastARLSTM, LSTMEstimator, LSTMEstimatorCfg
from drrl_core.estimators.lstm_net import load_weights

ESTIMATOR_CAP_STEPS = 60
"""The rollout's horizon cap before the lead: the largest paper delay (240 ms, 60 steps)."""

ESTIMATOR_WEIGHTS = ("estimator.pt",)
BLEND_STEPS = 2.0
"""The re-anchor blend's time constant (8 ms). Measured on ``lissajous`` (seed 0, 20 s,
paper-low / high / var): 0 gives 8.8 / 14.2 / 5.5 mm at 4.5 / 6.9 / 5.0 Nm chatter, 1 gives
9.3 / 14.8 / 5.8 mm at 2.7 / 3.9 / 3.2 Nm, 2 gives 9.6 / 15.2 / 6.0 mm at 1.9 / 2.7 / 2.2 Nm,
4 gives 10.3 / 16.0 / 6.4 mm at 1.4 / 1.9 / 1.5 Nm: 2 is the smallest that halves the
chatter, for 7-9 % more error (docs/benchmark.md, "Chatter")."""


def shipped_net(path: Path | None = None) -> FastARLSTM:
    """The network of ``path`` (default: the shipped one), loaded once per process (or the one
    training validates)."""
    path = Path(path or weights.shipped("estimator.pt")).resolve()
    return weights.cached("estimator", path, lambda: FastARLSTM(*load_weights(path)[:2]))


def using_net(net: FastARLSTM):
    """Build the learned controllers on ``net`` instead of the shipped weights (training's
    closed-loop validation)."""
    return weights.override("estimator", net)


def lstm_estimator(
    ctx: AgentContext,
    name: str,
    lead_steps: int | None = None,
    mode: str = "rollout",
    blend_steps: float = BLEND_STEPS,
) -> LSTMEstimator:
    """The shipped LSTM run to ``lead_steps`` past now (None: the time the torque acts)."""
    lead = ctx.nominal.action_delay_steps if lead_steps is None else lead_steps
    cap = ESTIMATOR_CAP_STEPS + lead
    cfg = LSTMEstimatorCfg(max_horizon_steps=cap, mode=mode, blend_steps=blend_steps)
    return LSTMEstimator(shipped_net(), cfg, name)


SELECT_MEMORY_S = 0.1
"""``drrl-nominal-select``'s selection memory (:attr:`FusionCfg.select_memory_s`): the
known-answer switch follows the exact arm within 0.21 s of a network gone wrong and 0.42 s
of one come right (0.17 s of it the samples' delay and the lead), against 1.1 s and never
within 3 s for the least-squares weight alone (``tests/test_fusion.py``)."""


def agent_estimator(
    ctx: AgentContext,
    name: str,
    blend_steps: float = BLEND_STEPS,
    lead_steps: int | None = None,
    fusion: FusionCfg = FusionCfg(),
) -> InnovationFusion:
    """The agent's estimator to ``lead_steps`` past now (None: the time the torque acts): the
    Kalman extrapolation corrected by the network as far as its recent innovations earn (the
    estimator issue)."""
    lstm = lstm_estimator(ctx, "lstm", lead_steps, "rollout", blend_steps)
    kalman = KalmanExtrapolator(period_s=ctx.period_s)
    return InnovationFusion(kalman, lstm, fusion, name, ctx.period_s)


def _agent(
    name: str,
    ctx: AgentContext,
    mode: str = "fused",
    lead_steps: int | None = None,
    blend_steps: float = BLEND_STEPS,
    dyn: ArmDynamics | None = None,
    fusion: FusionCfg = FusionCfg(),
) -> NominalAgent:
    """``mode``: ``fused`` (the agent's estimator) or the network alone (``rollout``, ``hold``)."""
    if mode == "fused":
        est = agent_estimator(ctx, name, blend_steps, lead_steps, fusion)
    else:
        est = lstm_estimator(ctx, name, lead_steps, mode, blend_steps)
    return NominalAgent(name, est, replace(ctx.nominal, lead_steps=lead_steps), dyn or ctx.dyn())


@register("drrl-nominal", "Eq. (3)-(4) on the LSTM estimator's anchored autoregressive rollout "
          "(Sec. 3.1) fused with the Kalman extrapolation by their innovations, to the time the "
          "torque acts, with the follower-side predictor",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal(ctx: AgentContext):
    return _agent("drrl-nominal", ctx)


@register("drrl-nominal-lstm", "drrl-nominal on the LSTM rollout alone, as the paper runs it "
          "(no Kalman arm; ablation)",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal_lstm(ctx: AgentContext):
    return _agent("drrl-nominal-lstm", ctx, "rollout")


@register("drrl-nominal-now", "drrl-nominal-lstm with the estimate for the paper's 'now' (lead 0) "
          "instead of the time the torque acts (ablation)",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal_now(ctx: AgentContext):
    return _agent("drrl-nominal-now", ctx, "rollout", 0)


@register("drrl-nominal-hold", "drrl-nominal-lstm with one LSTM step per arrival, held in "
          "between (a single-step predictor; ablation)",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal_hold(ctx: AgentContext):
    return _agent("drrl-nominal-hold", ctx, "hold")


@register("drrl-nominal-unblended", "drrl-nominal without the network's re-anchor blend: each "
          "new anchor reaches the law as a step (ablation)",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal_unblended(ctx: AgentContext):
    return _agent("drrl-nominal-unblended", ctx, blend_steps=0.0)


@register("drrl-nominal-ff", "drrl-nominal whose law also feeds the identified Coulomb friction "
          "forward (the agent's analytic model of what the residual could learn)",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal_ff(ctx: AgentContext):
    return _agent("drrl-nominal-ff", ctx, dyn=ArmDynamics(DynamicsCfg(law_friction=True)))


@register("drrl-nominal-select", "drrl-nominal whose fusion follows whichever of its "
          "least-squares weight, the Kalman filter alone and the network alone predicted the "
          "last 0.1 s of samples best (a candidate for the agent's estimator)",
          weights=ESTIMATOR_WEIGHTS)  # fmt: skip
def _drrl_nominal_select(ctx: AgentContext):
    return _agent("drrl-nominal-select", ctx, fusion=FusionCfg(select_memory_s=SELECT_MEMORY_S))

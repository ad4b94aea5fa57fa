"""The hand-written controllers: Eq. (3)-(4) on the held sample, on an oracle, or on a
Kalman extrapolation of the samples (no learned part, no weights file)."""

from __future__ import annotations

from dataclasses import replace

from drrl_core.controllers.base import Controller
from drrl_core.controllers.nominal import NominalAgent
from drrl_core.controllers.registry import AgentContext, register
from drrl_core.dynamics import ArmDynamics, DynamicsCfg
from drrl_core.estimators import HoldEstimator, KalmanExtrapolator, OracleEstimator


@register("pd", "the paper's vanilla baseline: Eq. (3)-(4) on the held sample and the delayed "
          "follower observation, no prediction of either")  # fmt: skip
def _pd(ctx: AgentContext) -> Controller:
    cfg = replace(ctx.nominal, follower_predictor=False, acceleration_feedforward=False)
    return NominalAgent("pd", HoldEstimator(), cfg, ctx.dyn())


@register("hold", "Eq. (3)-(4) on the held sample, with the follower-side predictor")
def _hold(ctx: AgentContext) -> Controller:
    return NominalAgent("hold", HoldEstimator(), ctx.nominal, ctx.dyn())


@register("oracle", "Eq. (3)-(4) on the true leader state now (the paper's estimator target)",
          privileged=True)  # fmt: skip
def _oracle(ctx: AgentContext) -> Controller:
    return NominalAgent("oracle", OracleEstimator(ahead=False), ctx.nominal, ctx.dyn())


@register("oracle-ahead", "Eq. (3)-(4) on the true leader state when the torque acts "
          "(now + action delay): the lower bound of this loop", privileged=True)  # fmt: skip
def _oracle_ahead(ctx: AgentContext) -> Controller:
    return NominalAgent("oracle-ahead", OracleEstimator(ahead=True), ctx.nominal, ctx.dyn())


@register("oracle-ahead-ff", "oracle-ahead whose law also feeds the identified Coulomb "
          "friction forward: the lower bound of drrl-nominal-ff's and drrl's law",
          privileged=True)  # fmt: skip
def _oracle_ahead_ff(ctx: AgentContext) -> Controller:
    dyn = ArmDynamics(DynamicsCfg(law_friction=True))
    return NominalAgent("oracle-ahead-ff", OracleEstimator(ahead=True), ctx.nominal, dyn)


@register("extrapolate", "Eq. (3)-(4) on a constant-acceleration Kalman filter per joint, "
          "rolled forward to the time the torque acts (classical predictor)")  # fmt: skip
def _extrapolate(ctx: AgentContext) -> Controller:
    est = KalmanExtrapolator(period_s=ctx.period_s)
    return NominalAgent("extrapolate", est, ctx.nominal, ctx.dyn())

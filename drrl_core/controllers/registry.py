"""Registered controllers: a name, one line of description, and a factory.

New controllers (learned ones in their own modules) register here and appear in
``drrl eval --list``, the benchmark and the playground without further changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from drrl_core.controllers.base import Controller
from drrl_core.controllers.nominal import NominalAgent, NominalCfg
from drrl_core.dynamics import ArmDynamics
from drrl_core.estimators import HoldEstimator, KalmanExtrapolator, OracleEstimator


@dataclass
class AgentContext:
    """What a factory needs to build an agent for one loop."""

    nominal: NominalCfg
    """Gains, delays in steps, and whether the follower-side predictor is on."""
    period_s: float = 0.004
    dynamics: ArmDynamics | None = None
    """The agent's model; built on demand and shared between agents of one process."""

    def dyn(self) -> ArmDynamics:
        if self.dynamics is None:
            self.dynamics = ArmDynamics()
        return self.dynamics


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    description: str
    factory: Callable[[AgentContext], Controller]
    privileged: bool = False
    """Reads the true leader state (an oracle: a bound, not a deployable controller)."""


REGISTRY: dict[str, ControllerSpec] = {}


class UnknownControllerError(ValueError):
    pass


def register(name: str, description: str, privileged: bool = False):
    def deco(factory: Callable[[AgentContext], Controller]):
        REGISTRY[name] = ControllerSpec(name, description, factory, privileged)
        return factory

    return deco


def controller_names() -> list[str]:
    _load_plugins()
    return list(REGISTRY)


def get_spec(name: str) -> ControllerSpec:
    _load_plugins()
    if name not in REGISTRY:
        raise UnknownControllerError(
            f"unknown controller {name!r}; registered: {', '.join(REGISTRY)}"
        )
    return REGISTRY[name]


def make_controller(name: str, ctx: AgentContext) -> Controller:
    return get_spec(name).factory(ctx)


def probe_controllers(
    names: list[str] | None = None, ctx: AgentContext | None = None
) -> tuple[list[str], dict[str, str]]:
    """Build each controller once: (the ones that work, {name: why not} for the rest).

    A learned controller whose weights file is missing, truncated or from another
    architecture fails here with its loader's message naming the file, so the server can
    offer the controllers that remain and the benchmark can refuse before any run starts.
    """
    names = controller_names() if names is None else names
    ctx = ctx or AgentContext(NominalCfg())
    ok, failed = [], {}
    for name in names:
        try:
            make_controller(name, ctx)
        except UnknownControllerError:
            raise
        except (RuntimeError, ValueError, OSError, KeyError) as e:
            failed[name] = f"{type(e).__name__}: {e}"
        else:
            ok.append(name)
    return ok, failed


_PLUGINS: tuple[str, ...] = (
    "drrl_core.controllers.learned",
    "drrl_core.pmdc",
    "drrl_core.residual",
)  # learned
_loaded = False


def _load_plugins() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    import importlib

    for mod in _PLUGINS:
        importlib.import_module(mod)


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


@register("extrapolate", "Eq. (3)-(4) on a constant-acceleration Kalman filter per joint, "
          "rolled forward to the time the torque acts (classical predictor)")  # fmt: skip
def _extrapolate(ctx: AgentContext) -> Controller:
    est = KalmanExtrapolator(period_s=ctx.period_s)
    return NominalAgent("extrapolate", est, ctx.nominal, ctx.dyn())

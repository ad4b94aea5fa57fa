"""Registered controllers: a name, one line of description, and a factory.

A controller module registers its controllers with :func:`register`; the package imports
every such module (``drrl_core/controllers/__init__.py``), so they appear in
``drrl eval --list``, the benchmark and the playground without further changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from drrl_core.controllers.base import Controller
from drrl_core.controllers.nominal import NominalCfg
from drrl_core.dynamics import ArmDynamics
from drrl_core.timing import CONTROL_PERIOD_S

if TYPE_CHECKING:
    from drrl_core.loop import LoopCfg


@dataclass
class AgentContext:
    """What a factory needs to build an agent for one loop."""

    nominal: NominalCfg
    """Gains, delays in steps, and whether the follower-side predictor is on."""
    period_s: float = CONTROL_PERIOD_S
    dynamics: ArmDynamics | None = None
    """The agent's model; built on demand and shared between agents of one process."""

    @classmethod
    def for_loop(cls, cfg: LoopCfg, dyn: ArmDynamics | None = None) -> AgentContext:
        """The agent's side of a loop setting: gains, delays in steps, the predictor."""
        nominal = NominalCfg(
            natural_freq_rad_s=cfg.natural_freq_rad_s,
            obs_delay_steps=cfg.obs_delay_steps,
            action_delay_steps=cfg.action_delay_steps,
            follower_predictor=cfg.follower_predictor == "model",
        )
        return cls(nominal, cfg.period_s, dyn)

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
    weights: tuple[str, ...] = ()
    """The shipped weights files it loads (:mod:`drrl_core.controllers.weights`): a run's
    identity includes their content, and a remote worker receives them with its task."""


REGISTRY: dict[str, ControllerSpec] = {}


class UnknownControllerError(ValueError):
    pass


def register(name: str, description: str, privileged: bool = False,
             weights: tuple[str, ...] = ()):  # fmt: skip
    def deco(factory: Callable[[AgentContext], Controller]):
        REGISTRY[name] = ControllerSpec(name, description, factory, privileged, weights)
        return factory

    return deco


def controller_names() -> list[str]:
    return list(REGISTRY)


def get_spec(name: str) -> ControllerSpec:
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

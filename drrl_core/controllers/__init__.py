"""Controllers: the protocol, the nominal computed-torque agent, the registry and every
registered controller (hand-written, then learned, in ``drrl eval --list`` order)."""

from drrl_core.controllers import (  # noqa: F401
    classical,
    learned,
    pmdc,
    residual,
    residual_rows,
    teacher,
)
from drrl_core.controllers.base import AgentInfo, AgentObservation, Controller
from drrl_core.controllers.nominal import NominalAgent, NominalCfg
from drrl_core.controllers.registry import (
    REGISTRY,
    AgentContext,
    UnknownControllerError,
    controller_names,
    get_spec,
    make_controller,
    probe_controllers,
    register,
)

__all__ = [
    "REGISTRY",
    "AgentContext",
    "AgentInfo",
    "AgentObservation",
    "Controller",
    "NominalAgent",
    "NominalCfg",
    "UnknownControllerError",
    "controller_names",
    "get_spec",
    "make_controller",
    "probe_controllers",
    "register",
]

# The hand-written cancels on the residual's design register after the learned controllers
# they are built from, and the learned gate between two of them after those (``drrl eval
# --list``'s order).
from drrl_core.controllers import cancels, learned_gate  # noqa: E402, F401

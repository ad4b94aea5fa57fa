"""The clock of the loop: one source for the control period and the physics step.

The paper's loop runs at 250 Hz; the follower's physics at 1 ms (the authors' code; the
benchmark allows at most 2 ms). Every module that needs a period takes it from here or from
:class:`drrl_core.loop.LoopCfg`, whose defaults are these.
"""

CONTROL_PERIOD_S = 0.004
"""Control period: 4 ms (250 Hz)."""
PHYSICS_DT_S = 0.001
"""Follower physics step."""


def steps_of(duration_s: float, period_s: float = CONTROL_PERIOD_S) -> int:
    """Whole control periods in ``duration_s`` (rounded to the nearest)."""
    return int(round(duration_s / period_s))

"""The run's controls: the leader's target, the pause, single steps."""

from __future__ import annotations

from pydantic import Field, StrictBool, StrictFloat, StrictInt

from app.web.schemas.base import _Strict


class TargetIn(_Strict):
    position: tuple[StrictFloat, StrictFloat, StrictFloat] = Field(
        description="[x, y, z] in m, the leader's base frame"
    )


class PauseIn(_Strict):
    paused: StrictBool | None = Field(None, description="omit to toggle")


class StepIn(_Strict):
    n: StrictInt = Field(1, ge=1, le=2500, description="control steps to advance")

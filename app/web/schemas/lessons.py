"""The lessons: one shown, in one of its two settings."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, StrictStr

from app.web.schemas.base import _Strict
from app.web.schemas.faults import FaultOut


class LessonIn(_Strict):
    name: StrictStr = Field(description="a lesson of GET /api/lessons")
    variant: Literal["A", "B"] = Field("A", description="which of its two settings to show")


class LessonOut(BaseModel):
    name: str
    variant: str
    label: str
    caption: list[str]
    fault: FaultOut | None

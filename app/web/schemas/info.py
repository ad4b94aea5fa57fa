"""The server's fixed facts: its controllers, its health, the results directory."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field


class ControllerOut(BaseModel):
    name: str
    description: str
    privileged: bool = Field(description="reads the true leader state (an oracle bound)")
    available: bool = Field(True, description="false when it cannot be built here")
    error: str | None = Field(None, description="why not (e.g. a missing or corrupt weights file)")


class HealthOut(BaseModel):
    status: Literal["ok"]
    viser_port: int | None = Field(description="the 3D view's port on this host")
    sim_running: bool


class ResultsDir(BaseModel):
    name: str
    modified: float
    files: list[str] = Field(description="paths under /results/")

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


class WeightSetOut(BaseModel):
    name: str = Field(description="shipped, or the --weights folder's name")
    dir: str
    what: str = Field(description="a residual training run, a folder of weights files, ...")
    replaces: list[str] = Field(description="the shipped files it replaces")


class WeightFileOut(BaseModel):
    from_: Literal["yours", "shipped"] = Field(alias="from")
    file: str = Field(description="the file loaded")


class WeightsOut(BaseModel):
    active: str = Field(description="the set the controllers load (shipped without --weights)")
    sets: list[WeightSetOut] = Field(description="the weight sets this server was given")
    files: dict[str, WeightFileOut] = Field(description="each shipped weights file's name: the "
                                            "file loaded for it")  # fmt: skip
    controllers: dict[str, dict[str, Literal["yours", "shipped"]]] = Field(
        description="each learned controller: where each of its weights files comes from"
    )
    shipped_twins: list[str] = Field(
        default_factory=list,
        description="with --weights: the learned controllers that load one of its files, "
        "again on the shipped weights (NAME@shipped; a controller or compare choice, for "
        "an A/B of the shipped policy and yours)",
    )

"""What the 3D view draws, the agent's belief and the network's delay charts."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, Field, StrictBool, StrictInt

from app.sim.config import WINDOW_PX_RANGE
from app.web.schemas.base import Vec3, _Strict
from drrl_core.channel import RECEIVERS

WindowPx = Annotated[
    list[Annotated[StrictInt, Field(ge=WINDOW_PX_RANGE[0], le=WINDOW_PX_RANGE[1])]],
    Field(min_length=2, max_length=2),
]
"""A browser window's [width, height] in pixels."""


class ViewPatch(_Strict):
    """What the 3D view draws beyond the robots; any subset."""

    sample_arm: StrictBool | None = Field(
        None, description="an orange wireframe Panda at the agent's delayed sample"
    )
    estimate_arm: StrictBool | None = Field(
        None, description="a green wireframe Panda at the estimator's prediction"
    )
    rollout: StrictBool | None = Field(
        None, description="the estimator's rollout: predicted tool positions, anchor to target"
    )
    compare_arm: StrictBool | None = Field(None, description="the compare follower's arm")
    torques: StrictBool | None = Field(
        None, description="the Torques tab's bars and charts (the GUI's 'Show torques')"
    )
    window_px: WindowPx | None = Field(
        None,
        description="the browser window the view is laid out for, [width, height] px: "
        "the page sends its own, and the charts' size follows it",
    )

    def as_patch(self) -> dict:
        return self.model_dump(exclude_none=True)


class ViewOut(BaseModel):
    sample_arm: bool
    estimate_arm: bool
    rollout: bool
    compare_arm: bool
    torques: bool
    window_px: list[int] | None = Field(
        None, description="the browser window the view is laid out for (None: the default)"
    )


class BeliefOut(BaseModel):
    sample_q: list[float] = Field(description="the delayed sample the agent holds, rad")
    estimate_q: list[float] | None = Field(description="its estimate for the time the torque acts")
    rollout_ee_m: list[Vec3] | None = Field(
        description="the estimator's rollout as TCP points (leader base frame, m), from its "
        "anchor to the target step"
    )
    rollout_kind: Literal["kalman", "anchor", "sample"] | None = Field(
        description="kalman: the filter's own rollout; anchor / sample: a Hermite curve from "
        "the anchor (or the held sample) to the estimate"
    )
    anchor_step: int | None
    target_step: int | None


class AgeHistogramOut(BaseModel):
    edges_ms: list[float] = Field(description="bin edges (ms), each bin whole control periods")
    held: list[float] = Field(description="fraction of the steps of the last 10 s whose held "
                              "sample's age fell in each bin")  # fmt: skip
    configured: list[float] = Field(description="probability of each bin under the configured "
                                    "per-packet delay, rounded up to whole periods")  # fmt: skip
    held_mean_ms: float | None
    configured_mean_ms: float


class PacketsOut(BaseModel):
    sent_s: list[float] = Field(description="send times relative to now (s), sorted")
    arrival_s: list[float] = Field(description="arrival times relative to now (s); > 0: still "
                                   "in flight")  # fmt: skip
    lost: list[bool] = Field(description="lost, or blocked by an outage: it never arrives")
    in_flight: int
    lost_fraction: float


class NetworkOut(BaseModel):
    delay: str = Field(description="the configured delay spec")
    configured: str = Field(description="the configured distribution in words")
    receiver: Literal[RECEIVERS]  # type: ignore[valid-type]
    loss: float
    window_s: float = Field(description="the packet timeline's span (s)")
    histogram: AgeHistogramOut
    packets: PacketsOut

    @classmethod
    def of(cls, d: dict) -> NetworkOut:
        def lists(x: dict) -> dict:
            return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in x.items()}

        return cls(**{**d, "histogram": lists(d["histogram"]), "packets": lists(d["packets"])})

"""The statistics of ``GET /api/metrics``."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.web.schemas.faults import FaultOut
from app.web.schemas.state import Divergence


class MetricsOut(BaseModel):
    window_s: float = Field(description="simulated time the statistics cover (up to 10 s)")
    samples: int
    mean_error_m: float | None
    p95_error_m: float | None
    max_error_m: float | None
    mean_sample_age_ms: float | None = Field(description="age of the sample the agent held")
    mean_newest_age_ms: float | None = Field(
        None, description="age of the newest sample received so far (by send time)"
    )
    step_cost_median_ms: float | None = Field(description="agent step + leader IK, wall ms")
    step_cost_p99_ms: float | None
    realtime_factor: float
    paused: bool
    steps: int
    t: float
    divergences: int
    last_divergence: Divergence | None
    run_divergences: int
    divergences_by_controller: dict[str, int]
    injected_faults: list[FaultOut] = Field(description="faults injected since the loop was built")
    sim_speed: float = Field(description="slow motion: simulated s per wall s")
    compare: str | None = Field(None, description="the compare follower's controller, if any")
    compare_mean_error_m: float | None = Field(
        None, description="the compare follower's mean error over the window (the steps it ran)"
    )
    compare_p95_error_m: float | None = None
    compare_divergences: int = Field(
        0, description="the compare follower's resets after divergence, since the server started"
    )
    run_compare_divergences: int = 0
    last_compare_divergence: Divergence | None = None

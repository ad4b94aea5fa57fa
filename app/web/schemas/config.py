"""The running config: its partial change (``PUT /api/config``) and the whole of it."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, StrictFloat, StrictStr

from app.sim.config import (
    DELAY_PRESETS,
    MAX_DELAY_MS,
    NATURAL_FREQ_RANGE_RAD_S,
    SIM_SPEED_RANGE,
    SPEED_RANGE,
    LiveCfg,
)
from app.web.schemas.base import _Strict
from drrl_core.channel import RECEIVERS
from drrl_core.loop import FOLLOWER_PREDICTORS
from drrl_core.operator import LEADER_MODES


class ConfigPatch(_Strict):
    """A partial config: any subset of these fields."""

    controller: StrictStr | None = Field(None, description="a registered controller name")
    state_delay_ms: tuple[StrictFloat, StrictFloat] | None = Field(
        None, description=f"[min, max] ms of a uniform state delay (0 to {MAX_DELAY_MS:g})"
    )
    delay: StrictStr | None = Field(
        None, description=f"any delay spec: {', '.join(DELAY_PRESETS)}, constant:D, "
        "uniform:LO:HI, normal:MEAN:STD, trace:PATH (ms)"
    )  # fmt: skip
    obs_delay_ms: StrictFloat | None = Field(None, ge=0, le=MAX_DELAY_MS)
    action_delay_ms: StrictFloat | None = Field(None, ge=0, le=MAX_DELAY_MS)
    loss: StrictFloat | None = Field(None, ge=0, lt=1, description="packet loss probability")
    receiver: Literal[RECEIVERS] | None = None
    leader_mode: Literal[LEADER_MODES] | None = None
    speed: StrictFloat | None = Field(None, ge=SPEED_RANGE[0], le=SPEED_RANGE[1])
    sim_speed: StrictFloat | None = Field(
        None, ge=SIM_SPEED_RANGE[0], le=SIM_SPEED_RANGE[1],
        description="slow motion: simulated s per wall s (1 = real time)",
    )  # fmt: skip
    follower_predictor: Literal[FOLLOWER_PREDICTORS] | None = Field(
        None, description="model: the agent rolls its model over the in-flight torques"
    )
    natural_freq_rad_s: StrictFloat | None = Field(
        None,
        ge=NATURAL_FREQ_RANGE_RAD_S[0],
        le=NATURAL_FREQ_RANGE_RAD_S[1],
        description="gains of the nominal law: Kp = w^2, Kd = 2w",
    )
    plant: StrictStr | None = Field(
        None, description="the simulated follower (the agent's model stays nominal): nominal, "
        "sim2real, payload:KG, mass:SCALE, friction:SCALE, damping:SCALE, torque-noise:NM, "
        "sensor-noise:RAD, torque-lag:MS, random:KIND:LO:HI, joined by +"
    )  # fmt: skip

    compare: StrictStr | None = Field(
        None, description="a second controller driving a second follower on the same packet "
        "stream (A/B); null turns it off"
    )  # fmt: skip

    def as_patch(self) -> dict:
        out = self.model_dump(exclude_none=True)
        if "compare" in self.model_fields_set:
            out["compare"] = self.compare  # null is a value here: compare off
        return out


class ConfigOut(BaseModel):
    """The whole running config."""

    controller: str
    delay: str
    delay_preset: Literal[(*DELAY_PRESETS, "custom")] = Field(
        description="the delay's preset name, or custom"
    )
    state_delay_ms: tuple[float, float] | None = Field(
        description="[min, max] ms for constant and uniform delays, else null"
    )
    obs_delay_ms: float
    action_delay_ms: float
    loss: float
    receiver: Literal[RECEIVERS]
    leader_mode: Literal[LEADER_MODES]
    speed: float
    sim_speed: float
    follower_predictor: Literal[FOLLOWER_PREDICTORS]
    natural_freq_rad_s: float
    plant: str = Field(description="the follower plant's spec")
    faults: list[str] = Field(description="network faults of the state channel (fixed)")
    compare: str | None = Field(None, description="the compare follower's controller (A/B)")
    paused: bool

    @classmethod
    def of(cls, cfg: LiveCfg, paused: bool) -> ConfigOut:
        return cls(**cfg.to_dict(), paused=paused)

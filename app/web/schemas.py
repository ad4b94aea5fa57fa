"""Pydantic models of the playground's REST and WebSocket API (shown in ``/docs``).

Field checks here catch malformed input (NaN, wrong types, out-of-range numbers, unknown
fields); :meth:`app.sim.config.LiveCfg.patched` then checks how the fields combine, so both
layers answer 422 with a message naming the problem. Names and ranges come from where they
are defined (the channel's receivers, the loop's predictors, the operator's leader modes).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, StrictStr

from app.sim.config import (
    DELAY_PRESETS,
    MAX_DELAY_MS,
    NATURAL_FREQ_RANGE_RAD_S,
    SIM_SPEED_RANGE,
    SPEED_RANGE,
    LiveCfg,
)
from app.sim.history import Snapshot
from drrl_core import panda
from drrl_core.channel import RECEIVERS
from drrl_core.loop import FOLLOWER_PREDICTORS
from drrl_core.operator import LEADER_MODES

Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    # NaN and infinity are refused here (pydantic accepts them for floats by default), a
    # misspelt field is an error rather than silently ignored, and the Strict* scalar types
    # refuse a number sent as a string ("0.3") or a bool sent as 1.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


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


class TargetIn(_Strict):
    position: tuple[StrictFloat, StrictFloat, StrictFloat] = Field(
        description="[x, y, z] in m, the leader's base frame"
    )


class FaultIn(_Strict):
    spec: StrictStr = Field(
        description="outage:T:D, burst:T:D:P (T s from now, D s) or spike:P:MS (until cleared)"
    )


class FaultOut(BaseModel):
    spec: str
    kind: str
    window_s: list[float] | None = Field(
        description="[start, end] on the playground's clock (t of /api/state); null for a spike"
    )


class PauseIn(_Strict):
    paused: StrictBool | None = Field(None, description="omit to toggle")


class StepIn(_Strict):
    n: StrictInt = Field(1, ge=1, le=2500, description="control steps to advance")


class RobotState(BaseModel):
    q: list[float] = Field(description="joint positions, rad")
    qd: list[float] = Field(description="joint velocities, rad/s")
    ee_m: Vec3 = Field(description="tool-centre-point position, m, in this robot's base frame")


class Divergence(BaseModel):
    t: float = Field(description="simulation time of the event, s")
    controller: str
    reason: str
    wall_time: float


class TorqueOut(BaseModel):
    nominal_nm: list[float] = Field(description="the nominal law's torque (within the limits)")
    residual_nm: list[float] = Field(description="the learned residual (zeros without one)")
    total_nm: list[float] = Field(description="the torque sent, clipped to the limits")
    residual_bound_nm: list[float] | None = Field(description="the residual's bound, if any")
    limit_nm: list[float] = Field(description="the Panda's torque limits")


class GainsOut(BaseModel):
    kp: list[float] = Field(description="per-joint stiffness of the law (1/s^2)")
    kd: list[float] = Field(description="per-joint damping of the law (1/s)")


class CompareOut(BaseModel):
    controller: str = Field(description="the compare follower's controller")
    follower: RobotState = Field(description="the compare follower (the follower's base frame)")
    error_m: float = Field(description="||leader TCP - compare follower TCP||, m")
    divergences: int = Field(
        0, description="its resets after divergence this run (the main follower is not reset)"
    )


class RecordingNow(BaseModel):
    id: str
    t_s: float = Field(description="recorded so far, s")
    steps: int


class ReplayOut(BaseModel):
    id: str
    t_s: float = Field(description="replayed so far, s from the recording's start")
    duration_s: float
    step: int
    steps: int
    done: bool = Field(description="at its end (it holds there until stopped or scrubbed)")
    paused: bool
    max_deviation_rad: float = Field(
        description="largest |replayed - recorded| follower joint angle so far (0: exact)"
    )
    desync: str = Field(description="why the replay left the recording, if it did")


class StateOut(BaseModel):
    t: float = Field(description="simulation time since the server started, s")
    step: int
    paused: bool
    controller: str
    delay: str
    leader: RobotState
    follower: RobotState
    error_m: float = Field(description="||leader TCP - follower TCP||, m")
    sample_age_ms: float = Field(description="age of the leader sample the agent holds, ms")
    sample_ee_m: Vec3 = Field(description="TCP of the held (delayed) sample, leader frame, m")
    estimate_ee_m: Vec3 | None = Field(description="TCP of the estimator's prediction, m")
    target_m: Vec3 = Field(description="the leader's target, leader frame, m")
    realtime_factor: float = Field(description="simulated s per wall s over the last ~2 s")
    divergences: int = Field(
        description="resets after a diverged or non-finite simulation, since the server started"
    )
    last_divergence: Divergence | None
    run_divergences: int = Field(
        description="the same since the loop was last built (a config change or a reset)"
    )
    torque: TorqueOut | None = Field(None, description="the last command's parts")
    gains: GainsOut | None = Field(None, description="per-joint gains, where a policy sets them")
    compare: CompareOut | None = Field(
        None, description="the compare follower on the same packet stream (A/B); null when off"
    )
    recording: RecordingNow | None = Field(None, description="the recording running, if any")
    replay: ReplayOut | None = Field(None, description="the replay running, if any")

    @classmethod
    def of(cls, s: Snapshot, cfg: LiveCfg) -> StateOut:
        r = s.record
        est = None if s.estimate_tcp_m is None else tuple(s.estimate_tcp_m.tolist())
        return cls(
            t=s.t_s,
            step=s.step,
            paused=s.paused,
            controller=cfg.controller,
            delay=cfg.loop.delay.text,
            leader=RobotState(
                q=r.leader_q.tolist(), qd=r.leader_qd.tolist(), ee_m=tuple(r.leader_x_m)
            ),
            follower=RobotState(
                q=r.follower_q.tolist(), qd=r.follower_qd.tolist(), ee_m=tuple(r.follower_x_m)
            ),
            error_m=r.error_m,
            sample_age_ms=s.sample_age_ms,
            sample_ee_m=tuple(s.sample_tcp_m.tolist()),
            estimate_ee_m=est,
            target_m=tuple(s.target_m.tolist()),
            realtime_factor=s.realtime_factor,
            divergences=s.divergences,
            last_divergence=s.last_divergence,
            run_divergences=s.run_divergences,
            torque=_torque(s.torque_nm),
            gains=None if s.gains is None else GainsOut(
                kp=np.asarray(s.gains["kp"]).tolist(), kd=np.asarray(s.gains["kd"]).tolist()
            ),
            compare=_compare(s.compare),
            recording=s.recording,
            replay=s.replay,
        )  # fmt: skip


def _compare(c: dict | None) -> CompareOut | None:
    if c is None:
        return None
    return CompareOut(
        controller=c["controller"],
        follower=RobotState(q=np.asarray(c["q"]).tolist(), qd=np.asarray(c["qd"]).tolist(),
                            ee_m=tuple(np.asarray(c["x_m"]).tolist())),
        error_m=c["error_m"],
        divergences=c.get("divergences", 0),
    )  # fmt: skip


def _torque(t: dict | None) -> TorqueOut | None:
    if t is None:
        return None
    bound = t.get("bound")
    return TorqueOut(
        nominal_nm=np.asarray(t["nominal"]).tolist(),
        residual_nm=np.asarray(t["residual"]).tolist(),
        total_nm=np.asarray(t["total"]).tolist(),
        residual_bound_nm=None if bound is None else np.asarray(bound).tolist(),
        limit_nm=panda.TORQUE_LIMIT_NM.tolist(),
    )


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


class RecordIn(_Strict):
    on: StrictBool = Field(description="true starts a recording (the loop restarts at rest: "
                           "a known start), false stops it")  # fmt: skip


class RecordingOut(BaseModel):
    id: str | None = Field(description="server-made (rec-0001, ...); null: none was running")
    created: float | None = None
    controller: str | None = None
    compare: str | None = None
    delay: str | None = None
    seed: int | None = None
    steps: int = 0
    duration_s: float = 0.0
    mean_error_m: float | None = Field(None, description="over every recorded step")
    events: int = 0
    recording: bool = Field(description="still recording")
    exact_for_eval: bool = Field(
        False, description="drrl eval on its CSV reruns it: no change, reset, fault or "
        "divergence after its start",
    )  # fmt: skip


class ReplayIn(_Strict):
    id: StrictStr | None = Field(description="a recording's id; null stops the replay")


class SeekIn(_Strict):
    t_s: StrictFloat | StrictInt = Field(ge=0, description="s from the recording's start")


class ViewPatch(_Strict):
    """What the 3D view draws beyond the robots; any subset."""

    sample_arm: StrictBool | None = Field(
        None, description="a translucent orange Panda at the agent's delayed sample"
    )
    estimate_arm: StrictBool | None = Field(
        None, description="a translucent green Panda at the estimator's prediction"
    )
    rollout: StrictBool | None = Field(
        None, description="the estimator's rollout: predicted tool positions, anchor to target"
    )
    compare_arm: StrictBool | None = Field(None, description="the compare follower's arm")

    def as_patch(self) -> dict:
        return self.model_dump(exclude_none=True)


class ViewOut(BaseModel):
    sample_arm: bool
    estimate_arm: bool
    rollout: bool
    compare_arm: bool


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


class LessonIn(_Strict):
    name: StrictStr = Field(description="a lesson of GET /api/lessons")
    variant: Literal["A", "B"] = Field("A", description="which of its two settings to show")


class LessonOut(BaseModel):
    name: str
    variant: str
    label: str
    caption: list[str]
    fault: FaultOut | None

"""The state of ``GET /api/state`` (and each message of ``/api/stream``)."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from app.sim.config import LiveCfg
from app.sim.history import Snapshot
from app.web.schemas.base import Vec3
from app.web.schemas.recordings import RecordingNow, ReplayOut
from drrl_core import panda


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

"""``TeleopLoop``: one control step of the data path (docs/design.md), for everybody.

reference --IK--> leader --(state delay)--> agent's estimator --> controller
follower --(observation delay)--> agent; torque --(action delay)--> follower physics

The benchmark, the training environments and the server all call this one object, so a
number in the table and a motion on screen are the same thing. A :class:`CompareFollower`
(the playground's A/B) is a second follower on the same packet stream; without one (every
other caller) the loop is what it always was.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import mujoco
import numpy as np

from drrl_core import panda
from drrl_core.channel import (
    RETUNABLE_FIELDS,
    ChannelCfg,
    DelayLine,
    DelaySpec,
    Received,
    StateChannel,
    delay_steps,
    parse_delay,
)
from drrl_core.controllers.base import AgentObservation, Controller
from drrl_core.leader import LeaderSource
from drrl_core.plants import PlantEffects, PlantParams, PlantSpec, follower_spec, parse_plant
from drrl_core.timing import CONTROL_PERIOD_S, PHYSICS_DT_S

FOLLOWER_PREDICTORS = ("model", "none")
DIVERGE_JOINT_MARGIN_RAD = 0.1
DIVERGE_MEAN_ERROR_M = 1.0


@dataclass(frozen=True)
class LoopCfg:
    """The simulated teleoperation setting (docs/benchmark.md, "The experiment")."""

    period_s: float = CONTROL_PERIOD_S
    """Control period: 4 ms (250 Hz)."""
    physics_dt_s: float = PHYSICS_DT_S
    """Follower physics step; the authors' code used 1 ms (docs/benchmark.md: at most 2 ms)."""
    delay: DelaySpec | str = "paper-var"
    """Leader-to-agent state delay spec; a string is parsed once, here."""
    receiver: str = "resample"
    """``resample`` or ``newest``."""
    loss: float = 0.0
    """Packet loss probability of the state channel."""
    obs_delay_ms: float = 50.0
    """Follower-to-agent observation delay (constant)."""
    action_delay_ms: float = 50.0
    """Agent-to-follower action delay (constant)."""
    follower_predictor: str = "model"
    """``model`` (roll the nominal model over the in-flight torques) or ``none``."""
    natural_freq_rad_s: float = 30.0
    """Gains of the nominal law: Kp = w^2, Kd = 2w."""
    faults: tuple[str, ...] = ()
    """Network faults of the state channel (:mod:`drrl_core.faults`)."""
    plant: PlantSpec | str = "nominal"
    """The simulated follower (:mod:`drrl_core.plants`); the agent's model stays nominal."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "delay", parse_delay(self.delay))
        object.__setattr__(self, "plant", parse_plant(self.plant))
        if not (0 < self.period_s <= 0.1):
            raise ValueError(f"period_s must be in (0, 0.1] s, got {self.period_s}")
        ratio = self.period_s / self.physics_dt_s
        if self.physics_dt_s > 0.002 or abs(ratio - round(ratio)) > 1e-9:
            msg = "physics_dt_s must be at most 2 ms and divide the control period"
            raise ValueError(f"{msg}: {self.physics_dt_s}")
        for k in ("obs_delay_ms", "action_delay_ms"):
            v = getattr(self, k)
            if not (math.isfinite(v) and 0 <= v <= 1000):
                raise ValueError(f"{k} must be in [0, 1000] ms, got {v}")
        if not (math.isfinite(self.natural_freq_rad_s) and self.natural_freq_rad_s > 0):
            raise ValueError(f"natural_freq_rad_s must be > 0, got {self.natural_freq_rad_s}")
        if (fp := self.follower_predictor) not in FOLLOWER_PREDICTORS:
            raise ValueError(f"follower_predictor must be one of {FOLLOWER_PREDICTORS}: {fp!r}")
        self.channel_cfg()  # validates the delay spec, the loss and the faults

    def retunable_to(self, new: LoopCfg) -> bool:
        """Whether a loop running this config takes ``new`` in place (it differs from this
        one in the channel's :data:`~drrl_core.channel.RETUNABLE_FIELDS` at most); any other
        field needs a new loop."""
        return replace(new, **{f: getattr(self, f) for f in RETUNABLE_FIELDS}) == self

    def channel_cfg(self) -> ChannelCfg:
        return ChannelCfg(
            self.delay, self.receiver, self.loss, self.period_s, faults=tuple(self.faults)
        )

    @property
    def obs_delay_steps(self) -> int:
        return int(delay_steps(self.obs_delay_ms, self.period_s))

    @property
    def action_delay_steps(self) -> int:
        return int(delay_steps(self.action_delay_ms, self.period_s))

    @property
    def substeps(self) -> int:
        return int(round(self.period_s / self.physics_dt_s))

    def to_dict(self) -> dict:
        """JSON-ready: the delay as its spec text, the faults as a list."""
        out = asdict(self)
        out["delay"] = self.delay.text
        out["faults"] = list(self.faults)
        out["plant"] = self.plant.text
        return out


@dataclass
class StepRecord:
    """What happened in one control step (leader and follower at the step's start)."""

    step: int
    t_s: float
    leader_q: np.ndarray
    leader_qd: np.ndarray
    leader_x_m: np.ndarray
    follower_q: np.ndarray
    follower_qd: np.ndarray
    follower_x_m: np.ndarray
    error_m: float
    tau_cmd_nm: np.ndarray
    sample: Received
    diverged: bool


class TeleopLoop:
    """Leader, channels, agent and follower physics, stepped together."""

    def __init__(self, cfg: LoopCfg, controller: Controller, leader: LeaderSource):
        self.cfg = cfg
        self.controller = controller
        self.leader = leader
        self.plant_params: PlantParams | None = None
        self._build_plant(cfg.plant.draw(np.random.default_rng(0)))
        self.channel = StateChannel(cfg.channel_cfg(), dim=panda.NUM_JOINTS)
        self.timing_s: dict[str, float] = {}
        self.compare: CompareFollower | None = None
        """A second follower on this loop's packet stream (A/B), or None."""
        self.compare_record: CompareRecord | None = None
        self.reset(seed=0)

    def retune(self, cfg: LoopCfg) -> None:
        """New network conditions while running (:meth:`StateChannel.retune`): the follower,
        the agent and the leader go on as they are. ``ValueError`` for a config that needs
        a new loop (:meth:`LoopCfg.retunable_to`)."""
        if not self.cfg.retunable_to(cfg):
            raise ValueError(f"only {RETUNABLE_FIELDS} change in a running loop")
        self.channel.retune(cfg.channel_cfg())
        self.cfg = cfg

    def _build_plant(self, params: PlantParams) -> None:
        """The follower's MuJoCo model for ``params`` (rebuilt only when its structure
        changes: a randomised plant draws new masses or friction at a reset)."""
        if self.plant_params is None or params.structural != self.plant_params.structural:
            self.model = follower_spec(params, self.cfg.physics_dt_s).compile()
            self.data = mujoco.MjData(self.model)
            self._site = self.model.site(panda.TCP_SITE).id
        self.plant_params = params

    def reset(self, seed: int) -> None:
        """Both robots at rest in the leader's start configuration, every buffer pre-filled;
        a randomised plant draws this episode's follower from ``seed``."""
        if self.cfg.plant.randomised:
            self._build_plant(self.cfg.plant.draw(np.random.default_rng([seed, 0x914])))
        self.plant_params = replace(self.plant_params, run_seed=seed)  # (the ripple's phases)
        self.leader.reset()
        self.leader.advance(0)
        q0 = np.array(self.leader.state(0)[0], dtype=float)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        tau0 = np.asarray(self.controller.reset(q0), dtype=float)
        self.plant = PlantEffects(self.plant_params, self.cfg.physics_dt_s, seed, len(q0))
        self.plant.reset(tau0)
        self.channel.reset(q0, seed)
        self._obs = DelayLine(self.cfg.obs_delay_steps, np.concatenate([q0, np.zeros_like(q0)]))
        self._act = DelayLine(self.cfg.action_delay_steps, tau0)
        self.step_index = 0
        self._pending = None
        self.error_sum_m = 0.0
        self.diverged = False
        self.diverged_reason = ""
        self._seed = seed
        if self.compare is not None:
            self.compare.reset(self, 0)

    def follower_tcp_m(self) -> np.ndarray:
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self._site].copy()

    def step(self) -> StepRecord:
        """One control step: :meth:`observe`, the controller's ``act``, :meth:`apply`."""
        obs = self.observe()
        t0 = time.perf_counter()
        tau = self.controller.act(obs)
        self._t_agent = time.perf_counter() - t0
        rec = self.apply(tau)
        if self.compare is not None:
            t1 = time.perf_counter()
            self.compare_record = self.compare.step(obs, rec.leader_x_m)
            self.timing_s["compare"] = time.perf_counter() - t1
        return rec

    def attach_compare(self, controller: Controller | None) -> None:
        """Drive a second follower by ``controller`` from the next step on (None: none), at
        rest on the leader's configuration of that step; the main follower is untouched."""
        self.compare = None if controller is None else CompareFollower(self, controller)
        self.compare_record = None

    def observe(self) -> AgentObservation:
        """The first half of a step: the leader moves, its state enters the channel, and the
        agent's observation is assembled (a training environment acts between the halves)."""
        k = self.step_index
        clock = time.perf_counter
        t0 = clock()
        self.leader.advance(k)
        lq, lqd, _ = self.leader.state(k)
        lx = self.leader.tcp_m(k)
        t1 = clock()
        sample = self.channel.step(lq, lqd)
        t2 = clock()
        fq, fqd = self.data.qpos.copy(), self.data.qvel.copy()
        fx = self.follower_tcp_m()
        delayed = self._obs.push(np.concatenate([self.plant.sense(fq), fqd]))
        n = panda.NUM_JOINTS
        obs = AgentObservation(k, sample, delayed[:n], delayed[n:], truth=self.leader,
                               plant=self.plant_params)  # fmt: skip
        self._pending = (obs, lq, lqd, lx, fq, fqd, fx)
        self._t_observe = (t1 - t0, t2 - t1, clock() - t2)
        self._t_agent = 0.0
        return obs

    def apply(self, tau: np.ndarray) -> StepRecord:
        """The second half: the command enters the action delay line and the follower's
        physics advances one control period."""
        if self._pending is None:
            raise RuntimeError("TeleopLoop.apply() needs a preceding observe()")
        obs, lq, lqd, lx, fq, fqd, fx = self._pending
        self._pending = None
        k = self.step_index
        t3 = time.perf_counter()
        arriving = self.plant.command(self._act.push(tau))
        self.plant.carry(self.model, k * self.cfg.period_s)
        _advance(self.model, self.data, self.plant, arriving, self.cfg.substeps)
        t4 = time.perf_counter()
        t_leader, t_channel, t_obs = self._t_observe
        agent_t = self.controller.info.timing_s
        self.timing_s = {
            "leader": t_leader,
            "channel": t_channel,
            "estimator": agent_t.get("estimator", 0.0),
            "controller": agent_t.get("controller", 0.0),
            "physics": t4 - t3,
            "total": t_channel + t_obs + self._t_agent + (t4 - t3),
        }
        err = float(np.linalg.norm(lx - fx))
        self.error_sum_m += err
        self._check(fq, fqd, err)
        self.step_index = k + 1
        return StepRecord(
            k, k * self.cfg.period_s, lq, lqd, lx, fq, fqd, fx, err, tau, obs.sample, self.diverged
        )

    def _check(self, q: np.ndarray, qd: np.ndarray, err: float) -> None:
        if self.diverged:
            return
        why = divergence_reason(self.data, q, qd, err, self.error_sum_m / (self.step_index + 1))
        if why:
            self.diverged, self.diverged_reason = True, why


def _advance(model: mujoco.MjModel, data: mujoco.MjData, plant: PlantEffects,
             arriving: np.ndarray, substeps: int) -> None:  # fmt: skip
    """One control period of the follower's physics under the arriving command."""
    for _ in range(substeps):
        data.ctrl[:] = plant.actuate(arriving)
        plant.apply_state_torques(data)
        mujoco.mj_step(model, data)


def divergence_reason(
    data: mujoco.MjData, q: np.ndarray, qd: np.ndarray, err: float, mean_err: float
) -> str:
    """Why a follower counts as diverged ("" when it does not): the loop's rules."""
    lo, hi = panda.JOINT_RANGE_RAD[:, 0], panda.JOINT_RANGE_RAD[:, 1]
    warn = data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and math.isfinite(err)) or warn:
        return "non-finite state"
    if np.any(q < lo - DIVERGE_JOINT_MARGIN_RAD) or np.any(q > hi + DIVERGE_JOINT_MARGIN_RAD):
        return "left its joint limits by more than 0.1 rad"
    if mean_err > DIVERGE_MEAN_ERROR_M:
        return "mean error above 1 m"
    return ""


@dataclass
class CompareRecord:
    """One step of the compare follower (at the step's start, as :class:`StepRecord`)."""

    follower_q: np.ndarray
    follower_qd: np.ndarray
    follower_x_m: np.ndarray
    error_m: float
    tau_cmd_nm: np.ndarray
    diverged: bool
    reason: str = ""


class _ShiftedTruth:
    """The true leader on the compare follower's clock (it may start after step 0)."""

    def __init__(self, truth, offset: int):
        self.truth, self.offset = truth, offset

    def state(self, step: int):
        return self.truth.state(step + self.offset)


class CompareFollower:
    """A second follower for A/B comparisons: its own controller, plant state (the same
    plant, drawn from the same seed), observation and action delay lines and physics, fed the
    loop's leader and the very samples the loop's agent receives (one channel realisation).

    It may start at any loop step (``start_step``): its controller then sees a clock that
    starts at 0 there (steps and send steps shifted), since every estimator assumes it was
    reset at step 0. A divergence of this follower is reported in its record; the caller
    resets it alone (:meth:`reset`), the main follower never notices.
    """

    def __init__(self, loop: TeleopLoop, controller: Controller):
        self.controller = controller
        self.name = getattr(controller, "name", "")
        self.reset(loop, loop.step_index)

    def reset(self, loop: TeleopLoop, start_step: int) -> None:
        """At rest on the leader's configuration at ``start_step`` (the next step to run)."""
        cfg = loop.cfg
        self.cfg = cfg
        if getattr(self, "model", None) is not loop.model:
            self.model = loop.model  # shared read-only; the state is this follower's own
            self.data = mujoco.MjData(self.model)
            self._site = self.model.site(panda.TCP_SITE).id
        q0 = np.array(loop.leader.state(start_step)[0], dtype=float)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        tau0 = np.asarray(self.controller.reset(q0), dtype=float)
        self.plant = PlantEffects(loop.plant_params, cfg.physics_dt_s, loop._seed, len(q0))
        self.plant.reset(tau0)
        self._obs = DelayLine(cfg.obs_delay_steps, np.concatenate([q0, np.zeros_like(q0)]))
        self._act = DelayLine(cfg.action_delay_steps, tau0)
        self.start_step = start_step
        self.steps = 0
        self.error_sum_m = 0.0
        self.diverged = False
        self.diverged_reason = ""

    def step(self, obs: AgentObservation, leader_x_m: np.ndarray) -> CompareRecord:
        """One control step on the loop's observation ``obs`` (its leader sample and truth)."""
        fq, fqd = self.data.qpos.copy(), self.data.qvel.copy()
        mujoco.mj_kinematics(self.model, self.data)
        fx = self.data.site_xpos[self._site].copy()
        n = panda.NUM_JOINTS
        delayed = self._obs.push(np.concatenate([self.plant.sense(fq), fqd]))
        k0, s = self.start_step, obs.sample
        sample = s if k0 == 0 else Received(s.q, s.qd, s.sent_step - k0, s.age_steps, s.new)
        truth = obs.truth if (k0 == 0 or obs.truth is None) else _ShiftedTruth(obs.truth, k0)
        mine = AgentObservation(obs.step - k0, sample, delayed[:n], delayed[n:], truth=truth,
                                plant=obs.plant)  # fmt: skip
        err = float(np.linalg.norm(leader_x_m - fx))
        try:
            tau = np.asarray(self.controller.act(mine), dtype=float)
            arriving = self.plant.command(self._act.push(tau))
            # (the model is the loop's: its pickup's mass is already set for this step)
            _advance(self.model, self.data, self.plant, arriving, self.cfg.substeps)
        except Exception as e:  # its failure is its own: the main follower runs on
            tau = np.full(n, np.nan)
            self.diverged, self.diverged_reason = True, f"{type(e).__name__}: {e}"
        self.steps += 1
        self.error_sum_m += err
        if not self.diverged:
            why = divergence_reason(self.data, fq, fqd, err, self.error_sum_m / self.steps)
            self.diverged, self.diverged_reason = bool(why), why
        return CompareRecord(fq, fqd, fx, err, tau, self.diverged, self.diverged_reason)

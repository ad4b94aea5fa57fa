"""The playground's simulation: one :class:`TeleopLoop` stepped in real time on a thread.

No web code here: the FastAPI app (``app.server``) and the viser view (``app.viewer``) both
read and change one :class:`LiveRunner`, so a change made in one shows in the other.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace

import mujoco
import numpy as np

from drrl_core import panda, references
from drrl_core.channel import parse_delay
from drrl_core.controllers import controller_names, get_spec, make_controller, probe_controllers
from drrl_core.controllers.base import Controller
from drrl_core.dynamics import ArmDynamics
from drrl_core.evaluate import agent_context
from drrl_core.leader import LiveLeader
from drrl_core.loop import LoopCfg, TeleopLoop

# Hand-written controllers (no weights files) to start on when the configured one fails.
FALLBACK_CONTROLLERS = ("extrapolate", "hold", "pd")

LEADER_MODES = ("drag", "lissajous", "figure8", "circle")
DELAY_PRESETS = ("paper-low", "paper-high", "paper-var", "none")
RECEIVERS = ("resample", "newest")
MAX_DELAY_MS = 1000.0
SPEED_RANGE = (0.05, 3.0)
CATCH_UP_S = 0.5
"""Up to this far behind the wall clock, missed steps are made up at once (a busy machine
deschedules the thread for a few ms now and then); further behind, the schedule restarts
from now and the loss shows as a real-time factor below 1."""
RTF_WINDOW_MARKS = 5
"""The real-time factor spans the last 4 marks, 0.5 s apart: about 2 s of wall time."""
STATS_WINDOW_S = 10.0
"""Mean / P95 error and the charts cover the last 10 s of simulated time."""
TARGET_SPEED_LIMIT_M_S = 1.5
"""The leader's target moves toward a dragged or newly chosen point at most this fast (times
the speed factor above 1), so a jump of the gizmo never asks the IK for a step change."""
START_TARGET_M = (0.4, 0.2, 0.4)
"""Where the leader starts: the evaluation Lissajous at s = 0 (BENCHMARK.md)."""
EASE_IN_S = 1.0
"""An autopilot path's speed eases in over 1 s (smoothstep) after a start or a mode change,
so the leader never starts with a velocity step."""

# The workspace a target may be put in (leader base frame). A sphere around the shoulder,
# minus a column around the base and a floor/ceiling band: the tool-down IK reaches inside it
# within a few millimetres (checked in tests/test_live.py).
SHOULDER_M = np.array([0.0, 0.0, 0.333])
REACH_M = 0.70
MIN_RADIUS_M = 0.2
Z_RANGE_M = (0.05, 0.8)


class WorkspaceError(ValueError):
    """A target position outside the leader's workspace."""


def check_target(position_m) -> np.ndarray:
    """The target as an array, or :class:`WorkspaceError` naming the limit it breaks."""
    p = np.asarray(position_m, dtype=float)
    if p.shape != (3,):
        raise WorkspaceError(f"target position must be [x, y, z] in m, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise WorkspaceError(f"target position must be finite, got {p.tolist()}")
    if not (Z_RANGE_M[0] <= p[2] <= Z_RANGE_M[1]):
        raise WorkspaceError(
            f"target z = {p[2]:.3f} m is outside the workspace [{Z_RANGE_M[0]}, {Z_RANGE_M[1]}] m"
        )
    r = float(np.hypot(p[0], p[1]))
    if r < MIN_RADIUS_M:
        raise WorkspaceError(
            f"target is {r:.3f} m from the base axis; the workspace starts at {MIN_RADIUS_M} m"
        )
    d = float(np.linalg.norm(p - SHOULDER_M))
    if d > REACH_M:
        raise WorkspaceError(
            f"target is {d:.3f} m from the shoulder, beyond the workspace's reach of {REACH_M} m"
        )
    return p


def clamp_target(position_m) -> np.ndarray:
    """The nearest point of the workspace (used for the gizmo, which must never be refused)."""
    p = np.array(position_m, dtype=float)
    if not np.all(np.isfinite(p)):
        return np.array(START_TARGET_M)
    p[2] = min(max(p[2], Z_RANGE_M[0]), Z_RANGE_M[1])
    r = float(np.hypot(p[0], p[1]))
    if r < MIN_RADIUS_M:
        ux, uy = (p[0] / r, p[1] / r) if r > 1e-9 else (1.0, 0.0)
        p[0], p[1] = ux * MIN_RADIUS_M, uy * MIN_RADIUS_M
    d = p - SHOULDER_M
    n = float(np.linalg.norm(d))
    if n > REACH_M:
        p = SHOULDER_M + d * (REACH_M / n)
    return p


def delay_range_ms(spec: str) -> tuple[float, float] | None:
    """[min, max] of a constant or uniform delay spec; None for other kinds."""
    d = parse_delay(spec)
    if d.kind == "constant":
        return (d.params[0], d.params[0])
    if d.kind == "uniform":
        return (d.params[0], d.params[1])
    return None


@dataclass(frozen=True)
class LiveCfg:
    """What the user can change while the playground runs (GUI and ``PUT /api/config``)."""

    controller: str = "extrapolate"
    """A registered controller. Not ``pd``: without the follower-side predictor the follower
    diverges within seconds (BENCHMARK.md), and the playground would only show resets."""
    delay: str = "paper-var"
    """State delay spec (BENCHMARK.md), leader to agent."""
    obs_delay_ms: float = 50.0
    """Follower-to-agent observation delay."""
    action_delay_ms: float = 50.0
    """Agent-to-follower action delay."""
    loss: float = 0.0
    """Packet loss probability of the state channel."""
    receiver: str = "resample"
    """``resample`` (the paper's) or ``newest``."""
    leader_mode: str = "lissajous"
    """``drag`` (follow the gizmo / ``POST /api/target``) or an autopilot path."""
    speed: float = 1.0
    """Autopilot speed factor (1 = the path's own timing)."""

    def __post_init__(self) -> None:
        get_spec(self.controller)  # names the unknown controller and the registered ones
        if self.leader_mode not in LEADER_MODES:
            raise ValueError(f"leader_mode must be one of {LEADER_MODES}, got {self.leader_mode!r}")
        if not (math.isfinite(self.speed) and SPEED_RANGE[0] <= self.speed <= SPEED_RANGE[1]):
            raise ValueError(
                f"speed must be in [{SPEED_RANGE[0]}, {SPEED_RANGE[1]}], got {self.speed}"
            )
        d = parse_delay(self.delay)
        if d.max_ms > MAX_DELAY_MS:
            raise ValueError(f"state delay may reach {d.max_ms:g} ms; the playground allows up to "
                             f"{MAX_DELAY_MS:g} ms")  # fmt: skip
        self.loop_cfg()  # validates delays, loss and receiver

    def loop_cfg(self) -> LoopCfg:
        return LoopCfg(
            delay=self.delay,
            receiver=self.receiver,
            loss=self.loss,
            obs_delay_ms=self.obs_delay_ms,
            action_delay_ms=self.action_delay_ms,
        )

    @property
    def state_delay_ms(self) -> tuple[float, float] | None:
        return delay_range_ms(self.delay)

    @property
    def delay_preset(self) -> str:
        return self.delay if self.delay in DELAY_PRESETS else "custom"

    def patched(self, patch: dict) -> LiveCfg:
        """A new, fully validated config with ``patch`` applied (raises ``ValueError``).

        ``state_delay_ms`` = [min, max] is shorthand for ``delay = "uniform:min:max"``.
        """
        patch = dict(patch)
        known = {f.name for f in fields(self)} | {"state_delay_ms"}
        unknown = sorted(set(patch) - known)
        if unknown:
            raise ValueError(f"unknown config field(s): {', '.join(unknown)}")
        if "state_delay_ms" in patch:
            rng = patch.pop("state_delay_ms")
            if "delay" in patch:
                raise ValueError("give either delay or state_delay_ms, not both")
            lo, hi = (float(v) for v in rng)
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f"state_delay_ms must be finite, got {[lo, hi]}")
            if lo < 0:
                raise ValueError(f"state_delay_ms min must not be negative, got {lo:g}")
            if lo > hi:
                raise ValueError(f"state_delay_ms min ({lo:g}) must not exceed max ({hi:g})")
            patch["delay"] = "none" if hi == 0 else f"uniform:{lo:g}:{hi:g}"
        return replace(self, **patch)

    def as_dict(self) -> dict:
        out = asdict(self)
        out["state_delay_ms"] = self.state_delay_ms
        out["delay_preset"] = self.delay_preset
        return out

    def loop_fields(self) -> tuple:
        """The fields whose change needs a new loop (channel, delays, controller)."""
        return (self.controller, self.delay, self.obs_delay_ms, self.action_delay_ms,
                self.loss, self.receiver)  # fmt: skip


def _autopilot_paths() -> dict[str, Callable[[float], np.ndarray]]:
    # Reference.path takes the path parameter s directly: the generator integrates s itself so
    # that a speed change or a loop rebuild never makes the path jump.
    return {
        "lissajous": references.lissajous().path,
        "figure8": references.figure8(np.random.default_rng(0)).path,
        "circle": references.circle(0.15, 0.25).path,
    }


class TargetGenerator:
    """The leader's TCP target as a function of loop time (the ``target_fn`` of LiveLeader).

    Dragged point or autopilot path, approached at a bounded speed. Loop time going backwards
    (a loop reset or rebuild) restarts its clock and keeps the current position, so the leader
    restarts where it was.
    """

    def __init__(self, start_m=START_TARGET_M, mode: str = "lissajous", speed: float = 1.0):
        self.goal_m = np.array(start_m, dtype=float)
        self._mode = mode
        self.speed = speed
        self._pos = np.array(start_m, dtype=float)
        self._last_t = 0.0
        self._phase_s = 0.0
        self._ease_s = 0.0
        self._paths = _autopilot_paths()

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, mode: str) -> None:
        if mode != self._mode:
            self._ease_s = 0.0
        self._mode = mode

    @property
    def position_m(self) -> np.ndarray:
        return self._pos.copy()

    def __call__(self, t_s: float) -> np.ndarray:
        dt = float(t_s) - self._last_t
        self._last_t = float(t_s)
        if dt <= 0:
            self._ease_s = 0.0
            return self._pos.copy()
        if self._mode == "drag":
            goal = self.goal_m
        else:
            self._ease_s += dt
            u = min(1.0, self._ease_s / EASE_IN_S)
            self._phase_s += self.speed * dt * (3 * u**2 - 2 * u**3)
            goal = np.asarray(self._paths[self._mode](self._phase_s), dtype=float)
        step = goal - self._pos
        limit = TARGET_SPEED_LIMIT_M_S * max(1.0, self.speed) * dt
        n = float(np.linalg.norm(step))
        if n > limit:
            step *= limit / n
        self._pos = self._pos + step
        return self._pos.copy()


class TcpKinematics:
    """Forward kinematics of one Panda's TCP (for the agent's ghost markers)."""

    def __init__(self):
        self.model = panda.arm_model(panda.PandaCfg(visual_meshes=False), actuated=False)
        self.data = mujoco.MjData(self.model)
        self._site = self.model.site(panda.TCP_SITE).id
        self._lock = threading.Lock()

    def tcp_m(self, q: np.ndarray) -> np.ndarray:
        with self._lock:
            self.data.qpos[:] = q
            mujoco.mj_kinematics(self.model, self.data)
            return self.data.site_xpos[self._site].copy()


@dataclass
class Snapshot:
    """The latest step, copied out for readers (API, stream, viewer)."""

    t_s: float
    step: int
    paused: bool
    leader_q: np.ndarray
    leader_qd: np.ndarray
    leader_x_m: np.ndarray
    follower_q: np.ndarray
    follower_qd: np.ndarray
    follower_x_m: np.ndarray
    error_m: float
    sample_age_ms: float
    sample_q: np.ndarray
    estimate_q: np.ndarray | None
    target_m: np.ndarray
    realtime_factor: float
    divergences: int
    last_divergence: dict | None


class _History:
    """A ring of per-step (t, error, sample age, step cost) over the stats window."""

    def __init__(self, n: int):
        self.n = n
        self.t_s = np.zeros(n)
        self.error_m = np.zeros(n)
        self.age_ms = np.zeros(n)
        self.cost_ms = np.zeros(n)
        self.count = 0

    def clear(self) -> None:
        self.count = 0

    def push(self, t_s: float, error_m: float, age_ms: float, cost_ms: float) -> None:
        i = self.count % self.n
        self.t_s[i], self.error_m[i], self.age_ms[i], self.cost_ms[i] = (
            t_s,
            error_m,
            age_ms,
            cost_ms,
        )
        self.count += 1

    def ordered(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Oldest first."""
        m = min(self.count, self.n)
        idx = (np.arange(self.count - m, self.count)) % self.n
        return self.t_s[idx], self.error_m[idx], self.age_ms[idx], self.cost_ms[idx]


class LiveRunner:
    """Owns the loop, its config and the real-time thread.

    Every change is validated completely before the running loop is touched, then swapped in
    under ``_lock`` between two steps; a rejected change leaves everything as it was.
    """

    def __init__(self, cfg: LiveCfg | None = None, seed: int = 0):
        self.cfg = cfg or LiveCfg()
        self.seed = seed
        self._lock = threading.RLock()  # guards the loop between steps
        self._apply_lock = threading.Lock()  # serialises config changes
        self._dyn = ArmDynamics()  # the agent's model, shared by every rebuilt controller
        self.target = TargetGenerator(START_TARGET_M, self.cfg.leader_mode, self.cfg.speed)
        self.fk = TcpKinematics()
        self.period_s = self.cfg.loop_cfg().period_s
        self.history = _History(int(round(STATS_WINDOW_S / self.period_s)))
        self._listeners: list[Callable[[LiveCfg], None]] = []
        self.available: list[str] = []
        self.unavailable: dict[str, str] = {}
        self.startup_note = ""
        self.paused = False
        self.total_steps = 0
        self.divergences = 0
        self.last_divergence: dict | None = None
        self.realtime_factor = 0.0
        self._rtf_marks: deque[tuple[float, int]] = deque(maxlen=RTF_WINDOW_MARKS)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.refresh_controllers()
        if self.cfg.controller in self.unavailable:
            # A learned controller whose weights fail: start on one that works and say why.
            fallback = next(n for n in FALLBACK_CONTROLLERS if n in self.available)
            self.startup_note = (
                f"controller {self.cfg.controller!r} is unavailable "
                f"({self.unavailable[self.cfg.controller]}); started with {fallback!r}"
            )
            self.cfg = replace(self.cfg, controller=fallback)
        self._build(self.cfg, self._make_controller(self.cfg))

    def refresh_controllers(self) -> list[str]:
        """Build every registered controller once (cached by name): the ones that work are
        offered, the rest are listed with the reason (a missing or corrupt weights file)."""
        names = controller_names()
        known = set(self.available) | set(self.unavailable)
        new = [n for n in names if n not in known]
        if new:
            ok, failed = probe_controllers(new, agent_context(self.cfg.loop_cfg(), self._dyn))
            self.available = [n for n in names if n in set(self.available) | set(ok)]
            self.unavailable.update(failed)
        return self.available

    # -- building -------------------------------------------------------------------------

    def _make_controller(self, cfg: LiveCfg) -> Controller:
        """Raises ``ValueError`` when the factory fails (e.g. a learned controller whose
        weights are missing), so the caller refuses the change like any bad input."""
        try:
            return make_controller(cfg.controller, agent_context(cfg.loop_cfg(), self._dyn))
        except Exception as e:
            raise ValueError(
                f"controller {cfg.controller!r} could not be built: {type(e).__name__}: {e}"
            ) from e

    def _build(self, cfg: LiveCfg, controller: Controller) -> None:
        """A new loop, the follower at rest in the leader's current configuration. Oracles
        read the leader's future: the leader looks ahead by the action delay."""
        loop_cfg = cfg.loop_cfg()
        leader = LiveLeader(self.target, loop_cfg.period_s, loop_cfg.action_delay_steps)
        self.loop = TeleopLoop(loop_cfg, controller, leader)
        self._last = None
        self.history.clear()
        self._rtf_marks.clear()
        self._record_initial()

    def _record_initial(self) -> None:
        k = self.loop.step_index
        lq, lqd, _ = self.loop.leader.state(k)
        self._last_leader = (lq.copy(), lqd.copy(), self.loop.leader.tcp_m(k))

    # -- stepping -------------------------------------------------------------------------

    def _step_locked(self) -> None:
        try:
            rec = self.loop.step()
        except Exception as e:  # a failing controller or IK is handled like a divergence
            self._diverged(f"{type(e).__name__}: {e}")
            return
        self.total_steps += 1
        if rec.diverged or not math.isfinite(rec.error_m):
            self._diverged(self.loop.diverged_reason or "non-finite error")
            return
        info = self.loop.controller.info
        est = info.leader.q.copy() if info.leader is not None else None
        age_ms = rec.sample.age_steps * self.period_s * 1000.0
        timing = self.loop.timing_s
        cost_ms = (timing.get("total", 0.0) + timing.get("leader", 0.0)) * 1000.0
        self._last = (rec, rec.sample.q.copy(), est, age_ms)
        self.history.push(self.t_s, rec.error_m, age_ms, cost_ms)

    def _diverged(self, reason: str) -> None:
        """Reset the loop (not the config) and report the event."""
        self.divergences += 1
        self.last_divergence = {
            "t": self.t_s,
            "controller": self.cfg.controller,
            "reason": reason,
            "wall_time": time.time(),
        }
        self.loop.reset(self.seed)
        self._last = None
        self._record_initial()

    @property
    def t_s(self) -> float:
        """Simulated time since the playground started (loop rebuilds do not restart it)."""
        return self.total_steps * self.period_s

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps now (the GUI's and API's single step, and the tests)."""
        with self._lock:
            for _ in range(n):
                self._step_locked()

    def _run(self) -> None:
        """Step at 250 Hz against the wall clock. Late steps are caught up with at once; more
        than ``CATCH_UP_S`` behind, the schedule restarts from now (slower than real time,
        visible in ``realtime_factor``)."""
        next_t = time.perf_counter()
        while not self._stop.is_set():
            if self.paused:
                self._rtf_marks.clear()
                time.sleep(0.01)
                next_t = time.perf_counter()
                continue
            with self._lock:
                self._step_locked()
                self._update_rtf()
            next_t += self.period_s
            now = time.perf_counter()
            if next_t > now:
                time.sleep(next_t - now)
            elif now - next_t > CATCH_UP_S:
                next_t = now

    def _update_rtf(self) -> None:
        """Simulated over wall time across the last ~2 s (marks every 0.5 s)."""
        now = time.perf_counter()
        marks = self._rtf_marks
        if not marks or now - marks[-1][0] >= 0.5:
            marks.append((now, self.total_steps))
            t0, k0 = marks[0]
            if now > t0:
                self.realtime_factor = (self.total_steps - k0) * self.period_s / (now - t0)

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="drrl-sim", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- changes --------------------------------------------------------------------------

    def add_listener(self, fn: Callable[[LiveCfg], None]) -> None:
        """``fn(cfg)`` after every accepted config change (the viewer syncs its GUI)."""
        self._listeners.append(fn)

    def _notify(self, cfg: LiveCfg) -> None:
        for fn in list(self._listeners):
            try:
                fn(cfg)
            except Exception:  # a broken listener must not undo an accepted change
                pass

    def apply(self, patch: dict) -> LiveCfg:
        """Validate ``patch`` fully, then swap it in. Raises ``ValueError`` naming the problem
        with nothing changed."""
        with self._apply_lock:
            new = self.cfg.patched(patch)
            if new == self.cfg:
                return new
            rebuild = new.loop_fields() != self.cfg.loop_fields()
            controller = self._make_controller(new) if rebuild else None
            with self._lock:
                if controller is not None:
                    self._build(new, controller)
                self.target.mode = new.leader_mode
                self.target.speed = new.speed
                self.cfg = new
        self._notify(new)
        return new

    def set_target(self, position_m) -> np.ndarray:
        """Drag the leader's target (switches the leader to ``drag``). Raises
        :class:`WorkspaceError` outside the workspace."""
        p = check_target(position_m)
        with self._lock:
            self.target.goal_m = p
        if self.cfg.leader_mode != "drag":
            self.apply({"leader_mode": "drag"})
        return p

    def reset(self) -> None:
        """Restart the loop with the current config (the follower at rest on the leader)."""
        with self._apply_lock:
            controller = self._make_controller(self.cfg)
            with self._lock:
                self._build(self.cfg, controller)

    def set_paused(self, paused: bool) -> None:
        self.paused = bool(paused)
        self._notify(self.cfg)

    # -- reading --------------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        with self._lock:
            last = self._last
            if last is None:
                lq, lqd, lx = self._last_leader
                d = self.loop.data
                fq, fqd = d.qpos.copy(), d.qvel.copy()
                fx = self.loop.follower_tcp_m()
                err = float(np.linalg.norm(lx - fx))
                sample_q, est, age = lq, None, 0.0
            else:
                rec, sample_q, est, age = last
                lq, lqd, lx = rec.leader_q, rec.leader_qd, rec.leader_x_m
                fq, fqd, fx, err = rec.follower_q, rec.follower_qd, rec.follower_x_m, rec.error_m
            snap = Snapshot(
                t_s=self.t_s,
                step=self.total_steps,
                paused=self.paused,
                leader_q=np.array(lq),
                leader_qd=np.array(lqd),
                leader_x_m=np.array(lx),
                follower_q=np.array(fq),
                follower_qd=np.array(fqd),
                follower_x_m=np.array(fx),
                error_m=float(err),
                sample_age_ms=float(age),
                sample_q=np.array(sample_q),
                estimate_q=None if est is None else np.array(est),
                target_m=self.target.goal_m.copy()
                if self.cfg.leader_mode == "drag"
                else self.target.position_m,
                realtime_factor=0.0 if self.paused else float(self.realtime_factor),
                divergences=self.divergences,
                last_divergence=self.last_divergence,
            )
        return snap

    def chart_data(self, max_points: int = 500) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t s, error m, sample age ms) over the stats window, thinned to ``max_points``."""
        with self._lock:
            t, e, a, _ = self.history.ordered()
        stride = max(1, len(t) // max_points)
        return t[::stride].copy(), e[::stride].copy(), a[::stride].copy()

    def metrics(self) -> dict:
        """Mean / P95 / max error and sample age over the last 10 s, step cost, resets."""
        with self._lock:
            t, e, a, c = (x.copy() for x in self.history.ordered())
        have = len(e) > 0
        return {
            "window_s": float(t[-1] - t[0] + self.period_s) if have else 0.0,
            "samples": int(len(e)),
            "mean_error_m": float(np.mean(e)) if have else None,
            "p95_error_m": float(np.percentile(e, 95)) if have else None,
            "max_error_m": float(np.max(e)) if have else None,
            "mean_sample_age_ms": float(np.mean(a)) if have else None,
            "step_cost_median_ms": float(np.median(c)) if have else None,
            "step_cost_p99_ms": float(np.percentile(c, 99)) if have else None,
            "realtime_factor": 0.0 if self.paused else float(self.realtime_factor),
            "paused": self.paused,
            "steps": self.total_steps,
            "t": self.t_s,
            "divergences": self.divergences,
            "last_divergence": self.last_divergence,
        }

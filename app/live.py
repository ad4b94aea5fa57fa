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
from dataclasses import replace

import numpy as np

from app.daemon import DaemonLoop
from app.history import History, Snapshot, compare_view, rest_record
from app.live_cfg import LiveCfg
from drrl_core.controllers import AgentContext, controller_names, make_controller, probe_controllers
from drrl_core.controllers.base import Controller
from drrl_core.dynamics import ArmDynamics
from drrl_core.faults import parse_fault
from drrl_core.kinematics import TcpKinematics
from drrl_core.leader import LiveLeader
from drrl_core.loop import TeleopLoop
from drrl_core.operator import START_TARGET_M, TargetGenerator, check_target

FALLBACK_CONTROLLERS = ("extrapolate", "hold", "pd")
"""Hand-written controllers (no weights files) to start on when the configured one fails."""
CATCH_UP_S = 0.5
"""Up to this far behind the wall clock, missed steps are made up at once (a busy machine
deschedules the thread for a few ms now and then); further behind, the schedule restarts
from now and the loss shows as a real-time factor below 1."""
RTF_MARK_S = 0.5
RTF_WINDOW_MARKS = 5
"""The real-time factor spans the last 4 marks, 0.5 s apart: about 2 s of wall time."""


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
        self.period_s = self.cfg.loop.period_s
        self.history = History(self.period_s)
        self._listeners: list[Callable[[LiveCfg], None]] = []
        self.available: list[str] = []
        self.unavailable: dict[str, str] = {}
        self.startup_note = ""
        self.paused = False
        self.total_steps = 0
        self.divergences = 0  # since the server started (monotonic: monitors count on it)
        self.last_divergence: dict | None = None
        self.run_divergences = 0  # since the loop was last built (a change or a reset)
        self.divergences_by_controller: dict[str, int] = {}
        self.compare_divergences = 0  # the compare follower's, counted apart (A/B)
        self.run_compare_divergences = 0
        self.last_compare_divergence: dict | None = None
        self.realtime_factor = 0.0
        self._rtf_marks: deque[tuple[float, int]] = deque(maxlen=RTF_WINDOW_MARKS)
        self._thread = DaemonLoop(self._run, "drrl-sim")
        self.refresh_controllers()
        if self.cfg.controller in self.unavailable:
            # A learned controller whose weights fail: start on one that works and say why.
            fallback = next(n for n in FALLBACK_CONTROLLERS if n in self.available)
            self.startup_note = (
                f"controller {self.cfg.controller!r} is unavailable "
                f"({self.unavailable[self.cfg.controller]}); started with {fallback!r}"
            )
            self.cfg = replace(self.cfg, controller=fallback)
        if self.cfg.compare in self.unavailable:
            why = self.unavailable[self.cfg.compare]
            self.startup_note += f"; compare {self.cfg.compare!r} is unavailable ({why}): off"
            self.cfg = replace(self.cfg, compare=None)
        self._build(self.cfg, self._make_controller(self.cfg), self._make_compare(self.cfg))

    def refresh_controllers(self) -> list[str]:
        """Build every registered controller once (cached by name): the ones that work are
        offered, the rest are listed with the reason (a missing or corrupt weights file)."""
        names = controller_names()
        known = set(self.available) | set(self.unavailable)
        new = [n for n in names if n not in known]
        if new:
            ok, failed = probe_controllers(new, AgentContext.for_loop(self.cfg.loop, self._dyn))
            self.available = [n for n in names if n in set(self.available) | set(ok)]
            self.unavailable.update(failed)
        return self.available

    # -- building -------------------------------------------------------------------------

    def _make_controller(self, cfg: LiveCfg) -> Controller:
        """Raises ``ValueError`` when the factory fails (e.g. a learned controller whose
        weights are missing), so the caller refuses the change like any bad input."""
        try:
            return make_controller(cfg.controller, AgentContext.for_loop(cfg.loop, self._dyn))
        except Exception as e:
            raise ValueError(
                f"controller {cfg.controller!r} could not be built: {type(e).__name__}: {e}"
            ) from e

    def _make_compare(self, cfg: LiveCfg) -> Controller | None:
        """The compare follower's controller (None when off); ``ValueError`` as above."""
        if cfg.compare is None:
            return None
        try:
            return make_controller(cfg.compare, AgentContext.for_loop(cfg.loop, self._dyn))
        except Exception as e:
            raise ValueError(
                f"compare controller {cfg.compare!r} could not be built: {type(e).__name__}: {e}"
            ) from e

    def _build(self, cfg: LiveCfg, controller: Controller, compare: Controller | None) -> None:
        """A new loop, the follower (and the compare follower) at rest in the leader's
        current configuration. Oracles read the leader's future: the leader looks ahead by
        the action delay."""
        leader = LiveLeader(self.target, cfg.loop.period_s, cfg.loop.action_delay_steps)
        self.loop = TeleopLoop(cfg.loop, controller, leader)
        self.loop.attach_compare(compare)
        self.run_divergences = 0
        self.run_compare_divergences = 0
        self.injected_faults: list[dict] = []  # a new channel holds none
        self.history.clear()
        self._rtf_marks.clear()
        self._at_rest()

    def _at_rest(self) -> None:
        """The latest snapshot: the loop before its next step (after a build or reset)."""
        rec = rest_record(self.loop)
        self._latest = Snapshot.of_step(rec, None, self.fk, self.period_s, self.t_s,
                                        self.total_steps,
                                        compare=compare_view(self.loop))  # fmt: skip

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
        crec = self.loop.compare_record
        if crec is not None and (crec.diverged or not math.isfinite(crec.error_m)):
            self._compare_diverged(crec.reason or "non-finite error")
        info = self.loop.controller.info
        est = info.leader.q if info.leader is not None else None
        snap = Snapshot.of_step(rec, est, self.fk, self.period_s, self.t_s, self.total_steps,
                                info.torque_nm, info.gains, compare_view(self.loop))  # fmt: skip
        timing = self.loop.timing_s
        cost_ms = (timing.get("total", 0.0) + timing.get("leader", 0.0)) * 1000.0
        self._latest = snap
        self.history.push(snap, cost_ms)

    def _diverged(self, reason: str) -> None:
        """Reset the loop (not the config) and report the event."""
        self.divergences += 1
        self.run_divergences += 1
        name = self.cfg.controller
        self.divergences_by_controller[name] = self.divergences_by_controller.get(name, 0) + 1
        self.last_divergence = {
            "t": self.t_s,
            "controller": self.cfg.controller,
            "reason": reason,
            "wall_time": time.time(),
        }
        self.loop.reset(self.seed)
        self._at_rest()

    def _compare_diverged(self, reason: str) -> None:
        """Reset the compare follower alone (at rest on the leader) and count it apart: the
        main follower runs on untouched."""
        self.compare_divergences += 1
        self.run_compare_divergences += 1
        self.last_compare_divergence = {
            "t": self.t_s,
            "controller": self.cfg.compare or "",
            "reason": reason,
            "wall_time": time.time(),
        }
        self.loop.compare.reset(self.loop, self.loop.step_index)
        self.loop.compare_record = None

    @property
    def t_s(self) -> float:
        """Simulated time since the playground started (loop rebuilds do not restart it)."""
        return self.total_steps * self.period_s

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps now (the GUI's and API's single step, and the tests)."""
        with self._lock:
            for _ in range(n):
                self._step_locked()

    def _run(self, stop: threading.Event) -> None:
        """Step at the control rate against the wall clock. Late steps are caught up with at
        once; more than ``CATCH_UP_S`` behind, the schedule restarts from now (slower than
        real time, visible in ``realtime_factor``)."""
        next_t = time.perf_counter()
        while not stop.is_set():
            if self.paused:
                self._rtf_marks.clear()
                time.sleep(0.01)
                next_t = time.perf_counter()
                continue
            with self._lock:
                self._step_locked()
                self._update_rtf()
            next_t += self.period_s / self.cfg.sim_speed  # slow motion stretches the schedule
            now = time.perf_counter()
            if next_t > now:
                time.sleep(next_t - now)
            elif now - next_t > CATCH_UP_S:
                next_t = now

    def _update_rtf(self) -> None:
        """Simulated over wall time across the last ~2 s (marks every 0.5 s)."""
        now = time.perf_counter()
        marks = self._rtf_marks
        if not marks or now - marks[-1][0] >= RTF_MARK_S:
            marks.append((now, self.total_steps))
            t0, k0 = marks[0]
            if now > t0:
                self.realtime_factor = (self.total_steps - k0) * self.period_s / (now - t0)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._thread.stop()

    @property
    def running(self) -> bool:
        return self._thread.running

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
            rebuild = new.needs_new_loop(self.cfg)
            controller = self._make_controller(new) if rebuild else None
            compare_changed = new.compare != self.cfg.compare
            compare = self._make_compare(new) if rebuild or compare_changed else None
            with self._lock:
                if rebuild:
                    self._build(new, controller, compare)
                elif compare_changed:
                    # The compare follower starts at rest on the leader from the next step;
                    # the main one is not touched.
                    self.loop.attach_compare(compare)
                    self.run_compare_divergences = 0
                    self._latest = replace(self._latest, compare=compare_view(self.loop))
                self.target.mode = new.leader_mode
                self.target.speed = new.speed
                self.cfg = new
        self._notify(new)
        return new

    def set_target(self, position_m) -> np.ndarray:
        """Drag the leader's target (switches the leader to ``drag``). Raises
        :class:`~drrl_core.operator.WorkspaceError` outside the workspace."""
        p = check_target(position_m)
        if self.cfg.leader_mode != "drag":
            self.apply({"leader_mode": "drag"})  # holds the target where it is first
        with self._lock:
            self.target.goal_m = p
        return p

    def inject_fault(self, spec: str) -> dict:
        """A network fault now: ``outage:T:D`` and ``burst:T:D:P`` start T s from now, a
        ``spike:P:MS`` holds until cleared (the specs of ``drrl eval --fault``). It lasts
        until the loop is rebuilt (a config change or a reset). Raises ``ValueError``."""
        fault = parse_fault(spec)
        with self._lock:
            loop_now_s = self.loop.step_index * self.period_s
            if fault.kind != "spike":
                fault = replace(fault, start_s=loop_now_s + fault.start_s)
            self.loop.channel.faults.add(fault)
            offset = self.t_s - loop_now_s  # loop time -> the playground's clock
            window = fault.window_s
            shown = None if window is None else [w + offset for w in window]
            event = {"spec": spec, "kind": fault.kind, "window_s": shown}
            self.injected_faults.append(event)
        return event

    def clear_faults(self) -> None:
        """Drop every injected fault (a configured one stays)."""
        with self._lock:
            self.loop.channel.faults.clear_added()
            self.injected_faults.clear()

    def reset(self) -> None:
        """Restart the loop with the current config (the follower at rest on the leader)."""
        with self._apply_lock:
            controller = self._make_controller(self.cfg)
            compare = self._make_compare(self.cfg)
            with self._lock:
                self._build(self.cfg, controller, compare)

    def set_paused(self, paused: bool) -> None:
        self.paused = bool(paused)
        self._notify(self.cfg)

    # -- reading --------------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        with self._lock:
            drag = self.cfg.leader_mode == "drag"
            return self._latest.live(
                target_m=self.target.goal_m.copy() if drag else self.target.position_m,
                paused=self.paused,
                realtime_factor=0.0 if self.paused else float(self.realtime_factor),
                divergences=self.divergences,
                last_divergence=self.last_divergence,
                run_divergences=self.run_divergences,
                compare=None if self._latest.compare is None else {
                    **self._latest.compare, "divergences": self.run_compare_divergences},
            )  # fmt: skip

    def chart_data(self, max_points: int = 500):
        """(t s, error m, sample age ms, compare error m) over the stats window, thinned to
        ``max_points``."""
        with self._lock:
            return self.history.chart(max_points)

    def metrics(self) -> dict:
        """Mean / P95 / max error and sample age over the last 10 s, step cost, resets."""
        with self._lock:
            stats = self.history.stats()
            return {
                **stats,
                "realtime_factor": 0.0 if self.paused else float(self.realtime_factor),
                "sim_speed": self.cfg.sim_speed,
                "paused": self.paused,
                "steps": self.total_steps,
                "t": self.t_s,
                "divergences": self.divergences,
                "last_divergence": self.last_divergence,
                "run_divergences": self.run_divergences,
                "divergences_by_controller": dict(self.divergences_by_controller),
                "injected_faults": [dict(f) for f in self.injected_faults],
                "compare": self.cfg.compare,
                "compare_divergences": self.compare_divergences,
                "run_compare_divergences": self.run_compare_divergences,
                "last_compare_divergence": self.last_compare_divergence,
            }

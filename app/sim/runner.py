"""The playground's simulation: one :class:`TeleopLoop` stepped in real time on a thread.

No web code here: the FastAPI app (``app.web.server``) and the viser view (``app.view.viewer``) both
read and change one :class:`LiveRunner`, so a change made in one shows in the other.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from app.sim.config import WINDOW_PX_RANGE, LiveCfg
from app.sim.daemon import DaemonLoop
from app.sim.divergences import DivergenceLog
from app.sim.history import History, Snapshot, compare_view, rest_record
from app.sim.injection import FaultInjection
from app.sim.leader import PlaygroundLeader
from app.sim.readouts import Readouts
from app.sim.realtime import RTF_WINDOW_MARKS, RealTime
from app.sim.recorder import Recorder
from app.sim.recording_files import RecordingSettings
from app.sim.replaying import ReplayControl
from drrl_core.controllers import (
    AgentContext,
    controller_names,
    get_spec,
    make_controller,
    probe_controllers,
    weights,
)
from drrl_core.controllers.base import Controller
from drrl_core.dynamics import ArmDynamics
from drrl_core.kinematics import TcpKinematics
from drrl_core.loop import TeleopLoop
from drrl_core.operator import START_TARGET_M, TargetGenerator, check_target

FALLBACK_CONTROLLERS = ("extrapolate", "hold", "pd")
"""Hand-written controllers (no weights files) to start on when the configured one fails."""
VIEW_DEFAULTS = {"sample_arm": False, "estimate_arm": False, "rollout": False,
                 "compare_arm": True, "torques": False}  # fmt: skip
"""What the 3D view draws beyond the robots (GUI and ``PUT /api/view``): the belief arms at
the agent's sample and estimate, the estimator's rollout, the compare follower's arm, and the
Torques tab's bars and charts ("Show torques")."""


def _window_px(v) -> list[int] | None:
    """``window_px`` checked: None, or [width, height] in whole pixels in the range."""
    lo, hi = WINDOW_PX_RANGE
    ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(
        isinstance(x, int) and not isinstance(x, bool) and lo <= x <= hi for x in v)  # fmt: skip
    if v is not None and not ok:
        raise ValueError(f"window_px must be [width, height] in whole pixels, each in "
                         f"[{lo}, {hi}], got {v!r}")  # fmt: skip
    return None if v is None else [int(x) for x in v]


def weights_listing(ws: weights.WeightSet | None) -> dict:
    """The weight sets the playground was given (``GET /api/weights``): the shipped one and
    ``--weights``' (if any), which is in use, each weights file's origin and, for each
    learned controller, where each of its files comes from."""
    shipped = {"name": "shipped", "dir": str(weights.WEIGHTS_DIR), "what": "the package's "
               "weights (drrl_core/weights)", "replaces": []}  # fmt: skip
    sets = [shipped]
    files = {n: {"from": "shipped", "file": str(weights.WEIGHTS_DIR / n)}
             for n in weights.shipped_names()}  # fmt: skip
    if ws is not None:
        listing = ws.listing()
        sets.append({"name": ws.name, "dir": listing["dir"], "what": listing["what"],
                     "replaces": listing["replaces"]})  # fmt: skip
        files = listing["files"]
    controllers = {}
    for name in controller_names():
        used = get_spec(name).weights
        if used:
            controllers[name] = {f: files.get(f, {"from": "shipped"})["from"] for f in used}
    twins = weights.shipped_twins(ws)
    for twin in twins:
        controllers[twin] = dict.fromkeys(get_spec(weights.split_shipped(twin)[0]).weights,
                                          "shipped")  # fmt: skip
    return {"active": sets[-1]["name"], "sets": sets, "files": files,
            "controllers": controllers, "shipped_twins": twins}  # fmt: skip


class LiveRunner(RealTime, ReplayControl, FaultInjection, Readouts):
    """Owns the loop, its config and the real-time thread.

    Every change is validated completely before the running loop is touched, then swapped in
    under ``_lock`` between two steps; a rejected change leaves everything as it was. The
    real-time thread (:mod:`app.sim.realtime`), the recordings and the replay
    (:mod:`app.sim.replaying`), the injected faults (:mod:`app.sim.injection`) and the
    readings (:mod:`app.sim.readouts`) are mixins of their own modules, over the same state
    and locks.
    """

    def __init__(self, cfg: LiveCfg | None = None, seed: int = 0,
                 recordings: RecordingSettings | None = None,
                 weight_set: weights.WeightSet | None = None):  # fmt: skip
        self.cfg = cfg or LiveCfg()
        self.weight_set = weight_set
        """``drrl serve --weights DIR``: its files replace the shipped ones of the same name in
        every controller built here (None: the shipped weights)."""
        self.weights = weights_listing(weight_set)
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
        self.resets = DivergenceLog()  # the follower's
        self.compare_resets = DivergenceLog()  # the compare follower's, counted apart (A/B)
        self.realtime_factor = 0.0
        self._rtf_marks: deque[tuple[float, int]] = deque(maxlen=RTF_WINDOW_MARKS)
        self.recorder = Recorder(self.period_s, recordings, seed)
        self._notify_pending = False
        # ``window_px``: the browser window the page lays the view out for (it sends its
        # own; the charts' size follows); not a default a lesson resets.
        self.view = {**VIEW_DEFAULTS, "window_px": None}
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

    def stop(self) -> None:
        """Stop the real-time thread; the recordings' files asked for are written before it
        returns."""
        super().stop()
        self.recorder.flush()

    def refresh_controllers(self) -> list[str]:
        """Build every registered controller once (cached by name): the ones that work are
        offered, the rest are listed with the reason (a missing or corrupt weights file)."""
        names = controller_names()
        known = set(self.available) | set(self.unavailable)
        new = [n for n in names if n not in known]
        if new:
            with weights.use_set(self.weight_set):
                ok, failed = probe_controllers(new, AgentContext.for_loop(self.cfg.loop,
                                                                          self._dyn))  # fmt: skip
            built = [n for n in names if n in set(self.available) | set(ok)]
            self.available = built + self._shipped_twins(built)
            self.unavailable.update(failed)
        return self.available

    def _shipped_twins(self, names: list[str]) -> list[str]:
        """With ``--weights``: each learned controller that loads one of its files, again on
        the package's weights (``drrl@shipped``), for an A/B of the shipped policy and yours."""
        return weights.shipped_twins(self.weight_set, names)

    # -- building -------------------------------------------------------------------------

    def _make(self, name: str, cfg: LiveCfg, what: str = "controller") -> Controller:
        """Raises ``ValueError`` when the factory fails (e.g. a learned controller whose
        weights are missing), so the caller refuses the change like any bad input."""
        base, on_shipped = weights.split_shipped(name)
        try:
            with weights.shipped_only() if on_shipped else weights.use_set(self.weight_set):
                return make_controller(base, AgentContext.for_loop(cfg.loop, self._dyn))
        except Exception as e:
            raise ValueError(f"{what} {name!r} could not be built: {type(e).__name__}: {e}") from e

    def _make_controller(self, cfg: LiveCfg) -> Controller:
        return self._make(cfg.controller, cfg)

    def _make_compare(self, cfg: LiveCfg) -> Controller | None:
        """The compare follower's controller (None when off); ``ValueError`` as above."""
        return None if cfg.compare is None else self._make(cfg.compare, cfg, "compare controller")

    def _build(self, cfg: LiveCfg, controller: Controller, compare: Controller | None) -> None:
        """A new loop, the follower (and the compare follower) at rest in the leader's
        current configuration. Oracles read the leader's future: the leader looks ahead by
        the action delay."""
        leader = PlaygroundLeader(self._target_call, cfg.loop.period_s,
                                  cfg.loop.action_delay_steps)  # fmt: skip
        self.loop = TeleopLoop(cfg.loop, controller, leader)
        self.loop.attach_compare(compare)
        self.resets.run = 0
        self.compare_resets.run = 0
        self.injected_faults: list[dict] = []  # a new channel holds none
        self.history.clear()
        self._rtf_marks.clear()
        self._at_rest()

    def _change_loop(
        self,
        cfg: LiveCfg,
        rebuilt: bool,
        compare_changed: bool,
        controller: Controller | None,
        compare: Controller | None,
    ) -> None:
        """A config change's effect on the running loop (under ``_lock``), live or replayed:
        a new loop when ``rebuilt``; otherwise the network retuned in place (the run goes
        on) and, when the compare controller changed, its follower attached anew at rest on
        the leader from the next step, the main one untouched."""
        if rebuilt:
            self._build(cfg, controller, compare)
            return
        if cfg.loop != self.cfg.loop:
            self.loop.retune(cfg.loop)
        if compare_changed:
            self.loop.attach_compare(compare)
            self.compare_resets.run = 0

    def _target_call(self, t_s: float) -> np.ndarray:
        """The leader's target at loop time ``t_s`` (the generator's: drag, autopilot; the
        recorded one in a replay)."""
        return self.recorder.target(t_s, self.target)

    def _at_rest(self) -> None:
        """The latest snapshot: the loop before its next step (after a build or reset)."""
        rec = rest_record(self.loop)
        self._latest = Snapshot.of_step(rec, None, self.fk, self.period_s, self.t_s,
                                        self.total_steps,
                                        compare=compare_view(self.loop))  # fmt: skip

    # -- stepping -------------------------------------------------------------------------

    def _step_locked(self) -> None:
        rp = self.recorder.replay
        if rp is not None:
            if rp.done:
                return
            for event in rp.due_events():
                self._replay_event(event)
        try:
            rec = self.loop.step()
        except Exception as e:  # a failing controller or IK is handled like a divergence
            self._diverged(f"{type(e).__name__}: {e}")
            return
        self.total_steps += 1
        info = self.loop.controller.info
        est = info.leader.q if info.leader is not None else None
        compare = compare_view(self.loop)
        self.recorder.after_step(rec, est, compare, self.t_s)
        if rec.diverged or not math.isfinite(rec.error_m):
            self._diverged(self.loop.diverged_reason or "non-finite error")
            return
        crec = self.loop.compare_record
        if crec is not None and (crec.diverged or not math.isfinite(crec.error_m)):
            self._compare_diverged(crec.reason or "non-finite error")
            compare = compare_view(self.loop)
        snap = Snapshot.of_step(rec, est, self.fk, self.period_s, self.t_s, self.total_steps,
                                info.torque_nm, info.gains, compare)  # fmt: skip
        timing = self.loop.timing_s
        cost_ms = (timing.get("total", 0.0) + timing.get("leader", 0.0)) * 1000.0
        self._latest = snap
        channel = self.loop.channel
        self.history.push(snap, cost_ms, channel.last_packet, channel.faults.active(rec.step))

    def _diverged(self, reason: str) -> None:
        """Reset the loop (not the config) and report the event."""
        self.resets.count(self.t_s, self.cfg.controller, reason)
        self.recorder.event("divergence", reason=reason)
        self.loop.reset(self.seed)
        self._at_rest()

    def _compare_diverged(self, reason: str) -> None:
        """Reset the compare follower alone (at rest on the leader) and count it apart: the
        main follower runs on untouched."""
        self.compare_resets.count(self.t_s, self.cfg.compare or "", reason)
        self.recorder.event("compare_divergence", reason=reason)
        self.loop.compare.reset(self.loop, self.loop.step_index)
        self.loop.compare_record = None

    @property
    def divergences(self) -> int:
        """The follower's divergences since the server started."""
        return self.resets.total

    @property
    def t_s(self) -> float:
        """Simulated time since the playground started (loop rebuilds do not restart it)."""
        return self.total_steps * self.period_s

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps now (the GUI's and API's single step, and the tests)."""
        with self._lock:
            for _ in range(n):
                self._step_locked()
        self._flush_notify()

    # -- changes --------------------------------------------------------------------------

    def add_listener(self, fn: Callable[[LiveCfg], None]) -> None:
        """``fn(cfg)`` after every accepted config change (the viewer syncs its GUI)."""
        self._listeners.append(fn)

    def _flush_notify(self) -> None:
        """Tell the listeners of a config a replay switched to (outside the step's lock)."""
        if self._notify_pending:
            self._notify_pending = False
            self._notify(self.cfg)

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
            if self.recorder.replay is not None:
                if set(patch) - {"sim_speed"}:
                    raise ValueError(
                        "a replay is running: only sim_speed (slow motion) may change; stop "
                        'it first (POST /api/replay {"id": null})'
                    )
                with self._lock:
                    self.cfg = new
                    live = self.recorder.live_cfg
                    self.recorder.live_cfg = replace(live, sim_speed=new.sim_speed)
                self._notify(new)
                return new
            rebuild = new.needs_new_loop(self.cfg)
            controller = self._make_controller(new) if rebuild else None
            compare_changed = new.compare != self.cfg.compare
            compare = self._make_compare(new) if rebuild or compare_changed else None
            with self._lock:
                self._change_loop(new, rebuild, compare_changed, controller, compare)
                if not rebuild and compare_changed:
                    self._latest = replace(self._latest, compare=compare_view(self.loop))
                self.target.mode = new.leader_mode
                self.target.speed = new.speed
                self.cfg = new
                self.recorder.event("config", cfg=new, patch=dict(patch), rebuilt=rebuild,
                                    compare_changed=compare_changed)  # fmt: skip
        self._notify(new)
        return new

    def set_target(self, position_m) -> np.ndarray:
        """Drag the leader's target (switches the leader to ``drag``). Raises
        :class:`~drrl_core.operator.WorkspaceError` outside the workspace."""
        p = check_target(position_m)
        self._refuse_in_replay("the target")
        if self.cfg.leader_mode != "drag":
            self.apply({"leader_mode": "drag"})  # holds the target where it is first
        with self._lock:
            self.target.goal_m = p
            self.recorder.event("target", position_m=p.tolist())
        return p

    def reset(self) -> None:
        """Restart the loop with the current config (the follower at rest on the leader); in a
        replay, restart the replay."""
        with self._apply_lock:
            if self.recorder.replay is not None:
                with self._lock:
                    self._replay_restart()
                return
            controller = self._make_controller(self.cfg)
            compare = self._make_compare(self.cfg)
            with self._lock:
                self._build(self.cfg, controller, compare)
                self.recorder.event("reset")

    def set_view(self, patch: dict) -> dict:
        """Change what the view draws (:data:`VIEW_DEFAULTS`); ``ValueError`` names a bad
        field. The listeners hear it, as a config change."""
        unknown = sorted(set(patch) - set(self.view))
        if unknown:
            raise ValueError(f"unknown view field(s): {', '.join(unknown)}")
        for k, v in patch.items():
            if k == "window_px":
                patch = {**patch, k: _window_px(v)}
            elif not isinstance(v, bool):
                raise ValueError(f"{k} must be true or false, got {v!r}")
        self.view = {**self.view, **patch}
        self._notify(self.cfg)
        return dict(self.view)

    def set_paused(self, paused: bool) -> None:
        self.paused = bool(paused)
        self._notify(self.cfg)

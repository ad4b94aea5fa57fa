"""The playground's simulation: one :class:`TeleopLoop` stepped in real time on a thread.

No web code here: the FastAPI app (``app.web.server``) and the viser view (``app.view.viewer``) both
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

from app.sim import network
from app.sim.config import LiveCfg
from app.sim.daemon import DaemonLoop
from app.sim.divergences import DivergenceLog
from app.sim.history import History, Snapshot, compare_view, rest_record
from app.sim.recorder import Recorder
from app.sim.recording import Recording
from app.sim.recording_export import to_csv, to_json
from app.sim.replay import Replay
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
VIEW_DEFAULTS = {"sample_arm": False, "estimate_arm": False, "rollout": False,
                 "compare_arm": True}  # fmt: skip
"""What the 3D view draws beyond the robots (GUI and ``PUT /api/view``): the belief arms at
the agent's sample and estimate, the estimator's rollout, the compare follower's arm."""
RTF_MARK_S = 0.5
RTF_WINDOW_MARKS = 5
"""The real-time factor spans the last 4 marks, 0.5 s apart: about 2 s of wall time."""


class PlaygroundLeader(LiveLeader):
    """:class:`LiveLeader` with the derivatives of ``drrl eval``'s leader: velocity and
    acceleration as central differences over the solved joints (``ik.solve_path``'s), one
    step more of look-ahead solved for them. A recorded run exported as a ``csv:``
    reference then gives ``drrl eval`` the very leader the playground had, and the same mean
    error to the digit; the backward differences of LiveLeader lag the velocity by half a
    step (0.1 to 1.5 mm of mean error on a 4 s recording)."""

    def advance(self, step: int) -> None:
        super().advance(step + 1)

    def state(self, step: int):
        k = self._known(step)
        if k + 1 > self._solved:  # not after advance(); kept for a caller that looks further
            return super().state(step)
        n, dt = self.n, self.period_s
        q, qn = self._q[k % n], self._q[(k + 1) % n]
        qp = q if k == 0 else self._q[(k - 1) % n]  # at rest before step 0, as solve_path
        return q.copy(), (qn - qp) / (2 * dt), (qn - 2 * q + qp) / dt**2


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
        self.resets = DivergenceLog()  # the follower's
        self.compare_resets = DivergenceLog()  # the compare follower's, counted apart (A/B)
        self.realtime_factor = 0.0
        self._rtf_marks: deque[tuple[float, int]] = deque(maxlen=RTF_WINDOW_MARKS)
        self.recorder = Recorder(self.period_s)
        self._notify_pending = False
        self.view = dict(VIEW_DEFAULTS)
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

    def _make(self, name: str, cfg: LiveCfg, what: str = "controller") -> Controller:
        """Raises ``ValueError`` when the factory fails (e.g. a learned controller whose
        weights are missing), so the caller refuses the change like any bad input."""
        try:
            return make_controller(name, AgentContext.for_loop(cfg.loop, self._dyn))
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

    def _run(self, stop: threading.Event) -> None:
        """Step at the control rate against the wall clock. Late steps are caught up with at
        once; more than ``CATCH_UP_S`` behind, the schedule restarts from now (slower than
        real time, visible in ``realtime_factor``)."""
        next_t = time.perf_counter()
        while not stop.is_set():
            rp = self.recorder.replay
            if self.paused or (rp is not None and rp.done):
                self._rtf_marks.clear()
                time.sleep(0.01)
                next_t = time.perf_counter()
                continue
            with self._lock:
                self._step_locked()
                self._update_rtf()
            self._flush_notify()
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
                if rebuild:
                    self._build(new, controller, compare)
                elif compare_changed:
                    # The compare follower starts at rest on the leader from the next step;
                    # the main one is not touched.
                    self.loop.attach_compare(compare)
                    self.compare_resets.run = 0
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

    def _refuse_in_replay(self, what: str) -> None:
        if self.recorder.replay is not None:
            raise ValueError(f"a replay is running: {what} cannot change; stop it first "
                             '(POST /api/replay {"id": null})')  # fmt: skip

    def inject_fault(self, spec: str) -> dict:
        """A network fault now: ``outage:T:D`` and ``burst:T:D:P`` start T s from now, a
        ``spike:P:MS`` holds until cleared (the specs of ``drrl eval --fault``). It lasts
        until the loop is rebuilt (a config change or a reset). Raises ``ValueError``."""
        self._refuse_in_replay("faults")
        return self._inject(spec)

    def _inject(self, spec: str) -> dict:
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
            self.recorder.event("fault", spec=spec)
        return event

    def clear_faults(self) -> None:
        """Drop every injected fault (a configured one stays)."""
        self._refuse_in_replay("faults")
        self._clear_faults()

    def _clear_faults(self) -> None:
        with self._lock:
            self.loop.channel.faults.clear_added()
            self.injected_faults.clear()
            self.recorder.event("clear_faults")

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

    # -- recording and replay -------------------------------------------------------------

    def record(self, on: bool) -> dict:
        """Start (the loop rebuilt from the current config: a known start) or stop a
        recording; returns its summary. Starting while one runs returns that one."""
        with self._apply_lock:
            if not on:
                with self._lock:
                    if self.recorder.recording is None:
                        return {"id": None, "recording": False}
                    return self.recorder.stop("stopped")
            if self.recorder.recording is not None:
                return self.recorder.recording.summary()
            self._refuse_in_replay("recording")
            controller, compare = self._make_controller(self.cfg), self._make_compare(self.cfg)
            with self._lock:
                rec = self.recorder.start(self.cfg, self.seed, self.t_s)
                self._build(self.cfg, controller, compare)
                return rec.summary()

    def list_recordings(self) -> list[dict]:
        with self._lock:
            return self.recorder.summaries()

    def export_recording(self, rec_id: str, fmt: str = "json"):
        """The recording as CSV text or a JSON-ready dict (``RecordingNotFound``)."""
        if fmt not in ("csv", "json"):
            raise ValueError(f"format must be csv or json, got {fmt!r}")
        with self._lock:
            rec = self.recorder.frozen(rec_id)
        return to_csv(rec) if fmt == "csv" else to_json(rec)

    def upload_recording(self, data: dict) -> dict:
        """Store a recording's JSON export (a download, loaded again) under a new id, to
        replay it; returns its summary. Validated completely first (``ValueError`` names the
        field) and outside the step's lock: the running loop is never touched."""
        rec = Recording.from_json(data, "", self.period_s, self.seed)
        cfgs = [("config", rec.cfg)]
        cfgs += [(f"events[{i}].cfg", e["cfg"]) for i, e in enumerate(rec.events) if "cfg" in e]
        for where, cfg in cfgs:
            for what, name in (("controller", cfg.controller), ("compare", cfg.compare)):
                if name in self.unavailable:
                    raise ValueError(f"recording upload: {where}.{what} {name!r} is unavailable "
                                     f"here ({self.unavailable[name]})")  # fmt: skip
        with self._lock:
            return self.recorder.keep(rec)

    def replay(self, rec_id: str | None) -> dict | None:
        """Replay a recording from its start (its config, seed and targets), or with None
        stop the replay and return to the live config. The pause and the slow motion apply
        as in a live run; :meth:`seek` scrubs."""
        with self._apply_lock:
            if rec_id is None:
                if self.recorder.replay is None:
                    return None
                cfg = self.recorder.live_cfg
                controller, compare = self._make_controller(cfg), self._make_compare(cfg)
                with self._lock:
                    self.recorder.replay = None
                    self.cfg = cfg
                    self._build(cfg, controller, compare)
                self._notify(cfg)
                return None
            rec = self.recorder.store.get(rec_id)
            if self.recorder.recording is not None:
                raise ValueError("a recording is running: stop it first (POST /api/record "
                                 '{"on": false})')  # fmt: skip
            if rec.n == 0:
                raise ValueError(f"recording {rec_id!r} has no steps")
            with self._lock:
                if self.recorder.replay is None:
                    self.recorder.live_cfg = self.cfg
                self.recorder.replay = Replay(rec)
                self._replay_restart()
                status = self.recorder.replay.status(self.paused)
        self._notify(self.cfg)
        return status

    def _replay_restart(self) -> None:
        """The replay from its first step: the recording's config, rebuilt."""
        rp = self.recorder.replay
        rp.rewind()
        cfg = replace(rp.rec.cfg, sim_speed=self.cfg.sim_speed)
        self.cfg = cfg
        self._build(cfg, self._make_controller(cfg), self._make_compare(cfg))

    def _replay_event(self, e: dict) -> None:
        """Apply a recorded event at its step (under the lock)."""
        kind = e["kind"]
        if kind == "config":
            cfg = replace(e["cfg"], sim_speed=self.cfg.sim_speed)
            if e["rebuilt"]:
                self._build(cfg, self._make_controller(cfg), self._make_compare(cfg))
            elif e["compare_changed"]:
                self.loop.attach_compare(self._make_compare(cfg))
                self.compare_resets.run = 0
            self.cfg = cfg
            self._notify_pending = True
        elif kind == "reset":
            self._build(self.cfg, self._make_controller(self.cfg), self._make_compare(self.cfg))
        elif kind == "fault":
            self._inject(e["spec"])
        elif kind == "clear_faults":
            self._clear_faults()

    def seek(self, t_s: float) -> dict:
        """Scrub a replay to ``t_s`` (s from its start): forward by stepping at once, backward
        by replaying from the start (deterministic, so the same states)."""
        with self._apply_lock:
            rp = self.recorder.replay
            if rp is None:
                raise ValueError('no replay is running: POST /api/replay {"id": ID} first')
            if not (math.isfinite(t_s) and t_s >= 0):
                raise ValueError(f"t_s must be a finite time >= 0 s, got {t_s}")
            n = min(int(round(t_s / self.period_s)), rp.rec.n)
            with self._lock:
                if n < rp.i:
                    self._replay_restart()
                for _ in range(2 * rp.rec.n + 10):  # a step that raises does not advance
                    if rp.i >= n or rp.done:
                        break
                    self._step_locked()
                status = rp.status(self.paused)
        self._flush_notify()
        return status

    def set_view(self, patch: dict) -> dict:
        """Change what the view draws (:data:`VIEW_DEFAULTS`); ``ValueError`` names a bad
        field. The listeners hear it, as a config change."""
        unknown = sorted(set(patch) - set(VIEW_DEFAULTS))
        if unknown:
            raise ValueError(f"unknown view field(s): {', '.join(unknown)}")
        for k, v in patch.items():
            if not isinstance(v, bool):
                raise ValueError(f"{k} must be true or false, got {v!r}")
        self.view = {**self.view, **patch}
        self._notify(self.cfg)
        return dict(self.view)

    def belief(self) -> dict:
        """What the agent believes now: the joints of its sample and estimate and the
        estimator's rollout (:mod:`app.sim.belief`), computed here, on demand (the view's rate)."""
        from app.sim.belief import rollout_tcp

        with self._lock:
            snap = self._latest
            sample = snap.record.sample
            r = rollout_tcp(self.loop.controller, sample, self.period_s, self.fk)
        return {
            "sample_q": np.asarray(sample.q).tolist(),
            "estimate_q": None if snap.estimate_q is None else snap.estimate_q.tolist(),
            "rollout_ee_m": None if r is None else r["tcp_m"].tolist(),
            "rollout_kind": None if r is None else r["kind"],
            "anchor_step": None if r is None else r["anchor_step"],
            "target_step": None if r is None else r["target_step"],
        }

    def set_paused(self, paused: bool) -> None:
        self.paused = bool(paused)
        self._notify(self.cfg)

    # -- reading --------------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        with self._lock:
            drag = self.cfg.leader_mode == "drag"
            target = self.recorder.replayed_target()  # in a replay, not the generator's
            if target is None:
                target = self.target.goal_m.copy() if drag else self.target.position_m
            recording, replay = self.recorder.status(self.paused)
            return self._latest.live(
                target_m=target,
                recording=recording,
                replay=replay,
                paused=self.paused,
                realtime_factor=0.0 if self.paused else float(self.realtime_factor),
                divergences=self.resets.total,
                last_divergence=self.resets.last,
                run_divergences=self.resets.run,
                compare=None if self._latest.compare is None else {
                    **self._latest.compare, "divergences": self.compare_resets.run},
            )  # fmt: skip

    def chart_data(self, max_points: int = 500):
        """(t s, error m, sample age ms, compare error m, fault) over the stats window,
        thinned to ``max_points`` (:meth:`History.chart`)."""
        with self._lock:
            return self.history.chart(max_points)

    def network(self) -> dict:
        """The delay itself (:mod:`app.sim.network`): the held samples' ages over the stats
        window beside the configured delay, and the last 2 s of packets."""
        with self._lock:
            spec, period = self.cfg.loop.delay, self.period_s
            hist = network.age_histogram(self.history.ages_steps(), spec, period)
            packets = network.timeline(*self.history.packets(network.TIMELINE_S),
                                       now_s=self._latest.t_s, period_s=period)  # fmt: skip
            receiver, loss = self.cfg.loop.receiver, self.cfg.loop.loss
        return {"delay": spec.text, "configured": network.spec_text(spec), "receiver": receiver,
                "loss": loss, "window_s": network.TIMELINE_S, "histogram": hist,
                "packets": packets}  # fmt: skip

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
                "divergences": self.resets.total,
                "last_divergence": self.resets.last,
                "run_divergences": self.resets.run,
                "divergences_by_controller": dict(self.resets.by_controller),
                "injected_faults": [dict(f) for f in self.injected_faults],
                "compare": self.cfg.compare,
                "compare_divergences": self.compare_resets.total,
                "run_compare_divergences": self.compare_resets.run,
                "last_compare_divergence": self.compare_resets.last,
            }

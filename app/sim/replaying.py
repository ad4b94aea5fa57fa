"""Recording and replay on the runner: start and stop a recording, export and upload one,
play it back and scrub it.

A mixin of :class:`~app.sim.runner.LiveRunner`, not a helper object: these are the runner's
own methods (``Runner`` and ``SimClient``'s forwarders name them on it), and each rebuilds the
runner's loop under its two locks. What is recorded each step is :mod:`app.sim.recorder`'s;
the recordings themselves are :mod:`app.sim.recording`'s.
"""

from __future__ import annotations

import math
from dataclasses import replace

from app.sim.recording import Recording
from app.sim.recording_export import to_csv, to_json
from app.sim.replay import Replay


class ReplayControl:
    """The runner's recordings and its replay (see the module's docstring)."""

    def _refuse_in_replay(self, what: str) -> None:
        if self.recorder.replay is not None:
            raise ValueError(f"a replay is running: {what} cannot change; stop it first "
                             '(POST /api/replay {"id": null})')  # fmt: skip

    def record(self, on: bool) -> dict:
        """Start (the loop rebuilt from the current config: a known start) or stop a
        recording; returns its summary. Starting while one runs returns that one."""
        with self._apply_lock:
            if not on:
                with self._lock:
                    rec = self.recorder.recording
                    if rec is None:
                        return {"id": None, "recording": False}
                    self.recorder.stop("stopped")
                self.recorder.wait_saved(rec)  # its file, with a data folder (not in the lock)
                return rec.summary()
            if self.recorder.recording is not None:
                return self.recorder.recording.summary()
            self._refuse_in_replay("recording")
            controller, compare = self._make_controller(self.cfg), self._make_compare(self.cfg)
            with self._lock:
                rec = self.recorder.start(self.cfg, self.seed, self.t_s)
                self._build(self.cfg, controller, compare)
                return rec.summary()

    def finish_recordings(self) -> None:
        """At the process's end: the recording still running is stopped (``server
        stopped``) and saved, and every file asked for written."""
        with self._lock:
            if self.recorder.recording is not None:
                self.recorder.stop("server stopped")
        self.recorder.flush()

    def list_recordings(self) -> list[dict]:
        with self._lock:
            return self.recorder.summaries()

    def recording_storage(self) -> dict:
        """Where recordings are saved, the caps, what they dropped, the files refused."""
        with self._lock:
            return self.recorder.storage()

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
        rec = Recording.from_json(data, "", self.period_s, self.seed,
                                  self.recorder.settings.max_recording_s)  # fmt: skip
        cfgs = [("config", rec.cfg)]
        cfgs += [(f"events[{i}].cfg", e["cfg"]) for i, e in enumerate(rec.events) if "cfg" in e]
        for where, cfg in cfgs:
            for what, name in (("controller", cfg.controller), ("compare", cfg.compare)):
                if name in self.unavailable:
                    raise ValueError(f"recording upload: {where}.{what} {name!r} is unavailable "
                                     f"here ({self.unavailable[name]})")  # fmt: skip
        with self._lock:
            self.recorder.keep(rec)
        self.recorder.wait_saved(rec)
        return rec.summary()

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
            rebuilt, changed = e["rebuilt"], e["compare_changed"]
            controller = self._make_controller(cfg) if rebuilt else None
            compare = self._make_compare(cfg) if rebuilt or changed else None
            self._change_loop(cfg, rebuilt, changed, controller, compare)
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

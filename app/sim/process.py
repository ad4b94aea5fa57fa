"""The simulation in a process of its own, so that the API never waits on it.

In one process the simulation thread (250 Hz, with the 3D view) and the web server share
one interpreter lock: under load, ``GET /api/state`` waited hundreds of milliseconds for it.
Here the child process runs the :class:`~app.sim.runner.LiveRunner` and the viser view (bound to
loopback; the API's port proxies it), exactly as one process did before. The parent (the
FastAPI app) holds a :class:`SimClient`:

- the child publishes the latest state (snapshot, config, counters; statistics and chart
  at a lower rate) through a pipe at ``PUBLISH_HZ``; a reader thread in the parent keeps the
  newest, and every read of the API answers from it at once;
- changes (config, target, reset, pause, step) go to the child as commands over a second
  pipe, one at a time; the child applies them between two steps and answers with the result
  (or the error, re-raised here with its message) and a fresh state, so an answer never
  shows the state from before its own change.

The child ignores SIGINT (a Ctrl-C reaches the whole process group; the parent decides when
to stop), stops on SIGTERM or when the parent's end of the pipe closes, and frees the viser
port on the way out.
"""

from __future__ import annotations

import inspect
import itertools
import multiprocessing as mp
import signal
import threading
import time
from typing import Any

from app.sim.config import LiveCfg
from app.sim.protocol import COMMANDS, PUBLISHED, Runner
from app.sim.recording import RecordingNotFound
from app.sim.recording_files import RecordingSettings
from drrl_core.controllers.weights import WeightSet
from drrl_core.operator import WorkspaceError
from drrl_core.threads import limit_threads

PUBLISH_HZ = 100.0
"""State updates a second (the stream sends 30 Hz, the view draws in the child)."""
STATS_EVERY = 10
"""Publishes between two copies of the statistics and the chart (10 Hz)."""
COMMAND_TIMEOUT_S = 60.0
"""Longest wait for the child to answer a command (a config change rebuilds the loop)."""
_ERRORS = {"ValueError": ValueError, "WorkspaceError": WorkspaceError,
           "RecordingNotFound": RecordingNotFound}  # fmt: skip


class SimProcessError(RuntimeError):
    """The simulation process failed to start or is gone."""


_SEQ = itertools.count()
_SEQ_LOCK = threading.Lock()


def _state(runner, viewer, with_stats: bool) -> dict:
    """The published readings, numbered before they are read: the parent keeps the newest
    by number, so a publish read before a command's change and delivered after its answer
    (seen under load: the next read said the old controller) never undoes the answer."""
    with _SEQ_LOCK:
        seq = next(_SEQ)
    out = {"seq": seq, **{name: getattr(runner, name) for name in PUBLISHED}}
    # When ``total_steps`` was read, on the child's clock (CLOCK_MONOTONIC, shared by the
    # processes of one machine): a rate over two readings is then the loop's, not the pipe's.
    out["stamp_s"] = time.perf_counter()
    out["snapshot"] = runner.snapshot()
    out["view_clients"] = 0 if viewer is None else len(viewer.server.get_clients())
    out["view_frames"] = 0 if viewer is None else viewer.frames
    out["view_hz"] = 0.0 if viewer is None else viewer.pacer.hz
    out["view_lag_s"] = 0.0 if viewer is None else viewer.lag.lag_s
    if with_stats:
        out["metrics"] = runner.metrics()
        out["chart"] = runner.chart_data()
    return out


def _child(live_cfg: LiveCfg | None, viser_port: int | None, cmd, pub,
           recordings: RecordingSettings | None = None,
           weight_set: WeightSet | None = None) -> None:  # fmt: skip
    """The simulation process: runner, view, publisher, command loop."""
    import sys

    stop = threading.Event()
    # What the child prints (viser's banner, its "Server stopped") goes to standard error:
    # a command's standard output is its own (``drrl bench --serve``'s is its JSON alone).
    sys.stdout = sys.stderr
    # A GIL switch interval below the control period lets the simulation thread in on time
    # while the view's threads work (the default, 5 ms, is longer than a period).
    sys.setswitchinterval(0.001)
    # BLAS on one thread: its workers spin on the estimator's small products, and beside a
    # browser's busy GPU process they turned a 2 ms step into 15-50 ms (real time 0.16).
    limit_threads()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    from app.sim.runner import LiveRunner

    try:
        runner = LiveRunner(live_cfg, recordings=recordings, weight_set=weight_set)
        viewer = None
        if viser_port is not None:
            from app.view.viewer import Viewer

            viewer = Viewer(runner, port=viser_port)  # on 127.0.0.1 (app.web.proxy.VISER_HOST)
    except Exception as e:  # noqa: BLE001  (reported to the parent, which raises it)
        pub.send(("error", f"{type(e).__name__}: {e}"))
        return
    pub_lock = threading.Lock()

    def send(msg) -> bool:
        try:
            with pub_lock:
                pub.send(msg)
            return True
        except (BrokenPipeError, EOFError, OSError):
            stop.set()  # the parent is gone
            return False

    def publish() -> None:
        n = 0
        while not stop.is_set():
            if not send(("state", _state(runner, viewer, n % STATS_EVERY == 0))):
                return
            n += 1
            stop.wait(1.0 / PUBLISH_HZ)

    try:
        runner.start()
        if viewer is not None:
            viewer.start()
        hello = {"viser_port": None if viewer is None else viewer.port,
                 "period_s": runner.period_s, "weights": runner.weights,
                 "available": list(runner.available), "unavailable": dict(runner.unavailable),
                 "startup_note": runner.startup_note,
                 **_state(runner, viewer, True)}  # fmt: skip
        send(("hello", hello))
        threading.Thread(target=publish, name="drrl-publish", daemon=True).start()
        while not stop.is_set():
            try:
                if not cmd.poll(0.05):
                    continue
                name, args = cmd.recv()
            except (EOFError, OSError):
                break  # the parent is gone
            if name == "stop":
                break
            try:
                if name not in COMMANDS:
                    raise ValueError(f"not a command of the runner: {name!r}")
                value = getattr(runner, name)(*args)
                reply = ("ok", value, _state(runner, viewer, True))
            except Exception as e:  # noqa: BLE001  (the parent re-raises it)
                reply = ("err", [c.__name__ for c in type(e).__mro__], str(e))
            extra = {"available": list(runner.available), "unavailable": dict(runner.unavailable)}
            try:
                cmd.send((*reply, extra))
            except (BrokenPipeError, OSError):
                break
    finally:
        stop.set()
        runner.stop()
        runner.finish_recordings()  # the one running saved too, with a data folder
        if viewer is not None:
            viewer.stop()


class SimClient:
    """The parent's side: the :class:`~app.sim.protocol.Runner` that
    :func:`app.web.server.create_app` needs, answered from the latest published state
    (:data:`~app.sim.protocol.PUBLISHED`) or by a command to the child
    (:data:`~app.sim.protocol.COMMANDS`), plus the process's own counters."""

    def __init__(self, live_cfg: LiveCfg | None = None, viser_port: int | None = 8080,
                 start_timeout_s: float = 90.0,
                 recordings: RecordingSettings | None = None,
                 weight_set: WeightSet | None = None):  # fmt: skip
        # spawn: a fresh interpreter, so no lock held by a thread of this one is copied.
        ctx = mp.get_context("spawn")
        self._cmd, cmd_child = ctx.Pipe()
        pub_parent, pub_child = ctx.Pipe(duplex=False)
        self._pub = pub_parent
        self._proc = ctx.Process(target=_child, args=(live_cfg, viser_port, cmd_child, pub_child,
                                                           recordings, weight_set),
                                 name="drrl-sim", daemon=True)  # fmt: skip
        self._proc.start()
        cmd_child.close()
        pub_child.close()
        self._lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._closed = False
        if not self._pub.poll(start_timeout_s):
            self.stop()
            raise SimProcessError(f"the simulation did not start within {start_timeout_s:g} s")
        kind, payload = self._recv_state()
        if kind != "hello":
            self.stop()
            raise SimProcessError(f"the simulation could not start: {payload}")
        self.viser_port = payload.pop("viser_port")
        self.period_s = payload.pop("period_s")
        self.weights = payload.pop("weights")
        self.startup_note = payload.pop("startup_note")
        self.available = payload.pop("available")
        self.unavailable = payload.pop("unavailable")
        self._state: dict[str, Any] = payload
        self._reader = threading.Thread(target=self._read, name="drrl-sim-reader", daemon=True)
        self._reader.start()

    def _recv_state(self):
        try:
            return self._pub.recv()
        except (EOFError, OSError):
            return ("gone", "the simulation process exited")

    def _read(self) -> None:
        while not self._closed:
            kind, payload = self._recv_state()
            if kind == "gone":
                return
            if kind == "state":
                self._merge(payload)

    def _merge(self, state: dict) -> None:
        """Take a published state (or a command's) unless a newer one is held already."""
        with self._state_lock:
            if state["seq"] > self._state["seq"]:
                self._state = {**self._state, **state}  # one swap: readers never see half

    # -- reads: the latest published state (and the commands, added below) ---------------

    @property
    def running(self) -> bool:
        return self._proc.is_alive() and self._state["running"]

    @property
    def view_clients(self) -> int:
        """Browsers connected to the 3D view (viser, in the child)."""
        return self._state["view_clients"]

    @property
    def view_frames(self) -> int:
        """Frames the view has drawn."""
        return self._state["view_frames"]

    @property
    def view_hz(self) -> float:
        """The view's frame rate now (:mod:`app.view.pacer`)."""
        return self._state["view_hz"]

    @property
    def view_lag_s(self) -> float:
        """How far behind the server the slowest browser's view runs (:mod:`app.view.lag`)."""
        return self._state["view_lag_s"]

    @property
    def steps_stamp(self) -> tuple[int, float]:
        """``(total_steps, time.perf_counter() in the child when it was read)``, from one
        publish: a state delivered late keeps the time it was true at."""
        state = self._state  # one dict: both from the same publish
        return state["total_steps"], state["stamp_s"]

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def snapshot(self):
        return self._state["snapshot"]

    def metrics(self) -> dict:
        return self._state["metrics"]

    def chart_data(self, max_points: int = 500):
        chart = self._state["chart"]
        stride = max(1, -(-len(chart[0]) // max_points))  # ceil: at most max_points
        return tuple(c[::stride] for c in chart)

    def _call(self, name: str, *args):
        with self._lock:
            if self._closed or not self._proc.is_alive():
                raise SimProcessError("the simulation process is not running")
            self._cmd.send((name, args))
            if not self._cmd.poll(COMMAND_TIMEOUT_S):
                raise SimProcessError(f"the simulation did not answer {name!r} in time")
            try:
                reply = self._cmd.recv()
            except (EOFError, OSError):
                raise SimProcessError("the simulation process exited") from None
        status, *rest, extra = reply
        self.available, self.unavailable = extra["available"], extra["unavailable"]
        if status == "err":
            kinds, msg = rest  # the error's class and its bases, most specific first
            raise next((_ERRORS[k] for k in kinds if k in _ERRORS), RuntimeError)(msg)
        value, state = rest
        self._merge(state)
        return value

    def start(self) -> None:
        """The child steps from its start; nothing to do (the runner's interface)."""

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop the child and wait for it (its viser port is free afterwards)."""
        if self._closed:
            return
        self._closed = True
        try:
            with self._lock:
                self._cmd.send(("stop", ()))
        except (BrokenPipeError, OSError):
            pass
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._cmd.close()
        self._pub.close()
        reader = getattr(self, "_reader", None)  # absent when the start itself failed
        if reader is not None:
            reader.join(2.0)


def _reading(name: str) -> property:
    return property(lambda self: self._state[name], doc=f"The child's latest ``{name}``.")


def _command(name: str):
    def forward(self, *args):
        return self._call(name, *args)

    proto = getattr(Runner, name)
    forward.__name__, forward.__qualname__ = name, f"SimClient.{name}"
    forward.__signature__ = inspect.signature(proto)
    forward.__doc__ = f"Runs :meth:`~app.sim.runner.LiveRunner.{name}` in the child."
    return forward


for _name in PUBLISHED:
    if _name not in vars(SimClient):  # ``running`` also asks whether the child lives
        setattr(SimClient, _name, _reading(_name))
for _name in COMMANDS:
    setattr(SimClient, _name, _command(_name))

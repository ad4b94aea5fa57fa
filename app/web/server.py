"""The playground's web server: a FastAPI app over the simulation (a :class:`SimClient` of the
simulation process, or a :class:`~app.sim.runner.LiveRunner` in this process for tests).

``create_app`` includes one router per feature (``app.web.routes``), turns a refused change
(``ValueError``) into one 422 and an unknown recording into a 404, serves the benchmark
results read-only, and reaches the 3D view (viser, on loopback only) through its own port
under ``/viser/`` (``app.web.proxy``, behind the token when there is one). :class:`Playground`
runs it beside the simulation process (``drrl serve``).
"""

from __future__ import annotations

import contextlib
import ipaddress
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import uvicorn
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from app.sim.config import LiveCfg
from app.sim.process import SimClient
from app.sim.protocol import Runner
from app.sim.recording import RecordingNotFound
from app.sim.recording_files import RecordingSettings
from app.web.api_docs import add_offline_docs
from app.web.deps import ApiCfg
from app.web.proxy import VISER_HOST, add_view_proxy
from app.web.routes import faults, info, lessons, recordings, run, state, view
from app.web.routes.state import StateJson
from drrl_core.controllers.weights import WeightSet

REPO_ROOT = Path(__file__).resolve().parents[2]
STATIC_DIR = REPO_ROOT / "static"
RESULTS_DIR = REPO_ROOT / "results"


@dataclass(frozen=True)
class ServeCfg:
    """Where ``drrl serve`` listens."""

    host: str = "127.0.0.1"
    """Bind address of the API (loopback by default: nothing is exposed). viser always binds
    127.0.0.1; the page reaches it through the API's port, under ``/viser/``."""
    port: int = 8000
    """FastAPI port."""
    viser_port: int = 8080
    """viser port on 127.0.0.1 (the 3D view; proxied at ``/viser/`` of the API's port)."""
    results_dir: Path = RESULTS_DIR
    """Benchmark results served read-only under ``/results/``."""
    token: str | None = None
    """Required on every mutating API call and by the 3D view (``/login?token=T`` once)
    when given; must be given to bind beyond loopback (``drrl serve --host 0.0.0.0 --token
    T``)."""
    weights: WeightSet | None = None
    """``drrl serve --weights DIR``: the learned parts loaded from DIR instead of the shipped
    ones (:func:`drrl_core.controllers.weights.weight_set`)."""
    recordings: RecordingSettings = RecordingSettings()
    """How many recordings are kept, how long each may be, and the data folder they are saved
    in (none here: in memory only; ``drrl serve`` gives its ``--data-dir``, by default
    :func:`app.sim.recording_files.default_data_dir`)."""

    def __post_init__(self) -> None:
        if not is_loopback(self.host) and not self.token:
            raise ValueError(
                f"binding to {self.host} exposes the playground beyond this machine: give "
                "--token TOKEN (every mutating API call must then send it)"
            )
        if self.token is not None and len(self.token) < 8:
            raise ValueError("--token must be at least 8 characters")
        for k in ("port", "viser_port"):
            v = getattr(self, k)
            if not (0 <= v <= 65535):
                raise ValueError(f"{k} must be in [0, 65535], got {v}")
        if self.port == self.viser_port and self.port != 0:
            raise ValueError(f"--port and --viser-port must differ, both are {self.port}")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name other than localhost: treat as exposed


def create_app(
    runner: Runner,
    viser_port: int | None = None,
    results_dir: Path = RESULTS_DIR,
    static_dir: Path = STATIC_DIR,
    trace_root: Path | None = None,
    token: str | None = None,
) -> FastAPI:
    """The API over ``runner``. The runner's thread is started and stopped by the caller.
    ``trace_root`` (default: the working directory) holds the delay traces the API may use.
    With ``viser_port``, the 3D view on ``127.0.0.1:viser_port`` is proxied at ``/viser/``."""
    app = FastAPI(
        title="drrl playground",
        description="Leader and follower Panda under stochastic delays (DR-RL), live. "
        "Every change here shows in the 3D view and the other way round.",
        version="0.1.0",
        docs_url=None,  # served from the installed Swagger UI (app.web.api_docs), not a CDN
        redoc_url=None,
    )
    add_offline_docs(app)
    app.state.runner = runner
    app.state.cfg = ApiCfg(viser_port=viser_port, results_dir=results_dir,
                           static_dir=static_dir, token=token,
                           trace_root=Path.cwd() if trace_root is None else trace_root)  # fmt: skip
    app.state.state_json = StateJson(runner)
    app.state.shutdown = threading.Event()
    app.state.exiting = lambda: False  # Playground points this at uvicorn's should_exit
    app.add_exception_handler(RequestValidationError, _invalid)
    app.add_exception_handler(ValueError, _unprocessable)
    app.add_exception_handler(RecordingNotFound, _not_found)
    for feature in (state, faults, lessons, run, recordings, view, info):
        app.include_router(feature.router)
    if viser_port is not None:
        add_view_proxy(app, viser_port, token,
                       lambda: app.state.shutdown.is_set() or app.state.exiting())  # fmt: skip
    if results_dir.is_dir():
        # StaticFiles serves only files inside the folder (it refuses ../ and symlinks out).
        app.mount("/results", StaticFiles(directory=results_dir), name="results")
    return app


async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
    """One readable message naming each bad field; the offending input is not echoed (it
    may hold NaN, which JSON cannot carry)."""
    errors = [
        {"loc": [str(p) for p in e.get("loc", ()) if p != "body"],
         "msg": e.get("msg", "").removeprefix("Value error, ")}
        for e in exc.errors()
    ]  # fmt: skip
    text = "; ".join(f"{'.'.join(e['loc'])}: {e['msg']}" if e["loc"] else e["msg"] for e in errors)
    return JSONResponse(status_code=422, content={"detail": text, "errors": errors})


async def _unprocessable(_request: Request, exc: ValueError) -> JSONResponse:
    """A change the runner refused (a bad config, target, fault, recording...): 422 with its
    message; the running simulation is as it was."""
    return JSONResponse(status_code=422, content={"detail": str(exc)})


async def _not_found(_request: Request, exc: RecordingNotFound) -> JSONResponse:
    return JSONResponse(status_code=404, content={"detail": str(exc)})


class _Server(uvicorn.Server):
    """uvicorn's server, minus re-raising SIGINT/SIGTERM after its graceful shutdown: the
    playground still has the simulation thread and viser to stop, and a stop by signal is a
    normal exit (status 0)."""

    @contextlib.contextmanager
    def capture_signals(self):
        if threading.current_thread() is not threading.main_thread():
            yield  # signals reach only the main thread; stop() ends a threaded server
            return
        sigs = (signal.SIGINT, signal.SIGTERM)
        original = {sig: signal.signal(sig, self.handle_exit) for sig in sigs}
        try:
            yield
        finally:
            for sig, handler in original.items():
                signal.signal(sig, handler)


class Playground:
    """FastAPI here, the simulation and viser in a child process (``drrl serve``)."""

    def __init__(self, cfg: ServeCfg, live_cfg: LiveCfg | None = None):
        self.cfg = cfg
        # The simulation and the 3D view run in a process of their own (app/sim/process.py):
        # the API answers from the state it publishes and never waits on its interpreter.
        self.runner = SimClient(live_cfg, viser_port=cfg.viser_port,
                                recordings=cfg.recordings,
                                weight_set=cfg.weights)  # fmt: skip
        self.viser_port = self.runner.viser_port
        if cfg.viser_port and self.viser_port != cfg.viser_port:
            # viser moves to the next free port on its own; the page asks /api/health.
            print(f"viser port {cfg.viser_port} was taken, using {self.viser_port}",
                  file=sys.stderr)  # fmt: skip
        self.app = create_app(self.runner, viser_port=self.viser_port,
                              results_dir=cfg.results_dir, token=cfg.token)  # fmt: skip
        for name, why in self.runner.unavailable.items():
            print(f"controller {name!r} unavailable: {why}", file=sys.stderr)
        if self.runner.startup_note:
            print(self.runner.startup_note, file=sys.stderr)
        self.server = _Server(
            uvicorn.Config(
                self.app,
                host=cfg.host,
                port=cfg.port,
                log_level="warning",
                timeout_graceful_shutdown=2,
                ws_per_message_deflate=False,  # as viser: its proxied frames are compressed
            )
        )
        self.app.state.exiting = lambda: self.server.should_exit
        self._thread: threading.Thread | None = None
        self._closed = False

    @property
    def url(self) -> str:
        return f"http://{self.cfg.host}:{self.cfg.port}/"

    def run(self) -> int:
        """Serve until SIGINT/SIGTERM (uvicorn's handlers), then free both ports."""
        try:
            print(
                f"drrl playground: {self.url}  (3D view at /viser/, from viser on "
                f"{VISER_HOST}:{self.viser_port}; API docs at /docs); Ctrl-C stops",
                file=sys.stderr,
            )
            if self.cfg.token:
                print(f"the 3D view needs the token: open {self.url}login once", file=sys.stderr)
            self.server.run()
            return 0 if self.server.started else 1
        finally:
            self.close()

    def start_in_thread(self, timeout_s: float = 20.0) -> None:
        """Serve from a background thread (benchmarks, tests); :meth:`stop` ends it."""
        self._thread = threading.Thread(target=self.server.run, name="drrl-http", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.close()
                raise RuntimeError(f"the API server did not start on {self.url}")
            time.sleep(0.02)

    def stop(self) -> None:
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.app.state.shutdown.set()
        self.runner.stop()  # the simulation process and its viser port


def serve(cfg: ServeCfg, live_cfg: LiveCfg | None = None) -> int:
    """``drrl serve``: returns the exit status."""
    return Playground(cfg, live_cfg).run()

"""The playground's web server: a FastAPI app over the simulation (a :class:`SimClient` of the
simulation process, or a :class:`LiveRunner` in this process for tests), beside viser.

``create_app`` builds the REST + WebSocket API, serves ``static/index.html`` and the
benchmark results read-only, and reaches the 3D view (viser, on loopback only) through its
own port under ``/viser/`` (``app.web.proxy``, behind the token when there is one); ``serve``
runs it all in one process (``drrl serve``).
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import uvicorn
from fastapi import (
    Body,
    Depends,
    FastAPI,
    Header,
    HTTPException,
    Request,
    WebSocket,
    WebSocketDisconnect,
)
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles

from app.sim import lessons
from app.sim.config import LiveCfg
from app.sim.process import SimClient
from app.sim.recording import RecordingNotFound
from app.sim.runner import LiveRunner
from app.web.api_docs import add_offline_docs
from app.web.proxy import VISER_HOST, add_view_proxy
from app.web.schemas import (
    BeliefOut,
    ConfigOut,
    ConfigPatch,
    ControllerOut,
    FaultIn,
    FaultOut,
    HealthOut,
    LessonIn,
    LessonOut,
    MetricsOut,
    NetworkOut,
    PauseIn,
    RecordIn,
    RecordingOut,
    ReplayIn,
    ReplayOut,
    ResultsDir,
    SeekIn,
    StateOut,
    StepIn,
    TargetIn,
    ViewOut,
    ViewPatch,
)

REPO_ROOT = Path(__file__).resolve().parents[2]
STATIC_DIR = REPO_ROOT / "static"
RESULTS_DIR = REPO_ROOT / "results"
STREAM_HZ = 30.0
RESULT_SUFFIXES = (".md", ".json", ".png", ".csv")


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


def _unprocessable(e: Exception) -> HTTPException:
    return HTTPException(status_code=422, detail=str(e))


def _check_trace_path(delay: str | None, trace_root: Path) -> None:
    """A ``trace:PATH`` from the web may only name a file inside ``trace_root``: the trace
    reader's error messages quote the file, and no other file of the host is the web's."""
    if delay is None or not delay.strip().startswith("trace:"):
        return
    path = Path(delay.strip()[len("trace:") :])
    full = (trace_root / path).resolve()
    if not full.is_relative_to(trace_root.resolve()):
        raise ValueError(f"trace files must lie inside {trace_root} (the server's folder)")


def _check_upload_traces(body, trace_root: Path) -> None:
    """The delay specs an uploaded recording names (its config's and its changes') pass
    :func:`_check_trace_path`, as in ``PUT /api/config``."""
    if not isinstance(body, dict):
        return  # refused by the runner, naming what it is
    events = body.get("events")
    cfgs = [("config", body.get("config"))]
    if isinstance(events, list):
        cfgs += [(f"events[{i}].cfg", e.get("cfg")) for i, e in enumerate(events)
                 if isinstance(e, dict)]  # fmt: skip
    for where, c in cfgs:
        if isinstance(c, dict) and isinstance(c.get("delay"), str):
            try:
                _check_trace_path(c["delay"], trace_root)
            except ValueError as e:
                raise ValueError(f"recording upload: {where}.delay: {e}") from None


def _list_results(results_dir: Path) -> list[ResultsDir]:
    if not results_dir.is_dir():
        return []
    out = []
    for d in sorted(p for p in results_dir.iterdir() if p.is_dir() and not p.is_symlink()):
        files = sorted(
            f"{d.name}/{f.name}"
            for f in d.iterdir()
            if f.is_file() and not f.is_symlink() and f.suffix in RESULT_SUFFIXES
        )
        if files:
            mtime = max((results_dir / f).stat().st_mtime for f in files)
            out.append(ResultsDir(name=d.name, modified=mtime, files=files))
    return sorted(out, key=lambda r: -r.modified)


def create_app(
    runner: LiveRunner | SimClient,
    viser_port: int | None = None,
    results_dir: Path = RESULTS_DIR,
    static_dir: Path = STATIC_DIR,
    trace_root: Path | None = None,
    token: str | None = None,
) -> FastAPI:
    """The API over ``runner``. The runner's thread is started and stopped by the caller.
    ``trace_root`` (default: the working directory) holds the delay traces the API may use.
    With ``viser_port``, the 3D view on ``127.0.0.1:viser_port`` is proxied at ``/viser/``."""
    trace_root = Path.cwd() if trace_root is None else trace_root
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

    def authorised(authorization: str | None = Header(None)) -> None:
        """With a token (a server bound beyond loopback), every mutating call must carry
        ``Authorization: Bearer <token>``."""
        if token is None:
            return
        if authorization is None or not hmac.compare_digest(
            authorization.encode(), f"Bearer {token}".encode()
        ):
            raise HTTPException(status_code=401, detail="this server needs its token: send "
                                "the header 'Authorization: Bearer <token>'")  # fmt: skip

    guarded = [Depends(authorised)]

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # One readable message naming each bad field; the offending input is not echoed
        # (it may hold NaN, which JSON cannot carry).
        errors = [
            {"loc": [str(p) for p in e.get("loc", ()) if p != "body"],
             "msg": e.get("msg", "").removeprefix("Value error, ")}
            for e in exc.errors()
        ]  # fmt: skip
        text = "; ".join(
            f"{'.'.join(e['loc'])}: {e['msg']}" if e["loc"] else e["msg"] for e in errors
        )
        return JSONResponse(status_code=422, content={"detail": text, "errors": errors})

    app.state.shutdown = threading.Event()
    app.state.exiting = lambda: False  # Playground points this at uvicorn's should_exit

    def state() -> StateOut:
        return StateOut.of(runner.snapshot(), runner.cfg)

    json_cache: dict = {"key": None, "text": ""}

    def state_json() -> str:
        """``state()`` as JSON, made once per published snapshot: the simulation process
        publishes at 100 Hz, and fifty pollers need not serialise the same state fifty
        times (a runner in this process gives a new snapshot each call: no reuse)."""
        snap, cfg = runner.snapshot(), runner.cfg
        key = (id(snap), id(cfg))
        if json_cache["key"] != key:
            text = StateOut.of(snap, cfg).model_dump_json()
            json_cache.update(key=key, text=text, refs=(snap, cfg))  # refs keep the ids valid
        return json_cache["text"]

    def config() -> ConfigOut:
        return ConfigOut.of(runner.cfg, runner.paused)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(static_dir / "index.html", media_type="text/html")

    @app.get("/api/health", response_model=HealthOut)
    def health() -> HealthOut:
        return HealthOut(status="ok", viser_port=viser_port, sim_running=runner.running)

    @app.get("/api/state", response_model=StateOut)
    async def get_state() -> Response:
        """Simulation time, both robots, error, sample age, real-time factor."""
        return Response(state_json(), media_type="application/json")

    @app.get("/api/config", response_model=ConfigOut)
    def get_config() -> ConfigOut:
        return config()

    @app.put("/api/config", response_model=ConfigOut, dependencies=guarded)
    def put_config(patch: ConfigPatch) -> ConfigOut:
        """Change any subset of the config. Validated completely before the running
        simulation is touched; a rejected change (422) leaves it as it was."""
        try:
            _check_trace_path(patch.delay, trace_root)
            runner.apply(patch.as_patch())
        except ValueError as e:
            raise _unprocessable(e) from None
        return config()

    @app.post("/api/target", response_model=StateOut, dependencies=guarded)
    def post_target(target: TargetIn) -> StateOut:
        """Move the leader's target (m, leader base frame); switches the leader to drag."""
        try:
            runner.set_target(target.position)
        except ValueError as e:
            raise _unprocessable(e) from None
        return state()

    @app.post("/api/fault", response_model=FaultOut, dependencies=guarded)
    def post_fault(body: FaultIn) -> FaultOut:
        """Inject a network fault now (the specs of ``drrl eval --fault``; T counts from
        now): ``outage:0:2``, ``burst:0:2:0.5``, ``spike:0.05:300`` (until cleared)."""
        try:
            return FaultOut(**runner.inject_fault(body.spec))
        except ValueError as e:
            raise _unprocessable(e) from None

    @app.get("/api/lessons")
    def get_lessons() -> list[dict]:
        """The one-click scenes: each a caption and two settings, A and B (config patches,
        and a fault where the lesson has one)."""
        return [les.to_dict() for les in lessons.LESSONS]

    @app.post("/api/lesson", response_model=LessonOut, dependencies=guarded)
    def post_lesson(body: LessonIn) -> LessonOut:
        """Show setting A or B of a lesson: its config (every field it names), then its
        fault. An unknown lesson is a 422 and changes nothing."""
        try:
            return LessonOut(**lessons.start(runner, body.name, body.variant))
        except ValueError as e:
            raise _unprocessable(e) from None

    @app.delete("/api/fault", response_model=StateOut, dependencies=guarded)
    def delete_fault() -> StateOut:
        """Clear every injected fault."""
        runner.clear_faults()
        return state()

    @app.post("/api/reset", response_model=StateOut, dependencies=guarded)
    def post_reset() -> StateOut:
        """Restart the loop: the follower at rest on the leader's current configuration."""
        runner.reset()
        return state()

    @app.post("/api/pause", response_model=ConfigOut, dependencies=guarded)
    def post_pause(body: PauseIn | None = Body(None)) -> ConfigOut:
        """Pause or resume (``{"paused": true|false}``); without a body, toggle."""
        want = body.paused if body is not None and body.paused is not None else not runner.paused
        runner.set_paused(want)
        return config()

    @app.post("/api/step", response_model=StateOut, dependencies=guarded)
    def post_step(body: StepIn | None = Body(None)) -> StateOut:
        """Advance ``n`` control steps at once (meant for a paused simulation)."""
        runner.step(body.n if body is not None else 1)
        return state()

    @app.post("/api/record", response_model=RecordingOut, dependencies=guarded)
    def post_record(body: RecordIn) -> RecordingOut:
        """Start (``{"on": true}``: the loop restarts at rest, a known start) or stop a
        recording. Recordings are kept in memory: the last 8, each at most 60 s."""
        try:
            return RecordingOut(**runner.record(body.on))
        except ValueError as e:
            raise _unprocessable(e) from None

    @app.get("/api/recordings", response_model=list[RecordingOut])
    def get_recordings() -> list[RecordingOut]:
        """The recordings in memory, newest first."""
        return [RecordingOut(**r) for r in runner.list_recordings()]

    @app.post("/api/recordings", response_model=RecordingOut, dependencies=guarded)
    def post_recording(body: Any = Body(..., description="a JSON download")) -> RecordingOut:
        """Load a recording's JSON download again, under a new id, to replay it (``POST
        /api/replay``). Validated completely (at most 60 s of steps); a 422 names the bad
        field, and the running simulation is not touched."""
        try:
            _check_upload_traces(body, trace_root)
            return RecordingOut(**runner.upload_recording(body))
        except ValueError as e:
            raise _unprocessable(e) from None

    @app.get("/api/recordings/{rec_id}", responses={404: {"description": "no such recording"}})
    def get_recording(rec_id: str, format: Literal["json", "csv"] = "json") -> Response:
        """A recording: ``json`` (summary, config, events, the drrl eval command, every
        step's columns) or ``csv`` (t,x,y,z first: a ``csv:`` reference of drrl eval)."""
        try:
            out = runner.export_recording(rec_id, format)
        except RecordingNotFound as e:
            raise HTTPException(status_code=404, detail=str(e)) from None
        name = f"{rec_id}.{format}"
        disposition = {"content-disposition": f'attachment; filename="{name}"'}
        if format == "csv":
            return PlainTextResponse(out, media_type="text/csv", headers=disposition)
        return JSONResponse(out, headers=disposition)

    @app.post("/api/replay", response_model=ReplayOut | None, dependencies=guarded)
    def post_replay(body: ReplayIn) -> ReplayOut | None:
        """Replay a recording from its start (``{"id": ID}``; its config, seed and the
        leader's recorded targets), or stop the replay (``{"id": null}``). Pause with
        ``/api/pause``, slow down with ``sim_speed``, scrub with ``/api/replay/seek``."""
        try:
            out = runner.replay(body.id)
        except RecordingNotFound as e:
            raise HTTPException(status_code=404, detail=str(e)) from None
        except ValueError as e:
            raise _unprocessable(e) from None
        return None if out is None else ReplayOut(**out)

    @app.post("/api/replay/seek", response_model=ReplayOut, dependencies=guarded)
    def post_replay_seek(body: SeekIn) -> ReplayOut:
        """Scrub the replay to ``t_s`` s from the recording's start."""
        try:
            return ReplayOut(**runner.seek(float(body.t_s)))
        except ValueError as e:
            raise _unprocessable(e) from None

    @app.get("/api/view", response_model=ViewOut)
    def get_view() -> ViewOut:
        """What the 3D view draws beyond the robots (the GUI's "What the agent believes")."""
        return ViewOut(**runner.view)

    @app.put("/api/view", response_model=ViewOut, dependencies=guarded)
    def put_view(patch: ViewPatch) -> ViewOut:
        """Turn the belief arms, the rollout line and the compare arm on or off."""
        try:
            return ViewOut(**runner.set_view(patch.as_patch()))
        except ValueError as e:
            raise _unprocessable(e) from None

    @app.get("/api/belief", response_model=BeliefOut)
    def get_belief() -> BeliefOut:
        """The agent's sample and estimate (joints) and the estimator's rollout (TCPs)."""
        return BeliefOut(**runner.belief())

    @app.get("/api/network", response_model=NetworkOut)
    def get_network() -> NetworkOut:
        """The delay itself: the ages of the samples held over the last 10 s beside the
        configured delay (a histogram), and the last 2 s of packets (send, arrival, lost)."""
        return NetworkOut.of(runner.network())

    @app.get("/api/controllers", response_model=list[ControllerOut])
    def get_controllers() -> list[ControllerOut]:
        """Every registered controller; ``available`` is false (with the reason) for one that
        cannot be built here, such as a learned one whose weights file is missing or corrupt."""
        from drrl_core.controllers import controller_names, get_spec

        runner.refresh_controllers()
        out = []
        for n in controller_names():
            spec = get_spec(n)
            err = runner.unavailable.get(n)
            out.append(ControllerOut(name=n, description=spec.description,
                                     privileged=spec.privileged, available=err is None,
                                     error=err))  # fmt: skip
        return out

    @app.get("/api/metrics", response_model=MetricsOut)
    def get_metrics() -> MetricsOut:
        """Error statistics over the last 10 s of simulated time, cost and resets."""
        return MetricsOut(**runner.metrics())

    @app.get("/api/results", response_model=list[ResultsDir])
    def get_results() -> list[ResultsDir]:
        """Benchmark result folders under ``/results/``, newest first."""
        return _list_results(results_dir)

    @app.websocket("/api/stream")
    async def stream(ws: WebSocket) -> None:
        """The state (as ``GET /api/state``) at 30 Hz."""
        await ws.accept()
        try:
            # Leave as soon as the server begins to stop, so a connected page never holds
            # up Ctrl-C until uvicorn's graceful-shutdown timeout.
            period = 1.0 / STREAM_HZ
            next_t = time.perf_counter()
            while not (app.state.shutdown.is_set() or app.state.exiting()):
                await ws.send_text(state_json())
                # A fixed schedule, so that the time of sending does not lower the rate; a
                # client that fell far behind restarts it instead of receiving a burst.
                next_t += period
                wait = next_t - time.perf_counter()
                if wait < -period:
                    next_t, wait = time.perf_counter(), 0.0
                await asyncio.sleep(max(wait, 0.0))
        except (WebSocketDisconnect, RuntimeError):
            pass  # the client left, or the server is shutting down

    if viser_port is not None:
        add_view_proxy(app, viser_port, token,
                       lambda: app.state.shutdown.is_set() or app.state.exiting())  # fmt: skip
    if results_dir.is_dir():
        # StaticFiles serves only files inside the folder (it refuses ../ and symlinks out).
        app.mount("/results", StaticFiles(directory=results_dir), name="results")
    return app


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
        self.runner = SimClient(live_cfg, viser_port=cfg.viser_port)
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

"""The simulation's state and config: the page, health, ``/api/state``, ``/api/config``, the
leader's target, and the state stream."""

from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter, Depends, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, Response

from app.sim.protocol import Runner
from app.web.deps import GUARDED, ApiCfg, cfg_of, check_trace_path, config_out, runner_of, state_out
from app.web.schemas.config import ConfigOut, ConfigPatch
from app.web.schemas.info import HealthOut
from app.web.schemas.run import TargetIn
from app.web.schemas.state import StateOut

STREAM_HZ = 30.0

router = APIRouter()


class StateJson:
    """``GET /api/state`` as JSON, made once per published snapshot: the simulation process
    publishes at 100 Hz, and fifty pollers need not serialise the same state fifty times (a
    runner in this process gives a new snapshot each call: no reuse)."""

    def __init__(self, runner: Runner):
        self.runner = runner
        self._key: tuple[int, int] | None = None
        self._text = ""
        self._refs: tuple = ()  # keep the ids of the key valid

    def __call__(self) -> str:
        snap, cfg = self.runner.snapshot(), self.runner.cfg
        key = (id(snap), id(cfg))
        if self._key != key:
            self._text = StateOut.of(snap, cfg).model_dump_json()
            self._key, self._refs = key, (snap, cfg)
        return self._text


@router.get("/", include_in_schema=False)
def index(cfg: ApiCfg = Depends(cfg_of)) -> FileResponse:
    return FileResponse(cfg.static_dir / "index.html", media_type="text/html")


FAVICON_SVG = (
    b'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 16 16">'
    b'<rect width="16" height="16" rx="3" fill="#1f2430"/>'
    b'<circle cx="5" cy="8" r="3" fill="#ff8a80"/><circle cx="11" cy="8" r="3" fill="#8fb4ff"/>'
    b"</svg>"
)
"""The page's icon: the leader (red) beside the follower (blue), as the header colours them."""


@router.get("/favicon.ico", include_in_schema=False)
def favicon() -> Response:
    # Browsers ask for it whatever the page links: without it every load logged a 404.
    return Response(FAVICON_SVG, media_type="image/svg+xml",
                    headers={"cache-control": "public, max-age=86400"})  # fmt: skip


@router.get("/api/health", response_model=HealthOut)
def health(runner: Runner = Depends(runner_of), cfg: ApiCfg = Depends(cfg_of)) -> HealthOut:
    return HealthOut(status="ok", viser_port=cfg.viser_port, sim_running=runner.running)


@router.get("/api/state", response_model=StateOut)
async def get_state(request: Request) -> Response:
    """Simulation time, both robots, error, sample age, real-time factor."""
    return Response(request.app.state.state_json(), media_type="application/json")


@router.get("/api/config", response_model=ConfigOut)
def get_config(runner: Runner = Depends(runner_of)) -> ConfigOut:
    return config_out(runner)


@router.put("/api/config", response_model=ConfigOut, dependencies=GUARDED)
def put_config(patch: ConfigPatch, runner: Runner = Depends(runner_of),
               cfg: ApiCfg = Depends(cfg_of)) -> ConfigOut:  # fmt: skip
    """Change any subset of the config. Validated completely before the running
    simulation is touched; a rejected change (422) leaves it as it was."""
    check_trace_path(patch.delay, cfg.trace_root)
    runner.apply(patch.as_patch())
    return config_out(runner)


@router.post("/api/target", response_model=StateOut, dependencies=GUARDED)
def post_target(target: TargetIn, runner: Runner = Depends(runner_of)) -> StateOut:
    """Move the leader's target (m, leader base frame); switches the leader to drag."""
    runner.set_target(target.position)
    return state_out(runner)


@router.websocket("/api/stream")
async def stream(ws: WebSocket) -> None:
    """The state (as ``GET /api/state``) at 30 Hz."""
    app = ws.app
    await ws.accept()
    try:
        # Leave as soon as the server begins to stop, so a connected page never holds
        # up Ctrl-C until uvicorn's graceful-shutdown timeout.
        period = 1.0 / STREAM_HZ
        next_t = time.perf_counter()
        while not (app.state.shutdown.is_set() or app.state.exiting()):
            await ws.send_text(app.state.state_json())
            # A fixed schedule, so that the time of sending does not lower the rate; a
            # client that fell far behind restarts it instead of receiving a burst.
            next_t += period
            wait = next_t - time.perf_counter()
            if wait < -period:
                next_t, wait = time.perf_counter(), 0.0
            await asyncio.sleep(max(wait, 0.0))
    except (WebSocketDisconnect, RuntimeError):
        pass  # the client left, or the server is shutting down

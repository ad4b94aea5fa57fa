"""Running the loop by hand (the Run tab): reset, pause, single steps."""

from __future__ import annotations

from fastapi import APIRouter, Body, Depends

from app.sim.protocol import Runner
from app.web.deps import GUARDED, config_out, runner_of, state_out
from app.web.schemas.config import ConfigOut
from app.web.schemas.run import PauseIn, StepIn
from app.web.schemas.state import StateOut

router = APIRouter()


@router.post("/api/reset", response_model=StateOut, dependencies=GUARDED)
def post_reset(runner: Runner = Depends(runner_of)) -> StateOut:
    """Restart the loop: the follower at rest on the leader's current configuration."""
    runner.reset()
    return state_out(runner)


@router.post("/api/pause", response_model=ConfigOut, dependencies=GUARDED)
def post_pause(body: PauseIn | None = Body(None), runner: Runner = Depends(runner_of)) -> ConfigOut:
    """Pause or resume (``{"paused": true|false}``); without a body, toggle."""
    want = body.paused if body is not None and body.paused is not None else not runner.paused
    runner.set_paused(want)
    return config_out(runner)


@router.post("/api/step", response_model=StateOut, dependencies=GUARDED)
def post_step(body: StepIn | None = Body(None), runner: Runner = Depends(runner_of)) -> StateOut:
    """Advance ``n`` control steps at once (meant for a paused simulation)."""
    runner.step(body.n if body is not None else 1)
    return state_out(runner)

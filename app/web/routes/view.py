"""What the 3D view draws and the readouts behind it: the belief arms and the delay itself."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.sim.protocol import Runner
from app.web.deps import GUARDED, runner_of
from app.web.schemas.view import BeliefOut, NetworkOut, ViewOut, ViewPatch

router = APIRouter()


@router.get("/api/view", response_model=ViewOut)
def get_view(runner: Runner = Depends(runner_of)) -> ViewOut:
    """What the 3D view draws beyond the robots (the GUI's "What the agent believes")."""
    return ViewOut(**runner.view)


@router.put("/api/view", response_model=ViewOut, dependencies=GUARDED)
def put_view(patch: ViewPatch, runner: Runner = Depends(runner_of)) -> ViewOut:
    """Turn the belief arms, the rollout line and the compare arm on or off."""
    return ViewOut(**runner.set_view(patch.as_patch()))


@router.get("/api/belief", response_model=BeliefOut)
def get_belief(runner: Runner = Depends(runner_of)) -> BeliefOut:
    """The agent's sample and estimate (joints) and the estimator's rollout (TCPs)."""
    return BeliefOut(**runner.belief())


@router.get("/api/network", response_model=NetworkOut)
def get_network(runner: Runner = Depends(runner_of)) -> NetworkOut:
    """The delay itself: the ages of the samples held over the last 10 s beside the
    configured delay (a histogram), and the last 2 s of packets (send, arrival, lost)."""
    return NetworkOut.of(runner.network())

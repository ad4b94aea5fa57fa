"""Network faults injected now (the Run tab's buttons, ``drrl eval --fault``'s specs)."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.sim.protocol import Runner
from app.web.deps import GUARDED, runner_of, state_out
from app.web.schemas.faults import FaultIn, FaultOut
from app.web.schemas.state import StateOut

router = APIRouter()


@router.post("/api/fault", response_model=FaultOut, dependencies=GUARDED)
def post_fault(body: FaultIn, runner: Runner = Depends(runner_of)) -> FaultOut:
    """Inject a network fault now (the specs of ``drrl eval --fault``; T counts from
    now): ``outage:0:2``, ``burst:0:2:0.5``, ``spike:0.05:300`` (until cleared)."""
    return FaultOut(**runner.inject_fault(body.spec))


@router.delete("/api/fault", response_model=StateOut, dependencies=GUARDED)
def delete_fault(runner: Runner = Depends(runner_of)) -> StateOut:
    """Clear every injected fault."""
    runner.clear_faults()
    return state_out(runner)

"""Recordings: record, list, download, upload, replay and scrub (:mod:`app.sim.recording`)."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Body, Depends
from fastapi.responses import JSONResponse, PlainTextResponse, Response

from app.sim.protocol import Runner
from app.web.deps import GUARDED, ApiCfg, cfg_of, check_trace_path, runner_of
from app.web.schemas.recordings import (
    RecordIn,
    RecordingOut,
    RecordingStorageOut,
    ReplayIn,
    ReplayOut,
    SeekIn,
)

router = APIRouter()


def check_upload_traces(body, trace_root) -> None:
    """The delay specs an uploaded recording names (its config's and its changes') pass
    :func:`~app.web.deps.check_trace_path`, as in ``PUT /api/config``."""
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
                check_trace_path(c["delay"], trace_root)
            except ValueError as e:
                raise ValueError(f"recording upload: {where}.delay: {e}") from None


@router.post("/api/record", response_model=RecordingOut, dependencies=GUARDED)
def post_record(body: RecordIn, runner: Runner = Depends(runner_of)) -> RecordingOut:
    """Start (``{"on": true}``: the loop restarts at rest, a known start) or stop a
    recording. The last 8 recordings are kept, each at most 60 s (``drrl serve
    --max-recordings --max-recording-s``); with a data folder (``--data-dir``) a stopped one
    is saved there before the answer (``saved``, or ``save_error`` says why not), and
    ``dropped`` names those the cap dropped to make room."""
    return RecordingOut(**runner.record(body.on))


@router.get("/api/recordings", response_model=list[RecordingOut])
def get_recordings(runner: Runner = Depends(runner_of)) -> list[RecordingOut]:
    """The recordings kept (those of the data folder included), newest first."""
    return [RecordingOut(**r) for r in runner.list_recordings()]


@router.get("/api/recordings/storage", response_model=RecordingStorageOut)
def get_recording_storage(runner: Runner = Depends(runner_of)) -> RecordingStorageOut:
    """Where recordings are saved (or why they are not), the caps, the recordings the cap
    dropped and the files of the folder that did not load at the start."""
    return RecordingStorageOut(**runner.recording_storage())


@router.post("/api/recordings", response_model=RecordingOut, dependencies=GUARDED)
def post_recording(body: Any = Body(..., description="a JSON download"),
                   runner: Runner = Depends(runner_of),
                   cfg: ApiCfg = Depends(cfg_of)) -> RecordingOut:  # fmt: skip
    """Load a recording's JSON download again, under a new id, to replay it (``POST
    /api/replay``). Validated completely (at most 60 s of steps); a 422 names the bad
    field, and the running simulation is not touched."""
    check_upload_traces(body, cfg.trace_root)
    return RecordingOut(**runner.upload_recording(body))


@router.get("/api/recordings/{rec_id}", responses={404: {"description": "no such recording"}})
def get_recording(rec_id: str, format: Literal["json", "csv"] = "json",
                  runner: Runner = Depends(runner_of)) -> Response:  # fmt: skip
    """A recording: ``json`` (summary, config, events, the drrl eval command, every
    step's columns) or ``csv`` (t,x,y,z first: a ``csv:`` reference of drrl eval)."""
    out = runner.export_recording(rec_id, format)
    name = f"{rec_id}.{format}"
    disposition = {"content-disposition": f'attachment; filename="{name}"'}
    if format == "csv":
        return PlainTextResponse(out, media_type="text/csv", headers=disposition)
    return JSONResponse(out, headers=disposition)


@router.post("/api/replay", response_model=ReplayOut | None, dependencies=GUARDED)
def post_replay(body: ReplayIn, runner: Runner = Depends(runner_of)) -> ReplayOut | None:
    """Replay a recording from its start (``{"id": ID}``; its config, seed and the
    leader's recorded targets), or stop the replay (``{"id": null}``). Pause with
    ``/api/pause``, slow down with ``sim_speed``, scrub with ``/api/replay/seek``."""
    out = runner.replay(body.id)
    return None if out is None else ReplayOut(**out)


@router.post("/api/replay/seek", response_model=ReplayOut, dependencies=GUARDED)
def post_replay_seek(body: SeekIn, runner: Runner = Depends(runner_of)) -> ReplayOut:
    """Scrub the replay to ``t_s`` s from the recording's start."""
    return ReplayOut(**runner.seek(float(body.t_s)))

"""Recordings and their replay: the one running, the stored ones, the controls."""

from __future__ import annotations

from pydantic import BaseModel, Field, StrictBool, StrictFloat, StrictInt, StrictStr

from app.web.schemas.base import _Strict


class RecordingNow(BaseModel):
    id: str
    t_s: float = Field(description="recorded so far, s")
    steps: int


class ReplayOut(BaseModel):
    id: str
    t_s: float = Field(description="replayed so far, s from the recording's start")
    duration_s: float
    step: int
    steps: int
    done: bool = Field(description="at its end (it holds there until stopped or scrubbed)")
    paused: bool
    max_deviation_rad: float = Field(
        description="largest |replayed - recorded| follower joint angle so far (0: exact)"
    )
    desync: str = Field(description="why the replay left the recording, if it did")


class RecordIn(_Strict):
    on: StrictBool = Field(description="true starts a recording (the loop restarts at rest: "
                           "a known start), false stops it")  # fmt: skip


class RecordingOut(BaseModel):
    id: str | None = Field(description="server-made (rec-0001, ...); null: none was running")
    created: float | None = None
    controller: str | None = None
    compare: str | None = None
    delay: str | None = None
    seed: int | None = None
    steps: int = 0
    duration_s: float = 0.0
    mean_error_m: float | None = Field(None, description="over every recorded step")
    events: int = 0
    recording: bool = Field(description="still recording")
    uploaded: bool = Field(False, description="loaded from a file (POST /api/recordings), not "
                           "recorded here")  # fmt: skip
    exact_for_eval: bool = Field(
        False, description="drrl eval on its CSV reruns it: no change, reset, fault or "
        "divergence after its start",
    )  # fmt: skip
    saved: bool = Field(False, description="written to the data folder (it survives a "
                        "restart)")  # fmt: skip
    file: str | None = Field(None, description="its file in the data folder")
    saving: bool = Field(False, description="its file is being written")
    save_error: str = Field("", description="why it could not be saved (a full disk, a folder "
                            "that is not writable): it stays in memory only")  # fmt: skip
    dropped: list[str] = Field([], description="recordings dropped to make room for this one "
                               "(--max-recordings), from memory and the data folder")  # fmt: skip


class DroppedOut(BaseModel):
    id: str
    why: str
    at: float = Field(description="when (s since the epoch)")


class RefusedOut(BaseModel):
    file: str = Field(description="the file's name in the data folder (left there)")
    reason: str


class RecordingStorageOut(BaseModel):
    data_dir: str | None = Field(description="the data folder (drrl serve --data-dir); null: "
                                 "recordings are kept in memory only")  # fmt: skip
    folder: str | None = Field(description="where the recordings' files are (DATA_DIR/recordings)")
    persistent: bool = Field(description="recordings are being saved (false: none, or the "
                             "folder failed: see error)")  # fmt: skip
    error: str = Field(description="why recordings are not being saved, if they are not")
    max_recordings: int = Field(description="kept, in memory and in the folder (the cap)")
    max_recording_s: float = Field(description="a recording stops itself after this long")
    kept: int = Field(description="recordings held now")
    files: list[str] = Field(description="the recordings' files in the folder now")
    bytes: int = Field(description="their size")
    dropped: list[DroppedOut] = Field(description="the latest recordings the cap dropped")
    refused: list[RefusedOut] = Field(description="files of the folder that did not load at the "
                                      "start (truncated, damaged, foreign)")  # fmt: skip


class ReplayIn(_Strict):
    id: StrictStr | None = Field(description="a recording's id; null stops the replay")


class SeekIn(_Strict):
    t_s: StrictFloat | StrictInt = Field(ge=0, description="s from the recording's start")

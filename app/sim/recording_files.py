"""Recordings that survive a restart: each finished recording written to a file of the data
folder, and every file there loaded again at the next start.

``drrl serve`` keeps its recordings in ``DATA_DIR/recordings/`` (``--data-dir DATA_DIR``; by
default :func:`default_data_dir`, ``$XDG_DATA_HOME/drrl`` or ``~/.local/share/drrl``), one file
a recording, ``rec-0001.npz``:

- ``meta``: the JSON export (:func:`app.sim.recording_export.to_json`) without its columns, as
  UTF-8 bytes, with ``format`` and ``version``;
- ``rows``: every step's columns (:data:`app.sim.recording.COLUMNS`), float64, to the bit.

A file is written whole or not at all: into a hidden temporary file of the same folder,
flushed and synced to the disk, then renamed over its name (``os.replace``), so a crash while
it is written leaves the temporary file (removed at the next start), never a broken
``rec-*.npz``. The writes run on a thread of their own, never in a control step.

At a start every ``rec-*.npz`` is read and validated as an upload is
(:mod:`app.sim.recording_upload`); one that does not load (truncated, corrupt, from another
playground) is refused by its name with the reason, left where it is, and the others load. A
folder that cannot be created or written, or a full disk, leaves the recordings in memory
and says why (:attr:`RecordingFiles.error`, each recording's ``save_error``).

The count cap (``--max-recordings``) holds for the folder as for memory: the oldest recording
beyond it is dropped from both, with a log line and in ``GET /api/recordings/storage``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import sys
import tempfile
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.sim.recording import MAX_RECORDING_S, RECORDINGS_KEPT, Recording

RECORDINGS_SUBDIR = "recordings"
"""The folder of the recordings inside the data folder."""
FORMAT = "drrl-recording"
VERSION = 1
SUFFIX = ".npz"
FILE_NAME = re.compile(r"^rec-(\d{4,})\.npz$")
"""A recording's file: its id and the suffix."""
TEMP_PREFIX = "."
"""Temporary files (a write under way, or one a crash cut short) start so: never listed."""
MAX_RECORDINGS = 1000
MAX_RECORDING_S_LIMIT = 600.0
"""The largest ``--max-recording-s``: a recording holds about 132 kB a simulated second in
memory (10 minutes: 80 MB)."""
SAVE_WAIT_S = 30.0
"""How long a stop or an upload waits for its file before answering (still saving: it says
so)."""


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/drrl`` when that is set (and absolute), else ``~/.local/share/drrl``."""
    xdg = os.environ.get("XDG_DATA_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".local" / "share"
    return base / "drrl"


@dataclass(frozen=True)
class RecordingSettings:
    """How many recordings are kept, how long one may be, and where they are saved."""

    data_dir: Path | None = None
    """The data folder (recordings in its ``recordings/``); None: in memory only."""
    max_recordings: int = RECORDINGS_KEPT
    """Recordings kept, in memory and in the folder; the oldest goes beyond."""
    max_recording_s: float = MAX_RECORDING_S
    """A recording stops itself after this much simulated time; an upload is at most this
    long."""

    def __post_init__(self) -> None:
        n = self.max_recordings
        if type(n) is not int or not 1 <= n <= MAX_RECORDINGS:
            raise ValueError(f"--max-recordings must be a whole number in [1, {MAX_RECORDINGS}], "
                             f"got {n!r}")  # fmt: skip
        s = self.max_recording_s
        if not (isinstance(s, (int, float)) and math.isfinite(s)
                and 0 < s <= MAX_RECORDING_S_LIMIT):  # fmt: skip
            raise ValueError(f"--max-recording-s must be in (0, {MAX_RECORDING_S_LIMIT:g}] s, "
                             f"got {s!r}")  # fmt: skip
        if self.data_dir is not None:
            object.__setattr__(self, "data_dir", Path(self.data_dir).expanduser())

    @property
    def folder(self) -> Path | None:
        return None if self.data_dir is None else self.data_dir / RECORDINGS_SUBDIR


def write_atomic(path: Path, write: Callable, mode: str = "wb") -> int:
    """Write ``path`` whole or not at all: ``write(file)`` into a temporary file of the same
    folder, flushed, synced, renamed over ``path``, and the folder synced; returns the size.
    On any error the temporary file is removed and the error raised (``path`` as it was)."""
    fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{path.name}.", suffix=".tmp",
                               dir=path.parent)  # fmt: skip
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # the rename itself on the disk (not on every OS)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    return path.stat().st_size


def why_not_written(e: OSError, folder: Path) -> str:
    """A full disk, a folder that is not writable or not a folder, in words."""
    code = e.errno
    if code in (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)):
        what = f"the disk of {folder} is full"
    elif code in (errno.EACCES, errno.EPERM, errno.EROFS):
        what = f"the folder {folder} is not writable"
    elif code in (errno.ENOTDIR, errno.EEXIST) or isinstance(e, NotADirectoryError):
        what = f"{folder} cannot be a folder (a file is in its path)"
    else:
        what = f"{folder} could not be written"
    detail = e.strerror or str(e)
    return f"{what} ({detail}{': ' + str(e.filename) if e.filename else ''})"


def _number(name: str) -> int | None:
    m = FILE_NAME.match(name)
    return int(m.group(1)) if m else None


def file_bytes(rec: Recording) -> Callable:
    """The writer of ``rec``'s file (for :func:`write_atomic`)."""
    from app.sim.recording_export import to_json

    meta = {"format": FORMAT, "version": VERSION, **to_json(rec, with_data=False)}
    meta.pop("data")
    blob = np.frombuffer(json.dumps(meta, allow_nan=False).encode(), dtype=np.uint8)
    rows = np.ascontiguousarray(rec.rows, dtype=np.float64)
    return lambda f: np.savez_compressed(f, meta=blob, rows=rows)


def read_file(path: Path, period_s: float, seed: int, max_s: float) -> Recording:
    """The recording of a file of the data folder, validated as an upload; ``ValueError``
    says what is wrong with it (the caller names the file)."""
    from app.sim.recording_upload import from_json

    rec_id = path.name.removesuffix(SUFFIX)
    try:
        with np.load(path, allow_pickle=False) as z:
            if set(z.files) != {"meta", "rows"}:
                raise ValueError(f"holds {sorted(z.files)}, not a recording's meta and rows")
            meta = json.loads(z["meta"].tobytes().decode())
            rows = z["rows"]
    except ValueError as e:
        raise ValueError(f"not a recording's file: {e}") from None
    except Exception as e:  # noqa: BLE001  (a truncated zip, a bad deflate stream, ...)
        why = f"{type(e).__name__}: {e}"
        raise ValueError(f"cannot be read, truncated or damaged ({why})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"not a recording's file (its meta lacks format {FORMAT!r})")
    if meta.get("version") != VERSION:
        raise ValueError(f"version {meta.get('version')!r}, this playground reads {VERSION}")
    stopped, created = meta.get("stopped"), meta.get("created")
    if not (isinstance(stopped, str) and stopped):
        raise ValueError(f"stopped {stopped!r}: expected why it ended (a recording that ran)")
    if type(created) not in (int, float) or not math.isfinite(created):
        raise ValueError(f"created {created!r}: expected a time")
    rec = from_json({**meta, "data": rows}, rec_id, period_s, seed,
                    max(max_s, len(rows) * period_s))  # fmt: skip
    rec.stopped, rec.created, rec.file = stopped, float(created), path.name
    rec.max_s = max_s
    return rec


def log_line(msg: str) -> None:
    print(f"drrl recordings: {msg}", file=sys.stderr, flush=True)


class RecordingFiles:
    """The recordings' folder: loaded at the start, written and pruned on a thread of its own
    (one at a time, in the order asked)."""

    def __init__(self, folder: Path, log: Callable[[str], None] = log_line):
        self.folder = Path(folder)
        self.log = log
        self.error = ""
        """Why recordings are not being saved now ("" while they are)."""
        self.refused: list[dict] = []
        """``{"file", "reason"}`` of each file the start could not load."""
        self._jobs: deque[tuple[str, object]] = deque()
        self._cv = threading.Condition()
        self._busy = 0
        self._thread = threading.Thread(target=self._work, name="drrl-recording-files",
                                        daemon=True)  # fmt: skip
        self._thread.start()

    # -- the start ---------------------------------------------------------------------------

    def load(self, period_s: float, seed: int, max_s: float) -> tuple[list[Recording], int]:
        """Every recording of the folder, oldest first, and the highest id number in use
        there (refused files included: a new recording never takes their name)."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            write_atomic(self.folder / ".write-test", lambda f: f.write(b"ok"))
            (self.folder / ".write-test").unlink()
        except OSError as e:
            self.error = f"{why_not_written(e, self.folder)}: recordings are kept in memory only"
            self.log(self.error)
        if not self.folder.is_dir():
            return [], 0
        for p in self.folder.glob(f"{TEMP_PREFIX}rec-*.tmp"):  # a write a crash cut short
            with contextlib.suppress(OSError):
                p.unlink()
                self.log(f"removed {p.name}, the rest of a write that did not finish")
        found = sorted((n, p) for p in self.folder.glob(f"rec-*{SUFFIX}")
                       if (n := _number(p.name)) is not None)  # fmt: skip
        out = []
        for _, p in found:
            try:
                out.append(read_file(p, period_s, seed, max_s))
            except (ValueError, OSError) as e:
                self.refused.append({"file": p.name, "reason": str(e)})
                self.log(f"refused {p}: {e}")
        if out:
            self.log(f"loaded {len(out)} from {self.folder} ({out[0].id} to {out[-1].id})")
        return out, max((n for n, _ in found), default=0)

    # -- the writer --------------------------------------------------------------------------

    def save(self, rec: Recording) -> None:
        """Write ``rec``'s file (its ``file`` or ``save_error`` set, then its
        ``saved_event``)."""
        rec.saved_event = threading.Event()
        self._put("save", rec)

    def delete(self, rec_id: str) -> None:
        self._put("delete", rec_id)

    def _put(self, op: str, arg) -> None:
        with self._cv:
            self._jobs.append((op, arg))
            self._busy += 1
            self._cv.notify_all()

    def flush(self, timeout_s: float = SAVE_WAIT_S) -> bool:
        """Wait until every write asked for is done; False when ``timeout_s`` passed first."""
        with self._cv:
            return self._cv.wait_for(lambda: self._busy == 0, timeout_s)

    def _work(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._jobs)
                op, arg = self._jobs.popleft()
            try:
                if op == "save":
                    self._save(arg)
                else:
                    self._delete(arg)
            except Exception as e:  # noqa: BLE001  (the writer never dies)
                self.log(f"{op} failed: {type(e).__name__}: {e}")
            finally:
                with self._cv:
                    self._busy -= 1
                    self._cv.notify_all()

    def _save(self, rec: Recording) -> None:
        path = self.folder / f"{rec.id}{SUFFIX}"
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            size = write_atomic(path, file_bytes(rec))
        except OSError as e:
            rec.save_error = (f"not saved: {why_not_written(e, self.folder)}; it stays in "
                              "memory only (download it from the list)")  # fmt: skip
            self.error = rec.save_error
            self.log(f"{rec.id} {rec.save_error}")
        else:
            rec.file, rec.save_error, self.error = path.name, "", ""
            self.log(f"saved {rec.id} ({rec.duration_s:.1f} s, {size / 1e6:.2f} MB) to {path}")
        finally:
            rec.saved_event.set()

    def _delete(self, rec_id: str) -> None:
        path = self.folder / f"{rec_id}{SUFFIX}"
        try:
            path.unlink()
        except FileNotFoundError:
            return  # it was never saved
        except OSError as e:
            self.log(f"could not delete {path}: {e}")
            return
        self.log(f"deleted {path}")

    def listing(self) -> tuple[list[str], int]:
        """The names of the recordings' files now, and their size in bytes."""
        if not self.folder.is_dir():
            return [], 0
        files = sorted(p for p in self.folder.glob(f"rec-*{SUFFIX}") if _number(p.name) is not None)
        sizes = []
        for p in files:
            with contextlib.suppress(OSError):
                sizes.append(p.stat().st_size)
        return [p.name for p in files], sum(sizes)

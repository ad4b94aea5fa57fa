"""Recordings that survive a restart: written to the data folder atomically, loaded again,
capped, refused by name when damaged, and a clear error when they cannot be written. Every
test here reads and writes real files; one kills a real ``drrl serve`` with SIGKILL."""

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from app.devtools import free_port
from app.sim import recording_files
from app.sim.recording_files import RecordingSettings, default_data_dir
from app.sim.runner import LiveRunner
from app.web.server import create_app


def _runner(data_dir, **kw) -> LiveRunner:
    return LiveRunner(recordings=RecordingSettings(data_dir=data_dir, **kw))


def _record(runner, steps: int) -> dict:
    runner.record(True)
    runner.step(steps)
    return runner.record(False)


def _export(runner, rec_id: str) -> dict:
    """The JSON download, through its text (as a browser saves it)."""
    return json.loads(json.dumps(runner.export_recording(rec_id)))


def test_a_finished_recording_is_saved_and_loads_again_to_the_bit(tmp_path):
    a = _runner(tmp_path)
    try:
        a.apply({"controller": "extrapolate", "delay": "paper-var"})
        a.record(True)
        a.step(200)
        a.apply({"delay": "paper-high"})  # an event a replay must apply
        a.step(150)
        out = a.record(False)
        assert out["saved"] and out["file"] == "rec-0001.npz" and out["save_error"] == ""
        assert (tmp_path / "recordings" / "rec-0001.npz").is_file()
        before = _export(a, "rec-0001")
        csv_before = a.export_recording("rec-0001", "csv")
    finally:
        a.stop()
    b = _runner(tmp_path)
    try:
        assert [r["id"] for r in b.list_recordings()] == ["rec-0001"]
        assert _export(b, "rec-0001") == before  # every field, every step's columns
        assert b.export_recording("rec-0001", "csv") == csv_before
        assert b.record(True)["id"] == "rec-0002"  # ids go on after the folder's
        b.record(False)
        b.replay("rec-0001")
        st = b.seek(before["duration_s"])
        assert st["done"] and st["desync"] == "" and st["max_deviation_rad"] == 0.0
        assert b.cfg.loop.delay.text == "paper-high"  # the recorded change, replayed
    finally:
        b.stop()


def test_a_truncated_file_is_refused_by_name_and_the_others_load(tmp_path):
    a = _runner(tmp_path)
    try:
        for _ in range(3):
            _record(a, 50)
    finally:
        a.stop()
    folder = tmp_path / "recordings"
    broken = folder / "rec-0002.npz"
    data = broken.read_bytes()
    broken.write_bytes(data[: len(data) // 2])  # a write cut short (not one of ours)
    (folder / "rec-0007.npz").write_text("{}")  # not a recording's file at all
    leftover = folder / ".rec-0004.npz.abcd.tmp"  # a temporary file a crash left
    leftover.write_bytes(b"half")
    b = _runner(tmp_path)
    try:
        assert [r["id"] for r in b.list_recordings()] == ["rec-0003", "rec-0001"]
        st = b.recording_storage()
        refused = {r["file"]: r["reason"] for r in st["refused"]}
        assert set(refused) == {"rec-0002.npz", "rec-0007.npz"}
        assert "truncated or damaged" in refused["rec-0002.npz"]
        assert st["persistent"] and st["files"] == ["rec-0001.npz", "rec-0002.npz",
                                                    "rec-0003.npz", "rec-0007.npz"]  # fmt: skip
        assert broken.read_bytes() == data[: len(data) // 2]  # left as it was, for its owner
        assert not leftover.exists()
        assert b.record(True)["id"] == "rec-0008"  # never a refused file's name
        b.record(False)
    finally:
        b.stop()


def test_a_folder_that_cannot_be_written_says_why_and_keeps_the_recording(tmp_path):
    """As root chmod stops nothing: the folder lies under a regular file."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    runner = _runner(blocker / "sub")
    try:
        with TestClient(create_app(runner, results_dir=tmp_path)) as client:
            st = client.get("/api/recordings/storage").json()
            assert not st["persistent"] and "cannot be a folder" in st["error"]
            assert str(blocker / "sub" / "recordings") in st["error"]
            assert "memory only" in st["error"]
            client.post("/api/record", json={"on": True})
            client.post("/api/step", json={"n": 40})
            out = client.post("/api/record", json={"on": False}).json()
            assert not out["saved"] and out["file"] is None
            assert "not saved" in out["save_error"] and "memory only" in out["save_error"]
            listed = client.get("/api/recordings").json()
            assert listed[0]["id"] == out["id"] and listed[0]["save_error"] == out["save_error"]
            body = client.get(f"/api/recordings/{out['id']}").json()  # still there to download
            assert len(body["data"]["error_m"]) == 40
    finally:
        runner.stop()


def test_a_full_disk_leaves_no_file_and_says_so(tmp_path, monkeypatch):
    runner = _runner(tmp_path)
    try:
        first = _record(runner, 30)
        good = (tmp_path / "recordings" / "rec-0001.npz").read_bytes()

        def full_disk(rec):
            def write(f):
                f.write(b"\0" * 1000)  # part of the file, then the disk is full
                raise OSError(errno.ENOSPC, "No space left on device")

            return write

        monkeypatch.setattr(recording_files, "file_bytes", full_disk)
        out = _record(runner, 30)
        assert not out["saved"] and "disk" in out["save_error"] and "full" in out["save_error"]
        assert "memory only" in out["save_error"]
        assert "full" in runner.recording_storage()["error"]
        names = sorted(p.name for p in (tmp_path / "recordings").iterdir())
        assert names == ["rec-0001.npz"]  # no half file, no temporary one
        assert (tmp_path / "recordings" / "rec-0001.npz").read_bytes() == good
        assert first["saved"]
        monkeypatch.undo()  # space again: the next one is saved, and the error clears
        assert _record(runner, 30)["saved"] and runner.recording_storage()["error"] == ""
    finally:
        runner.stop()


def test_the_caps_are_settings_and_say_what_they_dropped(tmp_path, capsys):
    runner = _runner(tmp_path, max_recordings=2, max_recording_s=0.2)
    try:
        runner.record(True)
        runner.step(80)  # more than 0.2 s: it stopped itself at 50 steps
        runner.recorder.flush()  # its file is written on the writer's thread
        first = runner.list_recordings()[0]
        assert first["steps"] == 50 and not first["recording"] and first["saved"]
        _record(runner, 10)
        third = runner.record(True)
        assert third["dropped"] == ["rec-0001"]  # the oldest, to make room
        runner.step(10)
        runner.record(False)
        assert [r["id"] for r in runner.list_recordings()] == ["rec-0003", "rec-0002"]
        st = runner.recording_storage()
        assert st["files"] == ["rec-0002.npz", "rec-0003.npz"]
        assert [d["id"] for d in st["dropped"]] == ["rec-0001"] and "--max-recordings" in (
            st["dropped"][0]["why"])  # fmt: skip
        assert st["max_recordings"] == 2 and st["max_recording_s"] == 0.2
        err = capsys.readouterr().err
        assert "dropped rec-0001 and its file" in err and "deleted" in err
        long = _export(runner, "rec-0002")
        other = _runner(None, max_recording_s=0.02)  # an upload longer than this server's cap
        try:
            with pytest.raises(ValueError, match=r"steps 10: expected 1 to 5 \(0.02 s"):
                other.upload_recording(long)
        finally:
            other.stop()
    finally:
        runner.stop()


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"max_recordings": 0}, "--max-recordings"),
        ({"max_recordings": 2.5}, "--max-recordings"),
        ({"max_recording_s": 0.0}, "--max-recording-s"),
        ({"max_recording_s": float("nan")}, "--max-recording-s"),
        ({"max_recording_s": 601}, "--max-recording-s"),
    ],
)
def test_bad_settings_are_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        RecordingSettings(**kw)


def test_serve_flags_refuse_bad_values(capsys):
    from app.devtools.cli import main

    with pytest.raises(SystemExit) as e:
        main(["serve", "--max-recordings", "0"])
    assert e.value.code == 2 and "--max-recordings" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["serve", "--data-dir", "x", "--no-data-dir"])
    assert e.value.code == 2 and "not both" in capsys.readouterr().err


def test_the_default_data_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert default_data_dir() == tmp_path / "drrl"
    monkeypatch.setenv("XDG_DATA_HOME", "relative")  # not absolute: ignored (XDG spec)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert default_data_dir() == tmp_path / ".local" / "share" / "drrl"


# -- the server killed -------------------------------------------------------------------------


class _Served:
    """``drrl serve --data-dir DIR`` in a child process on free ports."""

    def __init__(self, data_dir: Path, log: Path):
        port, vport = free_port(), free_port()
        exe = os.path.join(os.path.dirname(sys.executable), "drrl")
        self.log = log.open("w")
        self.proc = subprocess.Popen(
            [exe, "serve", "--port", str(port), "--viser-port", str(vport),
             "--data-dir", str(data_dir), "--controller", "extrapolate"],
            stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
        self.url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{self.url}/api/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert self.proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "drrl serve did not come up"
            time.sleep(0.3)

    def call(self, method: str, path: str, **kw):
        r = httpx.request(method, f"{self.url}{path}", timeout=60, **kw)
        assert r.status_code == 200, r.text
        return r

    def kill(self) -> None:
        """SIGKILL to the server and its simulation process: nothing runs a handler."""
        os.killpg(self.proc.pid, signal.SIGKILL)  # its own session: the simulation too
        self.proc.wait(timeout=20)
        self.log.close()


@pytest.mark.slow
def test_a_recording_survives_a_sigkill_and_replays_to_the_bit(tmp_path):
    data = tmp_path / "data"
    a = _Served(data, tmp_path / "a.log")
    try:
        a.call("POST", "/api/pause", json={"paused": True})
        rid = a.call("POST", "/api/record", json={"on": True}).json()["id"]
        a.call("POST", "/api/step", json={"n": 250})
        a.call("PUT", "/api/config", json={"delay": "paper-high"})
        a.call("POST", "/api/step", json={"n": 250})
        done = a.call("POST", "/api/record", json={"on": False}).json()
        assert done["saved"] and done["steps"] == 500  # on the disk before the answer
        before = a.call("GET", f"/api/recordings/{rid}").json()
        csv_before = a.call("GET", f"/api/recordings/{rid}", params={"format": "csv"}).content
    finally:
        a.kill()
    folder = data / "recordings"
    good = (folder / f"{rid}.npz").read_bytes()
    (folder / "rec-0005.npz").write_bytes(good[: len(good) - 100])  # truncated
    b = _Served(data, tmp_path / "b.log")
    try:
        listed = b.call("GET", "/api/recordings").json()
        assert [r["id"] for r in listed] == [rid] and listed[0]["saved"]
        assert b.call("GET", f"/api/recordings/{rid}").json() == before
        assert b.call("GET", f"/api/recordings/{rid}", params={"format": "csv"}).content == (
            csv_before)  # fmt: skip
        st = b.call("GET", "/api/recordings/storage").json()
        assert [r["file"] for r in st["refused"]] == ["rec-0005.npz"] and st["persistent"]
        b.call("POST", "/api/pause", json={"paused": True})
        b.call("POST", "/api/replay", json={"id": rid})
        rp = b.call("POST", "/api/replay/seek", json={"t_s": before["duration_s"]}).json()
        assert rp["done"] and rp["step"] == 500 and rp["desync"] == ""
        assert rp["max_deviation_rad"] == 0.0  # every replayed step as recorded, to the bit
        state = b.call("GET", "/api/state").json()
        assert state["replay"]["max_deviation_rad"] == 0.0
    finally:
        b.kill()
    log = (tmp_path / "b.log").read_text()
    assert f"refused {folder / 'rec-0005.npz'}" in log and "loaded 1" in log
    assert (folder / f"{rid}.npz").read_bytes() == good  # a start reads, never rewrites

"""The playground served for the load tools (``drrl loadtest`` and its soak): ``drrl serve``
in a child process on free loopback ports, the config changes they cycle through, and the
tracebacks its log holds."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time

from app.devtools import free_port

HOST = "127.0.0.1"
CONFIG_CYCLE = (
    {"delay": "paper-low"},
    {"state_delay_ms": [40.0, 240.0]},
    {"receiver": "newest"},
    {"receiver": "resample"},
    {"obs_delay_ms": 40.0},
    {"obs_delay_ms": 50.0},
    {"delay": "paper-var"},
    {"loss": 0.1},
    {"loss": 0.0},
)
"""The config changes the load tools apply in turn (each a valid ``PUT /api/config``)."""


@contextlib.contextmanager
def served(controller: str):
    """``drrl serve`` in a child process on free loopback ports until the block ends; yields
    (base URL, the process, its log file)."""
    import httpx

    port, vport = free_port(HOST), free_port(HOST)
    log = tempfile.NamedTemporaryFile("w+", suffix=".log", delete=False)
    cmd = [sys.executable, "-m", "app.devtools.cli", "serve", "--host", HOST, "--port", str(port),
           "--viser-port", str(vport), "--controller", controller]  # fmt: skip
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    base = f"http://{HOST}:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"drrl serve exited with {proc.returncode}; log {log.name}")
            try:
                if httpx.get(f"{base}/api/health", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"drrl serve did not answer within 90 s; log {log.name}")
            time.sleep(0.3)
        yield base, proc, log
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def server_tracebacks(log) -> int:
    log.seek(0)
    return log.read().count("Traceback (most recent call last)")

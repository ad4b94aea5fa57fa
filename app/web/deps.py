"""What the routes share: the runner and settings the app was built with (``app.state``), the
token check of every mutating call, and the two answers most changes return.

A route takes the runner as ``runner: Runner = Depends(runner_of)`` and, when it changes
anything, ``dependencies=GUARDED``; a ``ValueError`` it lets out is the 422 of
:func:`app.web.server.create_app`'s one handler.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from pathlib import Path

from fastapi import Depends, Header, HTTPException, Request

from app.sim.protocol import Runner
from app.web.schemas.config import ConfigOut
from app.web.schemas.state import StateOut


@dataclass(frozen=True)
class ApiCfg:
    """The settings of one app (``create_app``'s arguments), at ``app.state.cfg``."""

    viser_port: int | None
    results_dir: Path
    static_dir: Path
    trace_root: Path
    """The folder the API's delay traces must lie in."""
    token: str | None


def runner_of(request: Request) -> Runner:
    return request.app.state.runner


def cfg_of(request: Request) -> ApiCfg:
    return request.app.state.cfg


WATCH_HEADER = "X-Drrl-Watch"
"""Sent on every call of a spectator's page (``/?watch``): its changes are refused."""
SPECTATOR_REFUSED = (
    "this is a spectator's page (opened at /?watch): it shows the run and changes nothing; "
    "the page at / drives the playground"
)


def not_a_spectator(request: Request) -> None:
    """A spectator's page changes nothing (403), whatever its token: the lecturer's page
    drives. (On loopback without a token, this is what keeps a watching tab from driving;
    beyond loopback the token is what does: a watch link never carries it.)"""
    if WATCH_HEADER.lower() in request.headers:
        raise HTTPException(status_code=403, detail=SPECTATOR_REFUSED)


def authorised(request: Request, authorization: str | None = Header(None)) -> None:
    """With a token (a server bound beyond loopback), every mutating call must carry
    ``Authorization: Bearer <token>``."""
    token = cfg_of(request).token
    if token is None:
        return
    if authorization is None or not hmac.compare_digest(
        authorization.encode(), f"Bearer {token}".encode()
    ):
        raise HTTPException(status_code=401, detail="this server needs its token: send "
                            "the header 'Authorization: Bearer <token>'")  # fmt: skip


GUARDED = [Depends(not_a_spectator), Depends(authorised)]
"""The dependencies of every route that changes the simulation."""


def state_out(runner: Runner) -> StateOut:
    return StateOut.of(runner.snapshot(), runner.cfg)


def config_out(runner: Runner) -> ConfigOut:
    return ConfigOut.of(runner.cfg, runner.paused)


def check_trace_path(delay: str | None, trace_root: Path) -> None:
    """A ``trace:PATH`` from the web may only name a file inside ``trace_root``: the trace
    reader's error messages quote the file, and no other file of the host is the web's."""
    if delay is None or not delay.strip().startswith("trace:"):
        return
    path = Path(delay.strip()[len("trace:") :])
    full = (trace_root / path).resolve()
    if not full.is_relative_to(trace_root.resolve()):
        raise ValueError(f"trace files must lie inside {trace_root} (the server's folder)")

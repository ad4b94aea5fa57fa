"""The runner's surface: what the web server may ask of the simulation.

Two classes offer it: :class:`~app.sim.runner.LiveRunner` (the simulation itself, in this
process: the tests) and :class:`~app.sim.process.SimClient` (its handle in the web server's
process: ``drrl serve``). The client is built from the two lists below: a reading in
:data:`PUBLISHED` is answered from the child's latest published state, a name in
:data:`COMMANDS` is sent to the child and run there between two steps. A new endpoint adds
its method to :class:`Runner` and :class:`LiveRunner` and its name to :data:`COMMANDS`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from app.sim.config import LiveCfg
from app.sim.history import Snapshot

PUBLISHED = ("cfg", "paused", "total_steps", "divergences", "realtime_factor", "running",
             "view")  # fmt: skip
"""Readings the child publishes with every state (``PUBLISH_HZ``)."""
COMMANDS = (
    "apply",
    "set_target",
    "reset",
    "set_paused",
    "step",
    "inject_fault",
    "clear_faults",
    "refresh_controllers",
    "set_view",
    "belief",
    "network",
    "record",
    "list_recordings",
    "recording_storage",
    "export_recording",
    "upload_recording",
    "replay",
    "seek",
)
"""Calls the client sends to the child: every change, and the reads computed on demand."""


class Runner(Protocol):
    """The simulation as the web server sees it (``create_app(runner)``)."""

    # Published readings (:data:`PUBLISHED`).
    cfg: LiveCfg
    paused: bool
    total_steps: int
    divergences: int
    realtime_factor: float
    """Simulated seconds per wall-clock second, over the last ~2 s."""
    view: dict
    """What the 3D view draws beyond the robots (:data:`app.sim.runner.VIEW_DEFAULTS`)."""

    @property
    def running(self) -> bool: ...

    # Fixed at the start (the controllers' lists: after every command too).
    period_s: float
    startup_note: str
    weights: dict
    """The weight sets it was given and where each learned part comes from (``GET
    /api/weights``)."""
    available: list[str]
    unavailable: dict[str, str]

    # Published too, the statistics at a lower rate.
    def snapshot(self) -> Snapshot: ...
    def metrics(self) -> dict: ...
    def chart_data(self, max_points: int = 500) -> tuple[np.ndarray, ...]: ...

    # Commands (:data:`COMMANDS`).
    def apply(self, patch: dict) -> LiveCfg: ...
    def set_target(self, position_m) -> np.ndarray: ...
    def reset(self) -> None: ...
    def set_paused(self, paused: bool) -> None: ...
    def step(self, n: int = 1) -> None: ...
    def inject_fault(self, spec: str) -> dict: ...
    def clear_faults(self) -> None: ...
    def refresh_controllers(self) -> list[str]: ...
    def set_view(self, patch: dict) -> dict: ...
    def belief(self) -> dict: ...
    def network(self) -> dict: ...
    def record(self, on: bool) -> dict: ...
    def list_recordings(self) -> list[dict]: ...
    def recording_storage(self) -> dict: ...
    def export_recording(self, rec_id: str, fmt: str = "json"): ...
    def upload_recording(self, data: dict) -> dict: ...
    def replay(self, rec_id: str | None) -> dict | None: ...
    def seek(self, t_s: float) -> dict: ...

    def start(self) -> None: ...
    def stop(self) -> None: ...

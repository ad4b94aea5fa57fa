"""Tools for developing the playground, not part of it: the headless browser the tests and
``drrl bench --serve`` drive, the real-time benchmark, and ``drrl loadtest``."""

from __future__ import annotations

import socket


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (for servers the tools start)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])

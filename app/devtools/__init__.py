"""The ``drrl`` command line (:mod:`app.devtools.cli`) and the tools that drive the playground
from outside, not part of it: the headless browser the tests and ``drrl bench --serve`` drive,
the real-time benchmark, and ``drrl loadtest``."""

from __future__ import annotations

import socket


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (for servers the tools start)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def can_bind(port: int, host: str = "127.0.0.1") -> bool:
    """Whether a server could listen on ``port`` now: SO_REUSEADDR lets closed connections
    linger in TIME_WAIT, but a socket still listening on the port makes the bind fail."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
            s.listen()
        except OSError:
            return False
    return True

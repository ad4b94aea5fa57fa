"""Which of the view's clients are spectators: a page at ``/?watch`` (``app.web.proxy``).

The proxy reaches viser for a spectator at the path ``/watch`` and for a driving page at
``/``. viser keeps each client's WebSocket connection, and with it the request's path; it
has no public accessor, so this reads it where viser 1.x keeps it, and a viser that keeps it
elsewhere makes every client a driving one (the view then waits on spectators too, as it did
before there were any; ``tests/test_view_roles.py`` fails on such a viser).
"""

from __future__ import annotations

import viser

from app.web.proxy import UPSTREAM_WATCH_PATH


def connection_path(server: viser.ViserServer, client: viser.ClientHandle) -> str | None:
    """The path of ``client``'s WebSocket request to ``server`` (None where unknown)."""
    connections = getattr(getattr(server, "_websock_server", None), "_live_connections", None)
    conn = connections.get(client.client_id) if isinstance(connections, dict) else None
    request = getattr(conn, "request", None)
    path = getattr(request, "path", None)
    return path if isinstance(path, str) else None


def is_spectator(server: viser.ViserServer, client: viser.ClientHandle) -> bool:
    """Whether ``client`` came through the spectators' socket (its path is ``/watch``)."""
    path = connection_path(server, client)
    return path is not None and path.partition("?")[0].rstrip("/") == UPSTREAM_WATCH_PATH

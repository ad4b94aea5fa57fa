"""The 3D view through the API's own port: a reverse proxy to viser, behind the server's token.

viser (its single-file client and its WebSocket) binds 127.0.0.1 only. The API serves it
under ``/viser/``: ``GET /viser/{path}`` is fetched from ``http://127.0.0.1:VISER_PORT/{path}``
(httpx), and the WebSocket the client opens at ``/viser`` (it derives the address from the
page's: ``http`` to ``ws``, query and trailing slash dropped) is piped both ways to
``ws://127.0.0.1:VISER_PORT/`` (websockets), with viser's subprotocol (``viser-v<version>``)
passed through.

With a token (the server is bound beyond loopback, or was given one), both need it:
``GET /login?token=T`` (or ``/viser/?token=T``) checks it and sets an HttpOnly,
SameSite=Strict cookie that carries a key derived from the token (never the token itself),
then redirects to a URL without the token. Every ``/viser`` request, and the WebSocket's
upgrade, then needs that cookie, ``Authorization: Bearer <token>`` or ``?token=``; without
it the answer is 401 and, for the WebSocket, viser is never reached. The cookie grants the
view only: the API's mutating calls still need the Bearer header (``app.web.server``).

A spectator's view (the page at ``/?watch``) opens its WebSocket at ``/viser/watch`` (viser's
client takes the address from ``?websocket=``) and is piped to ``ws://127.0.0.1:VISER_PORT/
watch``, so the view knows it for a spectator (``app.view.roles``). Of what that browser
sends, only what a viewer needs passes (``WATCH_PASSES``: its camera, the answer to the view's
lag probe, a render it was asked for); a moved control, a dragged gizmo or an upload is
dropped before viser sees it. Watching needs no token (nothing it can send changes the
playground): with one, ``/viser/?watch`` and ``/viser/watch`` are open, the rest is not.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
from collections.abc import Callable
from html import escape
from urllib.parse import urlencode

import httpx
import msgspec
from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import HTMLResponse, PlainTextResponse, RedirectResponse, Response
from websockets.asyncio.client import ClientConnection
from websockets.asyncio.client import connect as ws_connect
from websockets.exceptions import WebSocketException
from websockets.typing import Subprotocol

VISER_HOST = "127.0.0.1"
"""viser's bind address, whatever the API's: it is reached through the proxy."""
PREFIX = "/viser"
WATCH_PATH = PREFIX + "/watch"
"""The spectators' WebSocket (read-only)."""
UPSTREAM_WATCH_PATH = "/watch"
"""Where a spectator's socket reaches viser: the view reads the path (``app.view.roles``)."""
WATCH_PASSES = frozenset(
    {"ViewerCameraMessage", "LocalStorageGetItemResponseMessage", "GetRenderResponseMessage"}
)
"""viser's client-to-server messages a spectator may send: none of them changes anything."""
COOKIE = "drrl_view"
HTTP_TIMEOUT_S = 10.0
STOP_POLL_S = 0.1
# Close codes a peer may not send (RFC 6455 7.4.1): replaced by "going away".
_RESERVED_CLOSE = {1004, 1005, 1006, 1015}
_PASSED_HEADERS = ("content-type", "content-encoding", "cache-control", "last-modified", "etag")


class ViewAuth:
    """The token check of the view. Without a token (loopback) everything passes."""

    def __init__(self, token: str | None):
        self.token = token
        self.cookie_value = (
            None
            if token is None
            else hmac.new(token.encode(), b"drrl view cookie", hashlib.sha256).hexdigest()
        )

    def token_ok(self, given: str | None) -> bool:
        return (
            self.token is not None
            and given is not None
            and hmac.compare_digest(given.encode(), self.token.encode())
        )

    def allowed(self, conn: Request | WebSocket) -> bool:
        """The cookie, a Bearer header or ``?token=`` on this request or upgrade."""
        if self.token is None:
            return True
        cookie = conn.cookies.get(COOKIE)
        if cookie is not None and hmac.compare_digest(cookie.encode(), self.cookie_value.encode()):
            return True
        header = conn.headers.get("authorization")
        if header is not None and hmac.compare_digest(
            header.encode(), f"Bearer {self.token}".encode()
        ):
            return True
        return self.token_ok(conn.query_params.get("token"))

    def signed_in(self, request: Request, location: str) -> Response:
        """A redirect to ``location`` (which holds no token) that sets the cookie."""
        r = RedirectResponse(location, status_code=303, headers={"Cache-Control": "no-store"})
        r.set_cookie(COOKIE, self.cookie_value or "", path=PREFIX, httponly=True,
                     samesite="strict", secure=request.url.scheme == "https")  # fmt: skip
        return r


def _login_page(status: int, note: str = "") -> HTMLResponse:
    body = (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<title>drrl playground: token</title></head><body style='font-family: sans-serif'>"
        "<p>This playground needs its token for the 3D view and its controls.</p>"
        f"<p>{escape(note)}</p>"
        "<form method='get' action='/login' target='_top'>"
        "<input type='password' name='token' autocomplete='current-password' "
        "placeholder='token' autofocus> <button>open</button></form></body></html>"
    )
    headers = {"Cache-Control": "no-store", "Referrer-Policy": "no-referrer"}
    if status == 401:
        headers["WWW-Authenticate"] = "Bearer"
    return HTMLResponse(body, status_code=status, headers=headers)


def _without_token(request: Request, path: str) -> str:
    """``path`` with the request's query, less ``token``."""
    rest = [(k, v) for k, v in request.query_params.multi_items() if k != "token"]
    return path + ("?" + urlencode(rest) if rest else "")


def add_view_proxy(
    app: FastAPI, viser_port: int, token: str | None, stopping: Callable[[], bool]
) -> None:
    """``/login``, ``GET /viser/...`` and ``WS /viser`` on ``app``, to viser on
    ``127.0.0.1:viser_port``. ``stopping()`` turns true when the server begins to stop:
    open WebSockets are then closed at once (so they never hold a stop up)."""
    auth = ViewAuth(token)
    upstream_http = f"http://{VISER_HOST}:{viser_port}"
    upstream_ws = f"ws://{VISER_HOST}:{viser_port}/"

    @app.get("/login", include_in_schema=False)
    def login(request: Request, token: str | None = None) -> Response:
        """Check the token, set the view's cookie and go to the page (no token in the URL)."""
        if auth.token is None:
            return RedirectResponse("/", status_code=303)
        if token is None:
            return _login_page(200)
        if not auth.token_ok(token):
            return _login_page(401, "That is not this server's token.")
        return auth.signed_in(request, "/")

    @app.api_route(PREFIX, methods=["GET", "HEAD"], include_in_schema=False)
    @app.api_route(PREFIX + "/{path:path}", methods=["GET", "HEAD"], include_in_schema=False)
    async def view_page(request: Request) -> Response:
        """viser's client (and any file it asks for), fetched from viser on loopback."""
        page = request.url.path if request.url.path != PREFIX else PREFIX + "/"
        if auth.token is not None and "token" in request.query_params:
            if not auth.token_ok(request.query_params["token"]):
                return _login_page(401, "That is not this server's token.")
            return auth.signed_in(request, _without_token(request, page))
        if request.url.path == PREFIX:
            return RedirectResponse(_without_token(request, page), status_code=307)
        if not auth.allowed(request) and "watch" not in request.query_params:
            return _login_page(401)
        raw = request.scope.get("raw_path") or request.url.path.encode()
        target = upstream_http + raw.decode("latin-1")[len(PREFIX) :]
        if request.url.query:
            target += "?" + request.url.query
        headers = {"Accept-Encoding": request.headers.get("accept-encoding", "identity")}
        try:
            async with (
                httpx.AsyncClient(trust_env=False, timeout=HTTP_TIMEOUT_S) as client,
                client.stream("GET", target, headers=headers) as r,
            ):
                # Raw bytes: a gzipped answer stays gzipped (its header says so).
                body = b"".join([chunk async for chunk in r.aiter_raw()])
        except httpx.HTTPError as e:
            return PlainTextResponse(f"the 3D view is not reachable: {e}", status_code=502)
        passed = {k: r.headers[k] for k in _PASSED_HEADERS if k in r.headers}
        return Response(body, status_code=r.status_code, headers=passed)

    @app.websocket(PREFIX)
    @app.websocket(PREFIX + "/")
    async def view_socket(ws: WebSocket) -> None:
        """viser's WebSocket, piped both ways. Refused (401) before it is accepted, and
        before viser is contacted, without the token."""
        if not auth.allowed(ws):
            await _refuse(ws, 401, "this view needs the server's token (open /login)")
            return
        await _view_socket(ws, upstream_ws, None)

    @app.websocket(WATCH_PATH)
    async def watch_socket(ws: WebSocket) -> None:
        """A spectator's WebSocket: viser's stream to the browser, and of the browser's
        messages only ``WATCH_PASSES``."""
        await _view_socket(ws, upstream_ws.rstrip("/") + UPSTREAM_WATCH_PATH, WATCH_PASSES)

    async def _view_socket(ws: WebSocket, url: str, passes: frozenset[str] | None) -> None:
        offered = [Subprotocol(p) for p in ws.scope.get("subprotocols", [])]
        try:
            upstream = await ws_connect(
                url,
                subprotocols=offered or None,
                proxy=None,
                compression=None,  # as viser's own server: its messages are compressed
                max_size=None,
                open_timeout=HTTP_TIMEOUT_S,
                close_timeout=1.0,
            )
        except (OSError, asyncio.TimeoutError, WebSocketException):
            await _refuse(ws, 502, "the 3D view is not reachable")
            return
        try:
            await ws.accept(subprotocol=upstream.subprotocol)
            await _pipe(ws, upstream, stopping, passes)
        finally:
            await upstream.close()


async def _refuse(ws: WebSocket, status: int, why: str) -> None:
    """Answer an upgrade with an HTTP error, before accepting it (policy close where the
    server cannot send one)."""
    if "websocket.http.response" in ws.scope.get("extensions", {}):
        await ws.send_denial_response(PlainTextResponse(why, status_code=status))
    else:
        await ws.close(code=1008 if status == 401 else 1011, reason=why)


def message_type(frame: bytes | str | None) -> str | None:
    """The ``type`` of one of viser's client-to-server messages (a msgpack map), or None
    where the frame is not one."""
    if not isinstance(frame, bytes):
        return None
    try:
        decoded = msgspec.msgpack.decode(frame)
    except msgspec.DecodeError:
        return None
    kind = decoded.get("type") if isinstance(decoded, dict) else None
    return kind if isinstance(kind, str) else None


async def _pipe(ws: WebSocket, upstream: ClientConnection, stopping: Callable[[], bool],
                passes: frozenset[str] | None = None) -> None:  # fmt: skip
    """Frames both ways until one side closes or the server stops; then close the other.
    With ``passes``, a browser's frame reaches viser only if its message type is in it."""

    async def browser_to_viser() -> None:
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return
            data = msg.get("bytes")
            frame = data if data is not None else msg.get("text") or ""
            if passes is not None and message_type(frame) not in passes:
                continue  # a spectator's change: viser never sees it
            await upstream.send(frame)

    async def viser_to_browser() -> None:
        async for msg in upstream:
            if isinstance(msg, bytes):
                await ws.send_bytes(msg)
            else:
                await ws.send_text(msg)

    async def server_stops() -> None:
        while not stopping():
            await asyncio.sleep(STOP_POLL_S)

    browser = asyncio.ensure_future(browser_to_viser())
    tasks = [
        browser,
        asyncio.ensure_future(viser_to_browser()),
        asyncio.ensure_future(server_stops()),
    ]
    done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    for t in pending:
        t.cancel()
    # A closed connection ends its task with an exception: expected, and collected here.
    await asyncio.gather(*tasks, return_exceptions=True)
    if browser in done and not browser.cancelled() and browser.exception() is None:
        return  # the browser left; the caller closes viser's side
    code, reason = 1001, "the server is stopping"
    if upstream.close_code is not None:  # viser closed (or stopped): say how
        code = 1001 if upstream.close_code in _RESERVED_CLOSE else upstream.close_code
        reason = (upstream.close_reason or "")[:120]
    with contextlib.suppress(RuntimeError, OSError, WebSocketDisconnect):
        await ws.close(code=code, reason=reason)

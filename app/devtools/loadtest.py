"""``drrl loadtest``: the playground under load, on loopback only, bounded in count and time.

It starts ``drrl serve`` in a child process on free loopback ports (so the clients' work does
not share the server's interpreter), measures the simulation's real-time factor unloaded,
then runs ``clients`` concurrent pollers of ``GET /api/state``, ``streams`` WebSocket readers
of ``/api/stream``, ``spectators`` watching pages (each: the 3D view's spectator socket,
``/viser/watch``, read as a browser would, and the header's 4 Hz ``GET /api/state``) and one
client changing the config every ``config_period_s`` for ``duration_s``, and reports status
counts, latency percentiles, the loaded real-time factor, what the spectators received, whether
a spectator's change was refused, and any traceback the server printed. Every request loop is
bounded by the duration and a per-request timeout; no address other than 127.0.0.1 is ever
contacted.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import asdict, dataclass

import numpy as np

from app.devtools.served import CONFIG_CYCLE, served, server_tracebacks
from app.web.deps import WATCH_HEADER
from app.web.proxy import WATCH_PATH
from app.web.routes.state import STREAM_HZ

SPECTATOR_MIN_FPS = 5.0
"""The fewest of the view's WebSocket messages a second a watching page must receive (viser
sends the updates of one of the view's frames, up to 30 a second, in one or a few)."""
SPECTATOR_POLL_S = 0.25
"""A watching page's header asks for the state 4 times a second (static/index.html)."""


@dataclass(frozen=True)
class LoadCfg:
    """Size of one load test."""

    clients: int = 50
    """Concurrent pollers of /api/state."""
    streams: int = 5
    """Concurrent WebSocket readers of /api/stream."""
    duration_s: float = 30.0
    config_period_s: float = 0.1
    """One PUT /api/config every this many seconds."""
    unloaded_s: float = 5.0
    """How long the unloaded real-time factor is measured."""
    controller: str = "pd"
    request_timeout_s: float = 5.0
    spectators: int = 0
    """Watching pages (``/?watch``): the view's spectator socket and the header's poll."""

    def __post_init__(self) -> None:
        if not (1 <= self.clients <= 200 and 0 <= self.streams <= 50):
            raise ValueError("clients must be in [1, 200] and streams in [0, 50]")
        if not 0 <= self.spectators <= 50:
            raise ValueError(f"spectators must be in [0, 50], got {self.spectators}")
        if not (0.5 <= self.duration_s <= 600 and 0.5 <= self.unloaded_s <= 120):
            raise ValueError("duration_s must be in [0.5, 600] and unloaded_s in [0.5, 120]")
        if not self.config_period_s >= 0.01:
            raise ValueError("config_period_s must be >= 0.01")


def latency_summary(xs: list[float]) -> dict:
    if not xs:
        return {"n": 0}
    a = np.asarray(xs) * 1000.0
    return {"n": len(xs), "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}  # fmt: skip


async def _rtf(session, base: str, seconds: float) -> float:
    """Real-time factor over ``seconds`` from the simulation clock in /api/state."""
    async with session.get(f"{base}/api/state") as r:
        s0 = await r.json()
    t0 = time.perf_counter()
    await asyncio.sleep(seconds)
    async with session.get(f"{base}/api/state") as r:
        s1 = await r.json()
    return (s1["t"] - s0["t"]) / (time.perf_counter() - t0)


async def _spectator_refused(session, base: str) -> bool:
    """Whether a spectator's change is refused (403) and leaves the config as it was."""
    async with session.get(f"{base}/api/config") as r:
        before = await r.json()
    change = {"loss": 0.5 if before.get("loss") != 0.5 else 0.25}
    async with session.put(f"{base}/api/config", json=change,
                           headers={WATCH_HEADER: "1"}) as r:  # fmt: skip
        status = r.status
    async with session.get(f"{base}/api/config") as r:
        after = await r.json()
    return status == 403 and after == before


async def _run(cfg: LoadCfg, base: str, ws_url: str) -> dict:
    # aiohttp, not httpx: on this 2-core machine httpx's client spent a whole core on 200-500
    # requests a second, so the load generator, not the server, set the latency (Little's
    # law over 50 closed-loop pollers); aiohttp's costs a fraction of that.
    import aiohttp
    import viser
    import websockets

    status: dict[str, int] = {}
    lat_state, lat_config, ws_msgs, errors = [], [], [0], []
    lat_watch: list[float] = []
    view_frames = [0] * cfg.spectators
    timeout = aiohttp.ClientTimeout(total=cfg.request_timeout_s)
    conn = aiohttp.TCPConnector(limit=cfg.clients + 10)
    async with aiohttp.ClientSession(connector=conn, timeout=timeout) as session:
        async with session.put(f"{base}/api/config", json={"controller": cfg.controller}) as r:
            r.raise_for_status()
        await asyncio.sleep(1.0)
        refused = await _spectator_refused(session, base) if cfg.spectators else None
        unloaded = await _rtf(session, base, cfg.unloaded_s)
        end = time.perf_counter() + cfg.duration_s

        def count(code: int) -> None:
            key = f"{code // 100}xx"
            status[key] = status.get(key, 0) + 1

        async def request(kind: str, method: str, path: str, lat: list, **kw) -> None:
            t = time.perf_counter()
            try:
                async with session.request(method, base + path, **kw) as resp:
                    await resp.read()
                    count(resp.status)
                lat.append(time.perf_counter() - t)
            except (aiohttp.ClientError, asyncio.TimeoutError) as e:
                errors.append(f"{kind}: {type(e).__name__}")

        async def poller():
            while time.perf_counter() < end:
                await request("state", "GET", "/api/state", lat_state)

        async def streamer():
            try:
                async with websockets.connect(ws_url, open_timeout=cfg.request_timeout_s) as ws:
                    while time.perf_counter() < end:
                        try:
                            await asyncio.wait_for(ws.recv(), timeout=cfg.request_timeout_s)
                            ws_msgs[0] += 1
                        except asyncio.TimeoutError:
                            errors.append("stream: no message within the timeout")
            except (OSError, websockets.WebSocketException) as e:
                errors.append(f"stream: {type(e).__name__}: {e}")

        watch_url = base.replace("http://", "ws://") + WATCH_PATH
        protocol = f"viser-v{viser.__version__}"

        async def spectator(k: int):
            """One watching page: the view's frames as they come, the header's poll."""

            async def header():
                while time.perf_counter() < end:
                    t = time.perf_counter()
                    await request("watch", "GET", "/api/state", lat_watch)
                    await asyncio.sleep(max(0.0, SPECTATOR_POLL_S - (time.perf_counter() - t)))

            async def view():
                try:
                    async with websockets.connect(watch_url, subprotocols=[protocol],
                                                  open_timeout=cfg.request_timeout_s,
                                                  max_size=None) as ws:  # fmt: skip
                        while time.perf_counter() < end:
                            try:
                                await asyncio.wait_for(ws.recv(), timeout=cfg.request_timeout_s)
                                view_frames[k] += 1
                            except asyncio.TimeoutError:
                                errors.append("watch: no view frame within the timeout")
                except (OSError, websockets.WebSocketException) as e:
                    errors.append(f"watch: {type(e).__name__}: {e}")

            await asyncio.gather(header(), view())

        async def configurer():
            i = 0
            while time.perf_counter() < end:
                t = time.perf_counter()
                body = CONFIG_CYCLE[i % len(CONFIG_CYCLE)]
                await request("config", "PUT", "/api/config", lat_config, json=body)
                i += 1
                await asyncio.sleep(max(0.0, cfg.config_period_s - (time.perf_counter() - t)))

        async def loaded_rtf():
            await asyncio.sleep(min(2.0, cfg.duration_s / 4))
            return await _rtf(
                session, base, max(0.5, cfg.duration_s - 2 * min(2.0, cfg.duration_s / 4))
            )

        tasks = [poller() for _ in range(cfg.clients)] + [streamer() for _ in range(cfg.streams)]
        tasks += [spectator(k) for k in range(cfg.spectators)]
        results = await asyncio.gather(loaded_rtf(), configurer(), *tasks)
        loaded = results[0]
    return {
        "rtf_unloaded": unloaded,
        "rtf_loaded": loaded,
        "rtf_ratio": loaded / unloaded if unloaded > 0 else 0.0,
        "status": status,
        "state_latency": latency_summary(lat_state),
        "config_latency": latency_summary(lat_config),
        "stream_messages": ws_msgs[0],
        "spectators": None
        if not cfg.spectators
        else {
            "n": cfg.spectators,
            "change_refused": refused,
            "view_frames_per_s": {
                "min": min(view_frames) / cfg.duration_s,
                "mean": float(np.mean(view_frames)) / cfg.duration_s,
            },
            "state_latency": latency_summary(lat_watch),
        },
        "client_errors": errors[:20],
        "client_error_count": len(errors),
    }


def run_loadtest(cfg: LoadCfg) -> dict:
    """Start a server, load it, stop it; return the report (``ok`` says whether it passed)."""
    with served(cfg.controller) as (base, _proc, log):
        ws = base.replace("http://", "ws://") + "/api/stream"
        report = asyncio.run(_run(cfg, base, ws))
    tracebacks = server_tracebacks(log)
    expected_msgs = cfg.streams * cfg.duration_s * STREAM_HZ
    report["stream_delivery"] = report["stream_messages"] / expected_msgs if expected_msgs else 1.0
    report.update(cfg=asdict(cfg), server_tracebacks=tracebacks, server_log=log.name)
    # The acceptance targets of docs/playground.md. ``healthy``: no error of any kind (what a
    # test on any machine may assert); ``ok``: healthy and every target held (a timing
    # depends on the machine, so only a benchmark run on the machine in question asks it).
    report["targets"] = {
        "state_p99_ms<=250": report["state_latency"].get("p99_ms", 0.0) <= 250.0,
        "config_p99_ms<=500": report["config_latency"].get("p99_ms", 0.0) <= 500.0,
        "stream_delivery>=0.95": report["stream_delivery"] >= 0.95,
        "rtf_loaded>=0.98": report["rtf_loaded"] >= 0.98,
        "rtf_ratio>=0.9": report["rtf_ratio"] >= 0.9,
    }
    if cfg.spectators:
        # Every watching page got the view throughout, and none could change anything.
        spec = report["spectators"]
        report["targets"][f"spectator_view_fps_min>={SPECTATOR_MIN_FPS:g}"] = (
            spec["view_frames_per_s"]["min"] >= SPECTATOR_MIN_FPS
        )
        report["targets"]["spectator_change_refused"] = bool(spec["change_refused"])
    report["healthy"] = bool(
        report["status"].get("5xx", 0) == 0
        and tracebacks == 0
        and report["client_error_count"] == 0
    )
    report["ok"] = report["healthy"] and all(report["targets"].values())
    return report


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="drrl loadtest", description=__doc__.splitlines()[0])
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--streams", type=int, default=5)
    p.add_argument("--duration", type=float, default=30.0, metavar="S")
    p.add_argument("--spectators", type=int, default=0, metavar="N",
                   help="watching pages (/?watch: the view's spectator socket and the header's "
                   "poll) beside the driving load")  # fmt: skip
    p.add_argument("--controller", default="pd")
    p.add_argument("--json", default=None, metavar="FILE")
    p.add_argument("--soak", type=float, default=None, metavar="MINUTES",
                   help="drive the server this long instead (pollers, streams, config churn, "
                   "target drags) and report memory over time, resets, errors and RTF")  # fmt: skip
    args = p.parse_args(argv)
    try:
        if args.soak is not None:
            from app.devtools.soak import SoakCfg, run_soak

            soak = SoakCfg(minutes=args.soak, clients=min(args.clients, 100),
                           streams=min(args.streams, 20))  # fmt: skip
        else:
            cfg = LoadCfg(args.clients, args.streams, args.duration, controller=args.controller,
                          spectators=args.spectators)  # fmt: skip
    except ValueError as e:
        p.error(str(e))
    report = run_soak(soak) if args.soak is not None else run_loadtest(cfg)
    text = json.dumps(report, indent=1)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    print(text)
    return 0 if report["ok"] else 1

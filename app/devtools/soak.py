"""``drrl loadtest --soak MINUTES``: the playground driven for a long time, on loopback only.

A server in a child process (``drrl serve`` on free loopback ports) gets pollers of
``/api/state``, WebSocket readers of ``/api/stream``, a config churn (delays, receivers,
loss and the controller, ``pd`` included) and target drags inside the workspace (a few
centimetres at a time, and every ``jump_every``-th drag a jump across it: the fast operator of
the ``jumps`` reference) for ``minutes``. Every ``sample_s`` it records the resident memory
of the server's process tree (the API process and the simulation process), the real-time
factor and the resets, counted per controller. Every loop is bounded by the duration and a
per-request timeout; no address other than 127.0.0.1 is contacted.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from app.devtools.served import CONFIG_CYCLE, served, server_tracebacks
from drrl_core import references

CONTROLLERS = ("extrapolate", "drrl-nominal", "drrl", "pmdc", "hold", "pd")
"""The controller churn: every predictor controller, and ``pd``, which diverges by design."""
DRAG_BOX_M = references.JUMPS_BOX_M
"""Where the dragged target stays (leader base frame): the ``jumps`` reference's box."""
DRAG_STEP_M = 0.05
"""A small drag moves the target at most this far, as a hand on the gizmo does between two
of its updates."""


@dataclass(frozen=True)
class SoakCfg:
    minutes: float = 20.0
    clients: int = 10
    streams: int = 2
    config_period_s: float = 2.0
    """One config change this often (every third one switches the controller)."""
    drag_period_s: float = 1.0
    jump_every: int = 6
    """Every this many drags, the target jumps to a point drawn anywhere in the box."""
    sample_s: float = 10.0
    request_timeout_s: float = 5.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (0.1 <= self.minutes <= 240):
            raise ValueError(f"soak minutes must be in [0.1, 240], got {self.minutes}")
        if not (1 <= self.clients <= 100 and 0 <= self.streams <= 20):
            raise ValueError("soak clients must be in [1, 100] and streams in [0, 20]")
        if not (self.sample_s >= 1 and self.config_period_s >= 0.1 and self.drag_period_s >= 0.1):
            raise ValueError("sample_s >= 1, config_period_s and drag_period_s >= 0.1 s")
        if self.jump_every < 1:
            raise ValueError(f"jump_every must be >= 1, got {self.jump_every}")


def tree_rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` and its descendants (Linux /proc), MB."""
    total, todo, seen = 0.0, [pid], set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += float(line.split()[1]) / 1024.0
            for task in Path(f"/proc/{p}/task").iterdir():
                kids = (task / "children").read_text().split()
                todo.extend(int(k) for k in kids)
        except (OSError, ValueError):
            continue
    return total


def growth_after_mb(samples: list[dict], after_s: float = 60.0) -> float:
    """Largest resident memory after ``after_s`` minus the first sample at or after it."""
    late = [s["rss_mb"] for s in samples if s["t_s"] >= after_s]
    return float(max(late) - late[0]) if late else 0.0


class _Soak:
    """One soak's clients over one ``httpx`` client, and what they count; every loop runs
    until ``end`` (the clients share the counters: one asyncio thread, no lock)."""

    def __init__(self, cfg: SoakCfg, base: str, pid: int, client):
        self.cfg, self.base, self.pid, self.client = cfg, base, pid, client
        self.rng = np.random.default_rng(cfg.seed)
        self.end = time.perf_counter() + 60.0 * cfg.minutes
        self.status: dict[str, int] = {}
        self.errors: list[str] = []
        self.samples: list[dict] = []
        self.resets: dict[str, int] = {}
        self.events: list[dict] = []
        self.config: dict = {}
        self.ws_msgs = 0
        self.controller = "extrapolate"

    def running(self) -> bool:
        return time.perf_counter() < self.end

    async def call(self, method: str, path: str, **kw):
        import httpx

        try:
            r = await self.client.request(method, self.base + path, **kw)
        except httpx.HTTPError as e:
            self.errors.append(f"{method} {path}: {type(e).__name__}")
            return None
        key = f"{r.status_code // 100}xx"
        self.status[key] = self.status.get(key, 0) + 1
        return r

    async def poller(self) -> None:
        while self.running():
            await self.call("GET", "/api/state")
            await asyncio.sleep(0.05)

    async def streamer(self) -> None:
        import websockets

        ws_url = self.base.replace("http://", "ws://") + "/api/stream"
        timeout = self.cfg.request_timeout_s
        while self.running():
            try:
                async with websockets.connect(ws_url, open_timeout=timeout) as ws:
                    while self.running():
                        await asyncio.wait_for(ws.recv(), timeout=timeout)
                        self.ws_msgs += 1
            except (OSError, asyncio.TimeoutError, websockets.WebSocketException) as e:
                self.errors.append(f"stream: {type(e).__name__}")

    async def churn(self) -> None:
        i = 0
        while self.running():
            if i % 3 == 2:
                self.controller = CONTROLLERS[(i // 3) % len(CONTROLLERS)]
                patch = {"controller": self.controller}
            else:
                patch = CONFIG_CYCLE[i % len(CONFIG_CYCLE)]
            r = await self.call("PUT", "/api/config", json=patch)
            if r is not None and r.status_code == 200:
                self.config = r.json()
            i += 1
            await asyncio.sleep(self.cfg.config_period_s)

    async def dragger(self) -> None:
        lo, hi = np.array(DRAG_BOX_M).T
        goal = 0.5 * (lo + hi)
        i = 0
        while self.running():
            i += 1
            if i % self.cfg.jump_every == 0:
                goal = self.rng.uniform(lo, hi)
            else:
                step = self.rng.uniform(-1, 1, 3) * DRAG_STEP_M / np.sqrt(3)
                goal = np.clip(goal + step, lo, hi)
            await self.call("POST", "/api/target", json={"position": goal.tolist()})
            await asyncio.sleep(self.cfg.drag_period_s)

    async def sampler(self) -> None:
        t0 = time.perf_counter()
        last = None
        prev_div = 0
        while self.running():
            r = await self.call("GET", "/api/metrics")
            if r is not None and r.status_code == 200:
                m = r.json()
                self._count_resets(m, m["divergences"] - prev_div, t0)
                prev_div = m["divergences"]
                now = time.perf_counter()
                rtf = None
                if last is not None and now > last[0]:
                    rtf = (m["t"] - last[1]) / (now - last[0])
                last = (now, m["t"])
                self.samples.append({"t_s": round(now - t0, 1),
                                     "rss_mb": round(tree_rss_mb(self.pid), 1),
                                     "rtf": None if rtf is None else round(rtf, 3),
                                     "divergences": m["divergences"]})  # fmt: skip
            await asyncio.sleep(self.cfg.sample_s)

    def _count_resets(self, m: dict, new: int, t0: float) -> None:
        """Resets since the last sample, on the controller of the latest divergence."""
        if new <= 0:
            return
        div = m.get("last_divergence") or {}
        who = div.get("controller", self.controller)
        self.resets[who] = self.resets.get(who, 0) + new
        if len(self.events) < 50:
            self.events.append({"t_s": round(time.perf_counter() - t0, 1), "controller": who,
                                "reason": div.get("reason"), "config": self.config})  # fmt: skip

    def report(self) -> dict:
        samples = self.samples
        rtfs = [s["rtf"] for s in samples if s["rtf"] is not None]
        return {
            "samples": samples,
            "rss_first_mb": samples[0]["rss_mb"] if samples else None,
            "rss_growth_after_1min_mb": growth_after_mb(samples),
            "rtf_min": min(rtfs) if rtfs else None,
            "rtf_mean": float(np.mean(rtfs)) if rtfs else None,
            "resets": self.resets,
            "reset_events": self.events,
            "status": self.status,
            "stream_messages": self.ws_msgs,
            "client_errors": self.errors[:20],
            "client_error_count": len(self.errors),
        }


async def _soak(cfg: SoakCfg, base: str, pid: int) -> dict:
    import httpx

    limits = httpx.Limits(max_connections=cfg.clients + 10)
    async with httpx.AsyncClient(timeout=cfg.request_timeout_s, limits=limits) as client:
        soak = _Soak(cfg, base, pid, client)
        await soak.call("PUT", "/api/config", json={"controller": soak.controller})
        await asyncio.gather(soak.sampler(), soak.churn(), soak.dragger(),
                             *[soak.poller() for _ in range(cfg.clients)],
                             *[soak.streamer() for _ in range(cfg.streams)])  # fmt: skip
    return soak.report()


def run_soak(cfg: SoakCfg) -> dict:
    """Start a server, drive it for ``cfg.minutes``, stop it; the report (``ok``: memory grew
    at most 50 MB after the first minute, no traceback, no 5xx, no reset but ``pd``'s)."""
    with served("extrapolate") as (base, proc, log):
        report = asyncio.run(_soak(cfg, base, proc.pid))
    report.update(cfg=asdict(cfg), server_tracebacks=server_tracebacks(log), server_log=log.name)
    report["ok"] = bool(
        report["rss_growth_after_1min_mb"] <= 50.0
        and report["server_tracebacks"] == 0
        and report["status"].get("5xx", 0) == 0
        and set(report["resets"]) <= {"pd"}
    )
    return report

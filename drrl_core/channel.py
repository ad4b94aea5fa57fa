"""The network between leader and agent: per-packet stochastic delays, loss, two receivers.

Time is quantised to control periods and every delay is rounded up, never down: a packet sent
at step k with delay d is usable from step k + ceil(d / period) (docs/benchmark.md). Two receiver
models:

- ``resample``: the paper's definition. At each step the agent holds the leader state of age
  omega_s(t), a fresh draw each step, so the age can go backwards.
- ``newest``: a packet network. Every packet sent each step gets its own delay, and the agent
  keeps the newest (latest sent) packet that has arrived.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from drrl_core.faults import FaultSchedule, parse_fault
from drrl_core.timing import CONTROL_PERIOD_S

RECEIVERS = ("resample", "newest")
MAX_TRACE_BYTES = 5_000_000
PAPER_DELAYS = {
    # DR-RL, Section "Experimental Results": the three state-delay settings (ms).
    "paper-low": ("uniform", (120.0, 160.0)),
    "paper-high": ("uniform", (200.0, 240.0)),
    "paper-var": ("uniform", (40.0, 240.0)),
}


class DelaySpecError(ValueError):
    """A delay specification or trace file that cannot be used."""


@dataclass(frozen=True)
class DelaySpec:
    """A per-packet delay distribution in milliseconds."""

    text: str
    kind: str  # "constant", "uniform", "normal" or "trace"
    params: tuple[float, ...] = ()
    trace_ms: tuple[float, ...] = ()

    def __str__(self) -> str:
        return self.text

    def sample_ms(self, rng: np.random.Generator, n: int, start: int = 0) -> np.ndarray:
        """``n`` delays; ``start`` is the packet index, used by traces (cycled in order)."""
        if self.kind == "constant":
            return np.full(n, self.params[0])
        if self.kind == "uniform":
            return rng.uniform(self.params[0], self.params[1], size=n)
        if self.kind == "normal":
            return np.maximum(rng.normal(self.params[0], self.params[1], size=n), 0.0)
        idx = (start + np.arange(n)) % len(self.trace_ms)
        return np.asarray(self.trace_ms)[idx]

    @property
    def max_ms(self) -> float:
        """An upper bound of the delays (for normal: mean + 6 std)."""
        if self.kind == "constant":
            return self.params[0]
        if self.kind == "uniform":
            return self.params[1]
        if self.kind == "normal":
            return self.params[0] + 6 * self.params[1]
        return max(self.trace_ms)

    @property
    def mean_ms(self) -> float:
        if self.kind == "uniform":
            return 0.5 * (self.params[0] + self.params[1])
        if self.kind == "trace":
            return float(np.mean(self.trace_ms))
        return self.params[0]

    def step_masses(self, period_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(steps j, P(delay rounds up to j periods)), as :func:`delay_steps` rounds: exact for
        constant, uniform and normal (clipped at 0 ms) delays, a trace's own frequencies."""
        dt_ms = period_s * 1000.0
        if self.kind == "trace":
            j, n = np.unique(delay_steps(np.asarray(self.trace_ms), period_s), return_counts=True)
            return j, n / n.sum()
        if self.kind == "constant" or (self.kind == "normal" and self.params[1] == 0.0):
            return delay_steps(np.array([self.params[0]]), period_s), np.ones(1)
        if self.kind == "uniform":
            lo, hi = self.params
            if hi == lo:
                return delay_steps(np.array([lo]), period_s), np.ones(1)
            j = np.arange(int(delay_steps(lo, period_s)), int(delay_steps(hi, period_s)) + 1)
            # A delay d rounds up to j periods for d in ((j - 1) T, j T].
            overlap = np.minimum(j * dt_ms, hi) - np.maximum((j - 1) * dt_ms, lo)
            return j, np.clip(overlap, 0.0, None) / (hi - lo)
        mean, std = self.params  # normal, clipped at 0: P(d <= 0) rounds to 0 periods

        def cdf(x_ms: np.ndarray) -> np.ndarray:
            return 0.5 * (1.0 + np.vectorize(math.erf)((x_ms - mean) / (std * math.sqrt(2.0))))

        j = np.arange(0, int(delay_steps(self.max_ms, period_s)) + 1)
        upper = cdf(j * dt_ms)
        lower = np.where(j == 0, 0.0, cdf((j - 1) * dt_ms))
        p = upper - lower
        return j, p / p.sum()


def _number(text: str, what: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DelaySpecError(
            f"delay spec {spec!r}: {what} must be a number, got {text!r}"
        ) from None
    if not math.isfinite(v):
        raise DelaySpecError(f"delay spec {spec!r}: {what} must be finite, got {text!r}")
    if v < 0:
        raise DelaySpecError(f"delay spec {spec!r}: {what} must not be negative, got {v:g}")
    return v


def read_trace(path: str | Path) -> tuple[float, ...]:
    """Per-packet delays in ms, one a line (or the first column of a CSV; a header is skipped)."""
    p = Path(path)
    if not p.is_file():
        raise DelaySpecError(f"delay trace file not found: {p}")
    if p.stat().st_size > MAX_TRACE_BYTES:
        raise DelaySpecError(f"delay trace {p} is larger than {MAX_TRACE_BYTES} bytes")
    out = []
    for lineno, line in enumerate(p.read_text(errors="replace").splitlines(), start=1):
        field = line.split(",")[0].strip()
        if not field or field.startswith("#"):
            continue
        try:
            v = float(field)
        except ValueError:
            if not out and lineno == 1:
                continue  # a header row
            raise DelaySpecError(f"{p}:{lineno}: not a delay in ms: {field!r}") from None
        if not math.isfinite(v) or v < 0:
            raise DelaySpecError(f"{p}:{lineno}: a delay must be finite and >= 0 ms, got {v}")
        out.append(v)
    if not out:
        raise DelaySpecError(f"delay trace {p} holds no delays")
    return tuple(out)


def parse_delay(spec: str | DelaySpec) -> DelaySpec:
    """``paper-low``, ``paper-high``, ``paper-var``, ``none``, ``constant:D``, ``uniform:LO:HI``,
    ``normal:MEAN:STD`` (clipped at 0) or ``trace:PATH``; times in ms. A spec already parsed
    is returned as it is (a trace file is read once, when the setting is made)."""
    if isinstance(spec, DelaySpec):
        return spec
    if not isinstance(spec, str):
        raise DelaySpecError(f"a delay spec must be a string, got {type(spec).__name__}")
    spec = spec.strip()
    if spec in PAPER_DELAYS:
        kind, params = PAPER_DELAYS[spec]
        return DelaySpec(spec, kind, params)
    if spec == "none":
        return DelaySpec(spec, "constant", (0.0,))
    name, _, rest = spec.partition(":")
    parts = rest.split(":") if rest else []
    if name == "constant" and len(parts) == 1:
        return DelaySpec(spec, "constant", (_number(parts[0], "D", spec),))
    if name == "uniform" and len(parts) == 2:
        lo, hi = _number(parts[0], "LO", spec), _number(parts[1], "HI", spec)
        if lo > hi:
            raise DelaySpecError(f"delay spec {spec!r}: LO ({lo:g}) must not exceed HI ({hi:g})")
        return DelaySpec(spec, "uniform", (lo, hi))
    if name == "normal" and len(parts) == 2:
        return DelaySpec(
            spec, "normal", (_number(parts[0], "MEAN", spec), _number(parts[1], "STD", spec))
        )
    if name == "trace" and rest:
        return DelaySpec(spec, "trace", trace_ms=read_trace(rest))
    raise DelaySpecError(
        f"unknown delay spec {spec!r}: use paper-low, paper-high, paper-var, none, constant:D, "
        "uniform:LO:HI, normal:MEAN:STD or trace:PATH (ms)"
    )


def delay_steps(delay_ms: np.ndarray | float, period_s: float) -> np.ndarray:
    """Round delays up to whole control periods (never down)."""
    # The small tolerance keeps 52.0 ms at 13 steps despite floating-point division.
    return np.ceil(np.asarray(delay_ms) / (period_s * 1000.0) - 1e-9).astype(np.int64)


RETUNABLE_FIELDS = ("delay", "loss", "receiver")
"""The network's conditions: the fields a running channel takes in place
(:meth:`StateChannel.retune`; :class:`~drrl_core.loop.LoopCfg` names them the same)."""


@dataclass(frozen=True)
class ChannelCfg:
    """The leader-to-agent state channel."""

    delay: DelaySpec | str = "paper-var"
    """Per-packet delay spec (see :func:`parse_delay`), kept parsed."""
    receiver: str = "resample"
    """``resample`` (the paper's) or ``newest`` (a packet network)."""
    loss: float = 0.0
    """Probability that a packet is lost."""
    period_s: float = CONTROL_PERIOD_S
    """Control period."""
    history_steps: int = 2048
    """Leader states kept for delayed delivery (8.2 s at 4 ms); older packets are dropped."""
    faults: tuple[str, ...] = ()
    """Network faults (:mod:`drrl_core.faults`): outage:T:D, burst:T:D:P, spike:P:MS."""

    def __post_init__(self) -> None:
        if self.receiver not in RECEIVERS:
            raise ValueError(f"receiver must be one of {RECEIVERS}, got {self.receiver!r}")
        if not (0.0 <= self.loss < 1.0) or not math.isfinite(self.loss):
            raise ValueError(f"loss must be a probability in [0, 1), got {self.loss}")
        if self.history_steps < 2:
            raise ValueError(f"history_steps must be >= 2, got {self.history_steps}")
        # Parsed once, when the setting is made: a bad spec is refused here, not mid-run.
        object.__setattr__(self, "delay", parse_delay(self.delay))
        for f in self.faults:
            parse_fault(f)


@dataclass
class Received:
    """What the agent holds at one step: a leader state and when it was sent."""

    q: np.ndarray
    qd: np.ndarray
    sent_step: int
    age_steps: int
    new: bool
    """True when this sample is not the one held at the previous step."""


class Packet(NamedTuple):
    """The packet of one step, for the playground's timeline (it changes nothing). Under
    ``newest`` it is the packet sent at this step; under ``resample``, the draw of this step:
    the state sent ``delay`` steps ago, arriving now."""

    sent_step: int
    arrival_step: int
    """The step from which it is usable (under ``newest`` possibly in the future)."""
    lost: bool
    """Lost (or blocked by an outage): it never arrives."""


class StateChannel:
    """Delivers delayed leader states to the agent. Deterministic for a seed."""

    _BLOCK = 4096

    def __init__(self, cfg: ChannelCfg, dim: int = 7):
        self.cfg = cfg
        self.spec: DelaySpec = cfg.delay
        self.faults = FaultSchedule(cfg.faults, cfg.period_s)
        self.dim = dim
        self.step_index = 0
        self.reset(np.zeros(dim), seed=0)

    def reset(self, q0: np.ndarray, seed: int, qd0: np.ndarray | None = None) -> None:
        """Pre-fill the history with the start state (sent at every step before 0)."""
        n = self.cfg.history_steps
        self.rng = np.random.default_rng([seed, 0xDE1A])
        self.faults.reset(seed)
        self._q = np.tile(np.asarray(q0, float), (n, 1))
        qd0 = np.zeros(self.dim) if qd0 is None else np.asarray(qd0, float)
        self._qd = np.tile(qd0, (n, 1))
        self._arrivals = np.full(n, -(10**9), dtype=np.int64)  # newest sent step per slot
        self._held = -1  # the start state counts as sent at step -1
        self._packet = 0
        self._draws = np.empty(0)
        self._lost = np.empty(0, dtype=bool)
        self._draw_pos = 0
        self.step_index = 0
        self.last_packet: Packet | None = None

    def retune(self, cfg: ChannelCfg) -> None:
        """New network conditions mid-run: the packets sent from the next step on follow
        ``cfg``'s delay, loss and receiver; under ``newest`` the ones in flight keep their
        arrival while the receiver stays (a switch of receiver carries none over). The
        agent's held sample stays. Only :data:`RETUNABLE_FIELDS` may change (``ValueError``)."""
        kept = replace(cfg, **{f: getattr(self.cfg, f) for f in RETUNABLE_FIELDS})
        if kept != self.cfg:
            bad = [
                f.name for f in fields(cfg) if getattr(kept, f.name) != getattr(self.cfg, f.name)
            ]
            raise ValueError(f"a retune changes {RETUNABLE_FIELDS} only, not {', '.join(bad)}")
        if cfg.receiver != self.cfg.receiver:
            self._arrivals[:] = -(10**9)
        if cfg.delay != self.spec:
            self._packet = 0  # a delay trace starts from its first packet, as on a reset
        self.cfg, self.spec = cfg, cfg.delay
        self._draw_pos = len(self._draws)  # the next packet draws from the new conditions

    def _next_draw(self) -> tuple[int, bool]:
        if self._draw_pos >= len(self._draws):
            ms = self.spec.sample_ms(self.rng, self._BLOCK, start=self._packet)
            self._draws = delay_steps(ms, self.cfg.period_s)
            self._lost = self.rng.random(self._BLOCK) < self.cfg.loss
            self._draw_pos = 0
        i = self._draw_pos
        self._draw_pos += 1
        self._packet += 1
        return int(self._draws[i]), bool(self._lost[i])

    def step(self, q: np.ndarray, qd: np.ndarray) -> Received:
        """Send the leader state of this step and return what the agent holds now."""
        k = self.step_index
        n = self.cfg.history_steps
        self._q[k % n] = q
        self._qd[k % n] = qd
        delay, lost = self._next_draw()
        faults = self.faults
        if faults:
            delay += int(delay_steps(faults.extra_delay_ms(), self.cfg.period_s))
            lost = faults.lost(k) or lost
        prev = self._held
        if self.cfg.receiver == "resample":
            # The paper's omega_s(t): a fresh age each step; a lost draw keeps the old sample.
            sent = k - min(delay, n - 1)
            lost = lost or bool(faults and faults.blocked(k))
            if not lost:
                self._held = max(sent, -1)
            self.last_packet = Packet(sent, k, lost)
        else:
            if faults and faults.blocked(k + delay):
                lost = True  # it would arrive during an outage
            lost = lost or delay >= n  # beyond the kept history: never delivered
            if not lost:
                slot = (k + delay) % n
                self._arrivals[slot] = max(self._arrivals[slot], k)
            self.last_packet = Packet(k, k + delay, lost)
            arrived = self._arrivals[k % n]
            self._arrivals[k % n] = -(10**9)
            if arrived > self._held:
                self._held = int(arrived)
        self.step_index = k + 1
        # A sample older than the kept history was overwritten: hold the oldest kept. Slots
        # of steps before 0 still hold the pre-filled start state until they are reused.
        j = max(self._held, k - n + 1)
        qj, qdj = self._q[j % n], self._qd[j % n]
        return Received(qj.copy(), qdj.copy(), j, k - j, j != prev)


class DelayLine:
    """A constant delay of ``steps`` control periods (observation and action channels)."""

    def __init__(self, steps: int, initial: np.ndarray):
        if steps < 0:
            raise ValueError(f"a delay line needs steps >= 0, got {steps}")
        self.steps = steps
        self.reset(initial)

    def reset(self, initial: np.ndarray) -> None:
        self._buf = np.tile(np.asarray(initial, float), (self.steps + 1, 1))
        self._i = 0

    def push(self, x: np.ndarray) -> np.ndarray:
        """Insert this step's value and return the one pushed ``steps`` steps ago."""
        n = self.steps + 1
        self._buf[self._i % n] = x
        out = self._buf[(self._i + 1) % n].copy() if self.steps else self._buf[self._i % n].copy()
        self._i += 1
        return out

"""Network faults in the leader-to-agent channel: outages, loss bursts and delay spikes.

- ``outage:T:D``: no packet gets through from t = T s for D s (nothing is delivered while the
  outage lasts; packets that would arrive in it are gone).
- ``burst:T:D:P``: each packet sent in [T, T + D) s is lost with probability P.
- ``spike:P:MS``: a fraction P of all packets is delayed by an extra MS milliseconds.

Faults draw from their own random stream, so adding one never changes the channel's delay
draws: a faulted and a clean run differ only where the fault acts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_FAULT_S = 3600.0


class FaultSpecError(ValueError):
    """A fault specification that cannot be used."""


@dataclass(frozen=True)
class Fault:
    kind: str  # "outage", "burst" or "spike"
    start_s: float = 0.0
    duration_s: float = math.inf
    prob: float = 1.0
    extra_ms: float = 0.0

    @property
    def window_s(self) -> tuple[float, float] | None:
        """The time window of an outage or burst (a spike has none)."""
        if self.kind == "spike":
            return None
        return (self.start_s, self.start_s + self.duration_s)


def _num(text: str, what: str, spec: str, lo: float = 0.0, hi: float = MAX_FAULT_S) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FaultSpecError(f"fault {spec!r}: {what} must be a number, got {text!r}") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise FaultSpecError(f"fault {spec!r}: {what} must be in [{lo:g}, {hi:g}], got {text}")
    return v


def parse_fault(spec: str) -> Fault:
    name, _, rest = spec.strip().partition(":")
    parts = rest.split(":") if rest else []
    if name == "outage" and len(parts) == 2:
        return Fault("outage", _num(parts[0], "T", spec), _num(parts[1], "D", spec))
    if name == "burst" and len(parts) == 3:
        return Fault("burst", _num(parts[0], "T", spec), _num(parts[1], "D", spec),
                     prob=_num(parts[2], "P", spec, hi=1.0))  # fmt: skip
    if name == "spike" and len(parts) == 2:
        return Fault("spike", prob=_num(parts[0], "P", spec, hi=1.0),
                     extra_ms=_num(parts[1], "MS", spec, hi=60_000.0))  # fmt: skip
    raise FaultSpecError(
        f"unknown fault {spec!r}: use outage:T:D, burst:T:D:P or spike:P:MS (s, ms)"
    )


class FaultSchedule:
    """Per-step decisions of a set of faults, deterministic for a seed."""

    def __init__(self, specs: tuple[str, ...], period_s: float):
        self.faults = tuple(parse_fault(s) for s in specs)
        self._configured = len(self.faults)
        self.period_s = period_s
        self.rng = np.random.default_rng(0)

    def add(self, fault: Fault) -> None:
        """A fault injected while the loop runs (the playground's buttons); its times are the
        loop's, like a configured fault's."""
        self.faults = (*self.faults, fault)

    def clear_added(self) -> None:
        """Drop every injected fault; the configured ones stay."""
        self.faults = self.faults[: self._configured]

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng([seed, 0xFA17])

    def __bool__(self) -> bool:
        return bool(self.faults)

    def _in(self, f: Fault, step: int) -> bool:
        t = step * self.period_s
        return f.start_s <= t < f.start_s + f.duration_s

    def blocked(self, step: int) -> bool:
        """Nothing is delivered at ``step`` (an outage)."""
        return any(f.kind == "outage" and self._in(f, step) for f in self.faults)

    def lost(self, sent_step: int) -> bool:
        """A loss burst takes the packet sent at ``sent_step``."""
        return any(
            f.kind == "burst" and self._in(f, sent_step) and self.rng.random() < f.prob
            for f in self.faults
        )

    def extra_delay_ms(self) -> float:
        """The extra delay a spike adds to the next packet."""
        return sum(
            f.extra_ms for f in self.faults if f.kind == "spike" and self.rng.random() < f.prob
        )

    def active(self, step: int) -> bool:
        """A fault acts at ``step``: inside an outage's or a burst's window, or a spike (which
        acts until cleared). Draws nothing: the charts' marks, not a decision."""
        return any(f.kind == "spike" or self._in(f, step) for f in self.faults)

    def windows_s(self) -> list[tuple[float, float]]:
        return [w for f in self.faults if (w := f.window_s) is not None]


def recovery_time_s(
    error_m: np.ndarray, period_s: float, windows: list[tuple[float, float]],
    hold_s: float = 0.5, floor_m: float = 0.005,
) -> float | None:  # fmt: skip
    """Seconds after the last fault window ends until the error is back: it stays below
    max(2 x the mean error of the 2 s before the first fault, ``floor_m``) for ``hold_s``.
    None when there is no window, or when it never comes back within the trial."""
    if not windows:
        return None
    e = np.asarray(error_m)
    start = int(min(w[0] for w in windows) / period_s)
    end = int(math.ceil(max(w[1] for w in windows) / period_s))
    before = e[max(0, start - int(2.0 / period_s)) : start]
    base = float(before.mean()) if before.size else floor_m
    ok = e <= max(2.0 * base, floor_m)
    need = max(1, int(round(hold_s / period_s)))
    run = 0
    for k in range(min(end, len(e)), len(e)):
        run = run + 1 if ok[k] else 0
        if run >= need:
            return (k - need + 1 - end) * period_s if k - need + 1 > end else 0.0
    return None

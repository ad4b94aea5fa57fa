"""What the user can change while the playground runs: a :class:`LoopCfg` plus the live-only
settings (controller, leader mode, speed).

The GUI and ``PUT /api/config`` both change it through :meth:`LiveCfg.patched`, where the
rules that combine fields live (the API's pydantic models check each field's type and range
only), so both answer the same message for the same mistake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from drrl_core.channel import PAPER_DELAYS, DelaySpec
from drrl_core.controllers import get_spec
from drrl_core.controllers.weights import split_shipped
from drrl_core.loop import LoopCfg
from drrl_core.operator import LEADER_MODES

DELAY_PRESETS = (*PAPER_DELAYS, "none")
PLANT_PRESETS = ("nominal", "sim2real", "payload:0.5", "payload:1", "mass:1.2", "friction:2",
                 "torque-lag:5", "sim2real-hard", "tilt:3", "links:0.2:1", "gaz-friction",
                 "ripple:0.3:32", "pickup:1:20")  # fmt: skip
"""The follower plants the GUI offers by name (the mismatch table's, then the room table's:
the kinds no column of the adaptive cancel spans); any other spec shows as ``custom``."""
"""The delay specs the GUI offers by name; any other spec shows as ``custom``."""
MAX_DELAY_MS = 1000.0
"""The largest state delay the playground allows (LoopCfg's bound of the other two)."""
SPEED_RANGE = (0.05, 3.0)
SIM_SPEED_RANGE = (0.1, 1.0)
"""Slow motion: simulated seconds per wall second (the loop never runs faster than real
time, so 1 is the top)."""
NATURAL_FREQ_RANGE_RAD_S = (1.0, 100.0)
"""Gains of the nominal law, Kp = w^2 and Kd = 2w: at 4 ms a much stiffer law than 100 rad/s
only shows resets."""

LOOP_PATCH_FIELDS = ("delay", "obs_delay_ms", "action_delay_ms", "loss", "receiver",
                     "follower_predictor", "natural_freq_rad_s", "plant")  # fmt: skip
"""The fields of :class:`LoopCfg` a patch may change (not the period, physics or faults)."""
LIVE_FIELDS = ("controller", "leader_mode", "speed", "sim_speed", "compare")
PATCH_FIELDS = (*LIVE_FIELDS, *LOOP_PATCH_FIELDS, "state_delay_ms")
WINDOW_PX_RANGE = (200, 10_000)
"""The browser window sizes the view's ``window_px`` accepts (px, each side)."""


def delay_range_ms(spec: DelaySpec) -> tuple[float, float] | None:
    """[min, max] of a constant or uniform delay; None for other kinds."""
    if spec.kind == "constant":
        return (spec.params[0], spec.params[0])
    if spec.kind == "uniform":
        return (spec.params[0], spec.params[1])
    return None


def uniform_delay_spec(state_delay_ms) -> str:
    """``state_delay_ms`` = [min, max] as a delay spec: ``uniform:min:max``, or ``none``."""
    try:
        lo, hi = (float(v) for v in state_delay_ms)
    except (TypeError, ValueError):
        raise ValueError(
            f"state_delay_ms must be [min, max] in ms, got {state_delay_ms!r}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"state_delay_ms must be finite, got {[lo, hi]}")
    if lo < 0:
        raise ValueError(f"state_delay_ms min must not be negative, got {lo:g}")
    if lo > hi:
        raise ValueError(f"state_delay_ms min ({lo:g}) must not exceed max ({hi:g})")
    if hi > MAX_DELAY_MS:
        raise ValueError(f"state_delay_ms max must be at most {MAX_DELAY_MS:g}, got {hi:g}")
    return "none" if hi == 0 else f"uniform:{lo:g}:{hi:g}"


def _check_controller(name: str) -> None:
    """A registered controller, or a learned one's twin on the shipped weights
    (``drrl@shipped``: beside ``drrl serve --weights DIR``'s, for an A/B)."""
    base, on_shipped = split_shipped(name)
    spec = get_spec(base)
    if on_shipped and not spec.weights:
        raise ValueError(f"{name!r}: {base!r} loads no weights file, so it has no shipped twin")


@dataclass(frozen=True)
class LiveCfg:
    """The playground's running setting (GUI and ``PUT /api/config``)."""

    loop: LoopCfg = field(default_factory=LoopCfg)
    """The loop's setting, as ``drrl eval`` takes it (delays, channel, gains, predictor)."""
    controller: str = "extrapolate"
    """A registered controller. Not ``pd``: without the follower-side predictor the follower
    diverges within seconds (docs/benchmark.md), and the playground would only show resets."""
    leader_mode: str = "lissajous"
    """``drag`` (follow the gizmo / ``POST /api/target``) or an autopilot path."""
    speed: float = 1.0
    """Autopilot speed factor (1 = the path's own timing)."""
    sim_speed: float = 1.0
    """Slow motion: the whole simulation at this fraction of real time (the leader's path
    speed apart), so that a class can watch a re-anchor happen."""
    compare: str | None = None
    """A second controller driving a second follower on the same packet stream (A/B), or
    None; changing it leaves the main follower as it is."""

    def __post_init__(self) -> None:
        if not isinstance(self.loop, LoopCfg):
            raise ValueError(f"loop must be a LoopCfg, got {type(self.loop).__name__}")
        _check_controller(self.controller)  # names the unknown and the registered ones
        if self.compare is not None:
            try:
                _check_controller(self.compare)
            except ValueError as e:
                raise ValueError(f"compare: {e}") from None
        if self.leader_mode not in LEADER_MODES:
            raise ValueError(f"leader_mode must be one of {LEADER_MODES}, got {self.leader_mode!r}")
        if not (math.isfinite(self.speed) and SPEED_RANGE[0] <= self.speed <= SPEED_RANGE[1]):
            raise ValueError(
                f"speed must be in [{SPEED_RANGE[0]}, {SPEED_RANGE[1]}], got {self.speed}"
            )
        lo, hi = SIM_SPEED_RANGE
        if not (math.isfinite(self.sim_speed) and lo <= self.sim_speed <= hi):
            raise ValueError(f"sim_speed must be in [{lo:g}, {hi:g}], got {self.sim_speed}")
        lo, hi = NATURAL_FREQ_RANGE_RAD_S
        w = self.loop.natural_freq_rad_s
        if not (math.isfinite(w) and lo <= w <= hi):
            raise ValueError(f"natural_freq_rad_s must be in [{lo:g}, {hi:g}] rad/s, got {w}")
        d = self.loop.delay
        if d.max_ms > MAX_DELAY_MS:
            raise ValueError(f"state delay may reach {d.max_ms:g} ms; the playground allows up to "
                             f"{MAX_DELAY_MS:g} ms")  # fmt: skip

    @property
    def state_delay_ms(self) -> tuple[float, float] | None:
        return delay_range_ms(self.loop.delay)

    @property
    def delay_preset(self) -> str:
        text = self.loop.delay.text
        return text if text in DELAY_PRESETS else "custom"

    @property
    def plant_preset(self) -> str:
        text = self.loop.plant.text
        return text if text in PLANT_PRESETS else "custom"

    def patched(self, patch: dict) -> LiveCfg:
        """A new, fully validated config with ``patch`` applied (raises ``ValueError``).

        ``patch`` holds the API's flat fields (:data:`PATCH_FIELDS`); ``state_delay_ms`` =
        [min, max] is shorthand for ``delay = "uniform:min:max"``.
        """
        patch = dict(patch)
        unknown = sorted(set(patch) - set(PATCH_FIELDS))
        if unknown:
            raise ValueError(f"unknown config field(s): {', '.join(unknown)}")
        if "state_delay_ms" in patch:
            if "delay" in patch:
                raise ValueError("give either delay or state_delay_ms, not both")
            patch["delay"] = uniform_delay_spec(patch.pop("state_delay_ms"))
        loop_patch = {k: patch.pop(k) for k in LOOP_PATCH_FIELDS if k in patch}
        try:
            loop = replace(self.loop, **loop_patch) if loop_patch else self.loop
            return replace(self, loop=loop, **patch)
        except TypeError as e:  # a value of the wrong type, from a caller other than the API
            raise ValueError(f"bad config value: {e}") from None

    def needs_new_loop(self, old: LiveCfg) -> bool:
        """Whether going from ``old`` to this config needs a new loop (controller, gains, the
        observation and action delays, plant); the network's delay, loss and receiver
        (:meth:`TeleopLoop.retune`), the leader's mode and speed and the slow motion change
        in place."""
        return self.controller != old.controller or not old.loop.retunable_to(self.loop)

    def to_dict(self) -> dict:
        """The flat JSON of ``GET /api/config`` (without ``paused``, the runner's)."""
        loop = self.loop.to_dict()
        out = {k: getattr(self, k) for k in LIVE_FIELDS}
        out.update({k: loop[k] for k in LOOP_PATCH_FIELDS})
        out["faults"] = loop["faults"]
        out["state_delay_ms"] = self.state_delay_ms
        out["delay_preset"] = self.delay_preset
        return out

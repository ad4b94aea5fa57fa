"""The operator's side of the loop: where the leader's tool may be asked to go, and how a
live target moves.

One workspace module for two users: the IK refuses a reference the arm cannot reach before
solving it (:func:`check_reachable`), and the playground refuses or clamps a live target
(:func:`check_target`, :func:`clamp_target`) that :class:`TargetGenerator` then approaches at
a bounded speed. No web code here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from drrl_core import panda, references
from drrl_core.references import ReferenceError

LEADER_MODES = ("drag", "lissajous", "figure8", "circle")
"""``drag`` follows a point the user moves; the others are autopilot paths."""
TARGET_LIMITS = references.MotionLimits()
"""How fast the leader's target moves toward a dragged or newly chosen point (the speed times
the speed factor above 1, the acceleration times its square): a jump of the gizmo becomes a
bounded-acceleration reach, never a velocity step (the ``jumps`` reference rides the same
limits)."""
START_TARGET_M = (0.4, 0.2, 0.4)
"""Where the leader starts: the evaluation Lissajous at s = 0 (docs/benchmark.md)."""
EASE_IN_S = 1.0
"""An autopilot path's speed eases in over 1 s (smoothstep) after a start or a mode change,
so the leader never starts with a velocity step."""

# -- workspace (leader base frame) -----------------------------------------------------------
#
# Two questions, two answers:
# - WRIST_REACH_M: can any configuration reach the point at all? The flange (wrist) point of a
#   tool pointing down must lie within the arm's conservative reach of the shoulder (the joint
#   2 axis). Used by the IK to refuse a reference before solving it; the IK's own tolerance
#   check catches the rest.
# - The live workspace (check_target, clamp_target): where the playground's target may be,
#   the TCP points the tool-down IK reaches from any other of them without touching a joint
#   limit (tests/test_operator.py samples its boundary): in front of the base
#   (x >= FRONT_X_M; behind it joint 1 winds towards its stops), outside a radius about the
#   base axis that grows near the floor (min_radius_m: there joint 4 folds to its stop), the
#   wrist within WORKSPACE_WRIST_M of the shoulder (beyond it joint 4 straightens to its stop,
#   and a target the arm cannot reach made the leader jump between two poses at their limits,
#   the follower reset twice a second) and z within Z_RANGE_M. A dragged target never leaves
#   the leader lagging or twisting at the edge of its reach.
SHOULDER_M = np.array([0.0, 0.0, 0.333])
SHOULDER_M.setflags(write=False)
WRIST_ABOVE_TCP_M = 0.107 + panda.TCP_OFFSET_M
"""Height of the flange above the TCP when the tool points down."""
WRIST_REACH_M = 0.86
Z_RANGE_M = (0.05, 0.8)
FRONT_X_M = 0.1
"""The workspace lies in front of the base: x at least this."""
MIN_RADIUS_M = 0.2
"""The least distance from the base axis, from LOW_Z_M up."""
LOW_Z_M = 0.4
MIN_RADIUS_SLOPE = 0.6
"""Below LOW_Z_M the least radius grows by this per metre lower (0.41 m at the floor's
0.05 m): the arm folded over its base runs joint 4 into its stop."""
WORKSPACE_WRIST_M = 0.72
"""The wrist (flange) point's greatest distance from the shoulder in the live workspace."""
CLAMP_MARGIN_M = 1e-4
"""A clamped target lies this far inside every bound: rounding never takes it out."""


class WorkspaceError(ValueError):
    """A target position outside the leader's workspace."""


def check_reachable(t_s: np.ndarray, x_m: np.ndarray) -> None:
    """Refuse reference points (rows of ``x_m`` at times ``t_s``) that no configuration
    reaches, before running IK over them: raises ``ReferenceError`` naming the first."""
    wrist = x_m + np.array([0.0, 0.0, WRIST_ABOVE_TCP_M])
    far = np.linalg.norm(wrist - SHOULDER_M, axis=1) > WRIST_REACH_M
    low = x_m[:, 2] < 0.0
    bad = np.nonzero(far | low)[0]
    if bad.size:
        i = int(bad[0])
        p = np.array2string(x_m[i], precision=3, separator=", ")
        why = "below the base plane" if low[i] else "beyond the arm's reach"
        raise ReferenceError(f"reference unreachable at t={t_s[i]:.3f} s: point {p} m is {why}")


def min_radius_m(z_m: float) -> float:
    """The live workspace's least distance from the base axis at height ``z_m``."""
    return MIN_RADIUS_M + MIN_RADIUS_SLOPE * max(0.0, LOW_Z_M - z_m)


def _wrist_distance_m(p: np.ndarray) -> float:
    return float(np.linalg.norm(p + np.array([0.0, 0.0, WRIST_ABOVE_TCP_M]) - SHOULDER_M))


def workspace_violation(p: np.ndarray, margin_m: float = 0.0) -> str:
    """Why the point ``p`` (finite, shape (3,)) lies outside the live workspace shrunk by
    ``margin_m`` ("" inside)."""
    lo, hi = Z_RANGE_M
    if not (lo + margin_m <= p[2] <= hi - margin_m):
        return f"target z = {p[2]:.3f} m is outside the workspace [{lo}, {hi}] m"
    r, r_min = float(np.hypot(p[0], p[1])), min_radius_m(float(p[2]))
    if r < r_min + margin_m:
        return (f"target is {r:.3f} m from the base axis; at z = {p[2]:.2f} m the workspace "
                f"starts at {r_min:.2f} m")  # fmt: skip
    if p[0] < FRONT_X_M + margin_m:
        return (f"target x = {p[0]:.3f} m is behind the workspace's front (x >= {FRONT_X_M} m: "
                "the leader works in front of its base)")  # fmt: skip
    d = _wrist_distance_m(p)
    if d > WORKSPACE_WRIST_M - margin_m:
        return (f"target is beyond the workspace's reach: its wrist would be {d:.3f} m from "
                f"the shoulder, at most {WORKSPACE_WRIST_M} m")  # fmt: skip
    return ""


def check_target(position_m) -> np.ndarray:
    """The target as an array, or :class:`WorkspaceError` naming the limit it breaks."""
    p = np.asarray(position_m, dtype=float)
    if p.shape != (3,):
        raise WorkspaceError(f"target position must be [x, y, z] in m, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise WorkspaceError(f"target position must be finite, got {p.tolist()}")
    why = workspace_violation(p)
    if why:
        raise WorkspaceError(why)
    return p


def clamp_target(position_m) -> np.ndarray:
    """A point of the workspace near ``position_m``, the point itself when inside (for the
    gizmo, which must never be refused): each bound in turn, :data:`CLAMP_MARGIN_M` inside
    it, and where the bounds undo each other, the last point inside on the way from
    :data:`START_TARGET_M` (a clamped point always passes :func:`check_target`)."""
    p = np.array(position_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(p)):
        return np.array(START_TARGET_M)
    if not workspace_violation(p):
        return p
    m = CLAMP_MARGIN_M
    c = SHOULDER_M - np.array([0.0, 0.0, WRIST_ABOVE_TCP_M])  # the wrist ball's centre
    for _ in range(8):
        p[2] = min(max(p[2], Z_RANGE_M[0] + m), Z_RANGE_M[1] - m)
        p[0] = max(p[0], FRONT_X_M + m)
        r, r_min = float(np.hypot(p[0], p[1])), min_radius_m(float(p[2])) + m
        if r < r_min:  # out from the base axis (p[0] > 0 here: r > 0)
            p[:2] *= r_min / r
        d = float(np.linalg.norm(p - c))
        if d > WORKSPACE_WRIST_M - m:
            p = c + (p - c) * ((WORKSPACE_WRIST_M - m) / d)
        if not workspace_violation(p, m / 2):
            return p
    # Bisect on the segment from the start (inside) to p for the last point inside.
    a, b = np.array(START_TARGET_M), p
    for _ in range(40):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if not workspace_violation(mid, m / 2) else (a, mid)
    return a


def autopilot_paths() -> dict[str, Callable[[float], np.ndarray]]:
    """Every leader mode but ``drag``, as a position of the path parameter s."""
    # Reference.path takes s directly: the generator integrates s itself so that a speed
    # change or a loop rebuild never makes the path jump.
    return {
        "lissajous": references.lissajous().path,
        "figure8": references.figure8(np.random.default_rng(0)).path,
        "circle": references.circle(0.15, 0.25).path,
    }


DRAG_TURN_RAD_S = 1.5
"""A dragged target's greatest turn rate about the base axis (joint 1's limit is 2.175
rad/s; the hand's drags of drrl_core.hand turn at up to 1.3)."""
AROUND_BASE_M = 0.15
"""How far outside the least radius a reach across the front of the base passes."""
_ALONG = np.linspace(0.0, 1.0, 17)[:, None]


def around_the_base(pos_m: np.ndarray, goal_m: np.ndarray) -> np.ndarray:
    """Where a reach from ``pos_m`` to ``goal_m`` heads now: the goal itself, or, where the
    straight line between them passes closer to the base axis than the workspace allows (a
    jump from one side of the base to the other), a waypoint beside the base: the line's
    deepest point pushed out to :data:`AROUND_BASE_M` beyond the least radius. The workspace
    is not convex about its base; the reach goes around it."""
    seg = pos_m + _ALONG * (goal_m - pos_m)
    r = np.hypot(seg[:, 0], seg[:, 1])
    r_min = MIN_RADIUS_M + MIN_RADIUS_SLOPE * np.maximum(0.0, LOW_Z_M - seg[:, 2])
    i = int(np.argmin(r - r_min))
    if r[i] >= r_min[i]:
        return goal_m
    via = seg[i].copy()
    ux, uy = (via[0] / r[i], via[1] / r[i]) if r[i] > 1e-9 else (1.0, 0.0)
    if ux < 0.0:  # in front of the base
        ux, uy = 0.0, 1.0 if uy >= 0 else -1.0
    via[:2] = np.array([ux, uy]) * (r_min[i] + AROUND_BASE_M)
    return via


class TargetGenerator:
    """The leader's TCP target as a function of loop time (the ``target_fn`` of LiveLeader).

    Dragged point or autopilot path, approached within :data:`TARGET_LIMITS` (an autopilot
    path's own velocity is fed forward, so a path within the limits is followed exactly).
    Switching to ``drag`` keeps the target where it is. Loop time going backwards
    (a loop reset or rebuild) restarts its clock and keeps the current position, so the leader
    restarts where it was.
    """

    def __init__(self, start_m=START_TARGET_M, mode: str = "lissajous", speed: float = 1.0):
        self.goal_m = np.array(start_m, dtype=float)
        self._mode = mode
        self.speed = speed
        self._pos = np.array(start_m, dtype=float)
        self._vel = np.zeros(3)
        self._goal_prev: np.ndarray | None = None
        self._last_t = 0.0
        self._phase_s = 0.0
        self._ease_s = 0.0
        self._paths = autopilot_paths()

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, mode: str) -> None:
        if mode != self._mode:
            self._ease_s = 0.0
            self._goal_prev = None
            if mode == "drag":
                self.goal_m = self._pos.copy()
        self._mode = mode

    @property
    def position_m(self) -> np.ndarray:
        return self._pos.copy()

    def __call__(self, t_s: float) -> np.ndarray:
        dt = float(t_s) - self._last_t
        self._last_t = float(t_s)
        if dt <= 0:
            self._ease_s = 0.0
            self._vel = np.zeros(3)
            self._goal_prev = None
            return self._pos.copy()
        if self._mode == "drag":
            goal = around_the_base(self._pos, self.goal_m)
        else:
            self._ease_s += dt
            u = min(1.0, self._ease_s / EASE_IN_S)
            self._phase_s += self.speed * dt * (3 * u**2 - 2 * u**3)
            goal = np.asarray(self._paths[self._mode](self._phase_s), dtype=float)
        prev = goal if self._goal_prev is None else self._goal_prev
        goal_vel = (goal - prev) / dt if self._mode != "drag" else np.zeros(3)
        self._goal_prev = goal.copy()
        f = max(1.0, self.speed)
        limits = references.MotionLimits(
            TARGET_LIMITS.speed_m_s * f, TARGET_LIMITS.accel_m_s2 * f * f
        )
        pos, vel = limits.step(self._pos, self._vel, goal, goal_vel, dt)
        if self._mode == "drag":
            pos, vel = self._slow_about_the_axis(pos, vel, limits.accel_m_s2 * dt, dt)
        self._pos, self._vel = pos, vel
        return self._pos.copy()

    def _slow_about_the_axis(self, pos, vel, dv_max: float, dt: float):
        """A dragged target turns about the base axis at most :data:`DRAG_TURN_RAD_S`: its
        velocity's tangential part is cut toward that, within the acceleration bound (a
        pull around the base near its axis asked joint 1 for more than its speed limit, and
        the follower fell behind it until it left its joint limits)."""
        r2 = float(pos[0] ** 2 + pos[1] ** 2)
        if r2 < 1e-12:
            return pos, vel
        turn = float(pos[0] * vel[1] - pos[1] * vel[0]) / r2
        if abs(turn) <= DRAG_TURN_RAD_S:
            return pos, vel
        tangent = np.array([-pos[1], pos[0], 0.0]) / np.sqrt(r2)
        want = vel - tangent * (turn - np.copysign(DRAG_TURN_RAD_S, turn)) * np.sqrt(r2)
        dv = want - self._vel
        n = float(np.linalg.norm(dv))
        if n > dv_max:
            dv *= dv_max / n
        vel = self._vel + dv
        return self._pos + vel * dt, vel

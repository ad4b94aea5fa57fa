"""The 3D view's pure parts: the scene model, where each arm stands, colours, trails and the
readout text. No viser handles here, so all of it runs (and is tested) without a server."""

from __future__ import annotations

import mujoco
import numpy as np

from drrl_core import panda
from drrl_core.channel import PAPER_DELAYS

SEPARATION_M = 1.0
"""Distance between the two bases when side by side (leader at +y, follower at -y)."""
LEADER_RGBA = (0.93, 0.50, 0.47, 1.0)
FOLLOWER_RGBA = (0.50, 0.64, 0.97, 1.0)
LEADER_TRAIL_RGB = (220, 30, 30)
FOLLOWER_TRAIL_RGB = (30, 80, 230)
SAMPLE_RGB = (255, 150, 0)
ESTIMATE_RGB = (20, 190, 90)
COMPARE_RGB = (170, 60, 230)
"""The compare follower (A/B): its arm, trail and error curve."""
GHOSTS = ("compare", "sample", "estimate")
"""The wireframe arms (ghosts), in batch order: the compare follower (on the follower's
base), the agent's delayed sample and its estimate (on the leader's base)."""
GHOST_RGB = {"compare": COMPARE_RGB, "sample": SAMPLE_RGB, "estimate": ESTIMATE_RGB}
GHOST_OPACITY = 1.0
"""Opaque lines: the robot inside shows between them (filled translucent arms blurred
orange over the red leader into yellow, purple over the blue follower)."""
GHOST_INFLATE = 1.08
"""Each ghost link a little larger than the robot's own: a right belief rings the leader in
its colour instead of hiding in its surface."""
GHOST_CAGE_POINTS = 12
"""Vertices of each link's cage (20 faces): the link's shape at a glance, lines sparse
enough to see the robot through."""
GHOST_BODIES = ("link0", *(f"link{i}" for i in range(1, panda.NUM_JOINTS + 1)), "hand")


def scene_model() -> mujoco.MjModel:
    """``panda.scene_spec`` with a slide joint under each base (so that the overlay toggle
    can move the arms; mjviser draws bodies welded to the world once, never again) and the
    leader and follower tinted apart."""
    spec = panda.scene_spec(SEPARATION_M)
    for base in ("leader_base", "follower_base"):
        spec.body(base).add_joint(
            name=f"{base}_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(0, 1, 0)
        )
    model = spec.compile()
    link = np.asarray(panda.LINK_RGBA)
    for g in range(model.ngeom):
        name = model.body(model.geom_bodyid[g]).name
        if np.allclose(model.geom_rgba[g], link):
            if name.startswith(panda.LEADER_PREFIX):
                model.geom_rgba[g] = LEADER_RGBA
            elif name.startswith(panda.FOLLOWER_PREFIX):
                model.geom_rgba[g] = FOLLOWER_RGBA
    return model


def qpos_index(model: mujoco.MjModel, prefix: str) -> np.ndarray:
    """The qpos addresses of one arm's seven joints in the scene model."""
    return np.array([model.joint(f"{prefix}{j}").qposadr[0] for j in panda.JOINT_NAMES])


def base_offsets_m(overlay: bool) -> tuple[np.ndarray, np.ndarray]:
    """World positions of the leader's and follower's bases: side by side, or both at 0."""
    if overlay:
        return np.zeros(3), np.zeros(3)
    h = SEPARATION_M / 2
    return np.array([0.0, h, 0.0]), np.array([0.0, -h, 0.0])


class ScenePose:
    """The scene model and its state: both arms posed, bases slid together or apart."""

    def __init__(self):
        self.model = scene_model()
        self.data = mujoco.MjData(self.model)
        self._leader_idx = qpos_index(self.model, panda.LEADER_PREFIX)
        self._follower_idx = qpos_index(self.model, panda.FOLLOWER_PREFIX)
        self._slides = (
            self.model.joint("leader_base_slide").qposadr[0],
            self.model.joint("follower_base_slide").qposadr[0],
        )

    def pose(self, leader_q: np.ndarray, follower_q: np.ndarray, overlay: bool) -> None:
        q = self.data.qpos
        q[self._leader_idx] = leader_q
        q[self._follower_idx] = follower_q
        # The bases stand at +-SEPARATION_M / 2; overlaid, each slides back to y = 0.
        h = SEPARATION_M / 2
        q[self._slides[0]] = -h if overlay else 0.0
        q[self._slides[1]] = h if overlay else 0.0
        mujoco.mj_kinematics(self.model, self.data)


def ghost_meshes(model: mujoco.MjModel) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(body, vertices, faces) of each link of the scene's leader, as a coarse convex cage:
    the hull of :data:`GHOST_CAGE_POINTS` of its hull's vertices, spread by farthest-point
    sampling. Drawn as a wireframe, a cage reads as an outline that the solid leader shows
    through (filled and translucent, orange over red blurred into yellow), and it has
    tens of faces where the full hull has a thousand (the browser draws three more arms)."""
    import trimesh
    from mjviser.conversions import merge_geoms

    out = []
    for name in GHOST_BODIES:
        body = model.body(f"{panda.LEADER_PREFIX}{name}").id
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
        pts = np.asarray(merge_geoms(model, geoms).convex_hull.vertices)
        cage = trimesh.convex.convex_hull(pts[_farthest_points(pts, GHOST_CAGE_POINTS)])
        c = cage.centroid  # inflated about its centre: a rim of colour around the leader
        cage = trimesh.Trimesh(c + GHOST_INFLATE * (cage.vertices - c), cage.faces)
        out.append((name, np.asarray(cage.vertices, np.float32), np.asarray(cage.faces, np.uint32)))
    return out


def _farthest_points(pts: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` of ``pts`` spread over them: each the farthest from those before."""
    idx = [int(np.argmax(np.linalg.norm(pts - pts.mean(0), axis=1)))]
    d = np.linalg.norm(pts - pts[idx[0]], axis=1)
    while len(idx) < min(n, len(pts)):
        idx.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(pts - pts[idx[-1]], axis=1))
    return np.array(idx)


class GhostPoser:
    """World poses of one Panda's links (:data:`GHOST_BODIES`) for a joint configuration on
    a base at some world position: the ghost arms, posed from joints alone."""

    def __init__(self):
        self.model = panda.arm_model(panda.PandaCfg(visual_meshes=False), actuated=False)
        self.data = mujoco.MjData(self.model)
        self._ids = np.array([self.model.body(n).id for n in GHOST_BODIES])

    def poses(self, q: np.ndarray, base_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (links, 3), wxyz quaternions (links, 4))."""
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.xpos[self._ids] + base_m, self.data.xquat[self._ids].copy()


def trail_segments(points_m) -> np.ndarray:
    """A polyline as (N - 1, 2, 3) float32 segments (viser's line segments)."""
    p = np.asarray(points_m, dtype=np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


def slider_range(state_delay_ms: tuple[float, float] | None, max_ms: float) -> tuple[int, int]:
    """A [min, max] delay as the delay sliders' whole milliseconds, within their scale."""
    r = state_delay_ms or (0.0, 0.0)
    return (int(round(min(r[0], max_ms))), int(round(min(r[1], max_ms))))


def preset_hint() -> str:
    """What each delay preset is, from the channel's one table (DR-RL's three settings)."""
    parts = [f"{n} = U({lo:g}, {hi:g}) ms" for n, (_, (lo, hi)) in PAPER_DELAYS.items()]
    return "; ".join(parts) + " (the paper's settings); none = no delay"


def stats_text(metrics: dict, error_m: float, sample_age_ms: float, refused: str) -> str:
    """The readout under the controls, in markdown."""
    # Always the same six lines: a readout that changes height moves the controls below it
    # under the user's pointer.
    m = metrics
    rtf = m["realtime_factor"]
    slow = m.get("sim_speed", 1.0)
    if m["paused"]:
        pace = "**paused**"
    elif rtf < 0.95 * slow and m["samples"] > 250:
        pace = f"**slower than real time** ({rtf:.2f})"  # short: a wrapped line moves the panel
    elif slow < 1.0:
        pace = f"slow motion {slow:g}x · real-time factor {rtf:.2f}"
    else:
        pace = f"real-time factor {rtf:.2f}"
    replay_t = m.get("replay_t_s")
    clock = f"**t** {m['t']:.1f} s" if replay_t is None else f"**replay t** {replay_t:.1f} s"
    # The controller that drives the follower, named on the first line (in the error line it
    # wrapped that line in the panel at 1280 x 800 and pushed the lower chart off screen).
    who = f" · {m['controller']}" if m.get("controller") else ""
    lines = [f"{clock}{who} · {pace}"]
    if m["mean_error_m"] is not None:
        lines.append(
            f"error (last {m['window_s']:.0f} s): mean {m['mean_error_m'] * 1000:.1f} mm · "
            f"P95 {m['p95_error_m'] * 1000:.1f} mm · now {error_m * 1000:.1f} mm"
        )
        newest = m.get("mean_newest_age_ms")
        lines.append(f"sample age: now {sample_age_ms:.0f} ms, mean {m['mean_sample_age_ms']:.0f}"
                     + ("" if newest is None else f" · newest received: mean {newest:.0f}")
                     + " ms")  # fmt: skip
    else:
        lines += ["error (last 10 s): -", "sample age: -"]
    d = m["last_divergence"]
    if m.get("run_divergences") and d:
        lines.append(
            f"**resets after divergence (this run): {m['run_divergences']}** (last at "
            f"t = {d['t']:.1f} s, {d['controller']}: {d['reason']})"
        )
    else:
        lines.append("resets after divergence (this run): 0")
    if m.get("compare") and m.get("compare_mean_error_m") is not None:
        lines.append(
            f"compare ({m['compare']}): mean {m['compare_mean_error_m'] * 1000:.1f} mm · "
            f"P95 {m['compare_p95_error_m'] * 1000:.1f} mm · "
            f"resets {m.get('run_compare_divergences', 0)}"
        )
    else:
        lines.append("compare: off" if not m.get("compare") else f"compare ({m['compare']}): -")
    lines.append(f"refused: {refused}" if refused else "&nbsp;")
    return "  \n".join(lines)


BAR_CELLS = 10


def _bar(value: float, scale: float) -> str:
    """|value| / scale as a bar of BAR_CELLS cells (full at the scale)."""
    n = 0 if scale <= 0 else min(BAR_CELLS, round(BAR_CELLS * abs(value) / scale))
    return "\u2588" * n + "\u2591" * (BAR_CELLS - n)


def _table(title: str, columns: tuple[str, ...], rows: list[tuple]) -> list[str]:
    """A bold-titled markdown table: its lines."""
    return [title, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns),
            *("| " + " | ".join(map(str, r)) + " |" for r in rows)]  # fmt: skip


def torque_text(torque: dict | None, gains: dict | None, limit_nm) -> str:
    """The command's parts per joint, in markdown: a table of the nominal torque against the
    joint's limit (and PMDC's gains), and for a residual agent a second of the residual
    against its bound, the hand-written cancel and the learned correction apart. Two narrow
    tables, not one row per joint: a row with every part wrapped mid-line in the panel."""
    if torque is None:
        return "torques: -"
    rows = []
    for j in range(len(limit_nm)):
        nom, lim = float(torque["nominal"][j]), float(limit_nm[j])
        row = (f"J{j + 1}", f"`{_bar(nom, lim)}`", f"{nom:+.1f} / {lim:g} Nm")
        if gains is not None:
            row += (f"{float(gains['kp'][j]):.0f}", f"{float(gains['kd'][j]):.0f}")
        rows.append(row)
    gain_cols = ("kp", "kd") if gains is not None else ()
    lines = _table("**nominal torque** (bar: share of the limit)",
                   ("joint", "share", "Nm", *gain_cols), rows)  # fmt: skip
    bound = torque.get("bound")
    if bound is None:
        return "\n".join(lines)
    split = "learned" in torque
    rows = []
    for j in np.nonzero(np.asarray(bound) > 0)[0]:  # joints without a residual are left out
        res = float(torque["residual"][j])
        row = (f"J{j + 1}", f"`{_bar(res, float(bound[j]))}`", f"{res:+.2f} / {bound[j]:g}")
        if split:
            lrn, lb = float(torque["learned"][j]), float(torque["learned_bound"][j])
            row += (f"{float(torque['cancel'][j]):+.2f}", f"{lrn:+.2f} / {lb:g}")
        rows.append(row)
    title = "**residual** (bar: share of its bound" + (
        "; the cancel and the learned part apart)" if split else ")"
    )
    split_cols = ("cancel", "learned") if split else ()
    lines += ["", *_table(title, ("joint", "share", "Nm", *split_cols), rows)]
    return "\n".join(lines)

"""The 3D view and its GUI: viser + mjviser over a :class:`LiveRunner`.

Leader (reddish) and follower (bluish) Pandas side by side or overlaid, a gizmo on the
leader's target, ghost markers of what the agent believes (the delayed sample it holds and
the estimator's prediction, as spheres and, on request, as wireframe arms, with the
estimator's rollout as a line), the compare follower of an A/B run (a purple wireframe arm
over the follower), end-effector trails (leader red, follower blue, as the paper's Fig. 3;
compare purple), and controls that change the same config as ``PUT /api/config``.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np
import viser
from mjviser import ViserMujocoScene

from app.sim.daemon import DaemonLoop
from app.sim.runner import LiveRunner
from app.view.gui import ViewerGui
from app.view.lag import ViewLag
from app.view.pacer import VIEW_HZ, ViewPacer
from app.view.scene import (
    COMPARE_RGB,
    ESTIMATE_RGB,
    FOLLOWER_TRAIL_RGB,
    GHOST_OPACITY,
    GHOST_RGB,
    GHOSTS,
    LEADER_TRAIL_RGB,
    SAMPLE_RGB,
    GhostPoser,
    ScenePose,
    base_offsets_m,
    ghost_meshes,
    trail_segments,
)
from app.web.proxy import VISER_HOST
from drrl_core.operator import clamp_target

TRAIL_S = 4.0
HOLD_AFTER_S = 1.0
"""No frame is drawn while a lag probe (app.view.lag) has waited longer than this."""
GIZMO_PX = 110.0
"""The target gizmo's arrows, in screen pixels (at 0.18 m it was 35-40 px across at the
default zoom, its three handles within 10 px of each other)."""
GIZMO_LINE_PX = 4.0
GIZMO_OFFSET_M = np.array([-0.065, -0.125, 0.0])
"""Where the gizmo stands from the target it moves: 0.14 m to the left of the gripper as
the initial camera sees it (inside the gripper, its handles were half hidden)."""
GIZMO_OFFSET_M.setflags(write=False)
CAMERA_POSITION_M = (1.25, -0.6, 0.8)
CAMERA_LOOK_AT_M = (0.2, 0.0, 0.3)
"""The initial camera: both arms in view, close enough that 100 px of a drag moves the
target about a quarter of a metre (0.38 m from 1.7 m away)."""
MARKER_RADIUS_M = 0.012
"""The belief spheres: small enough to leave the gizmo's handles visible."""


class Viewer(ViewerGui):
    """A viser server drawing the runner's state at 30 Hz, with the playground's GUI (the
    controls and panels: :mod:`app.view.gui`)."""

    def __init__(self, runner: LiveRunner, port: int = 8080):
        self.runner = runner
        # Loopback only, always: beyond this machine the view is reached through the API's
        # port (``app.web.proxy``), where the server's token guards it.
        self.server = viser.ViserServer(
            host=VISER_HOST, port=port, label="drrl playground", verbose=False
        )
        self.port = int(self.server.get_port())
        self.pose = ScenePose()
        self.model, self.data = self.pose.model, self.pose.data
        self.scene = ViserMujocoScene(self.server, self.model, num_envs=1)
        # World coordinates stay put: the gizmo, ghosts and trails are drawn in them.
        self.scene.camera_tracking_enabled = False
        # No shadow maps: their passes cost a software renderer (no GPU: a lecture laptop,
        # CI) about half of each frame (headless Chromium on 2 cores: 7 -> 17 frames/s at
        # 800 x 560), for a cue the floor grid gives too.
        self.server.scene.configure_default_lights(cast_shadow=False)
        self.server.initial_camera.position = CAMERA_POSITION_M
        self.server.initial_camera.look_at = CAMERA_LOOK_AT_M
        self.overlay = False
        self._dragging = False
        self._sync_state = threading.local()
        self._put_back: set[int] = set()
        """The controls (their ``id``) whose refused value the server put back
        (:meth:`_apply`); viser's handles are not hashable."""
        self.pacer = ViewPacer()
        self.lag = ViewLag(self.server)
        self._trail_l: deque = deque(maxlen=int(TRAIL_S * VIEW_HZ))
        self._trail_f: deque = deque(maxlen=int(TRAIL_S * VIEW_HZ))
        self._trail_c: deque = deque(maxlen=int(TRAIL_S * VIEW_HZ))
        self.trail_c = None
        self.rollout_line = None
        self._ghost_poser = GhostPoser()
        self._ghost_scales = np.zeros(len(GHOSTS), np.float32)
        self._error_msg = ""
        self.frames = 0
        self._last_s: dict[str, float] = {}  # when each part of the frame was last drawn
        self._thread = DaemonLoop(self._run, "drrl-view")
        self._add_scene_overlays()
        self._add_gui()
        runner.add_listener(self._sync_gui)

    # -- frames ---------------------------------------------------------------------------

    def base_offsets_m(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions of the leader's and follower's bases."""
        return base_offsets_m(self.overlay)

    # -- scene ----------------------------------------------------------------------------

    def _add_scene_overlays(self) -> None:
        s = self.server.scene
        lb, _ = self.base_offsets_m()
        # Sized in screen pixels (viser's ``fixed``: the same size at any zoom, its arrows
        # and plane squares far enough apart for a mouse), drawn over the arms (no depth
        # test: a link in front never hides it) and beside the gripper, not inside it.
        self.gizmo = s.add_transform_controls(
            "/target",
            scale=GIZMO_PX,
            line_width=GIZMO_LINE_PX,
            fixed=True,
            depth_test=False,
            disable_rotations=True,
            position=tuple(self.runner.target.position_m + lb + GIZMO_OFFSET_M),
        )
        self.gizmo.on_update(self._on_gizmo)
        self.sample_marker = s.add_icosphere(
            "/agent/sample",
            radius=MARKER_RADIUS_M,
            color=SAMPLE_RGB,
            opacity=0.45,
            cast_shadow=False,
        )
        self.estimate_marker = s.add_icosphere(
            "/agent/estimate",
            radius=MARKER_RADIUS_M,
            color=ESTIMATE_RGB,
            opacity=0.45,
            cast_shadow=False,
        )
        self.trail_l = None
        self.trail_f = None
        # The wireframe arms: one batched mesh per link, one instance per ghost (GHOSTS),
        # hidden by a zero scale, so that all of them cost one update per link and frame.
        n = len(GHOSTS)
        colours = np.array([GHOST_RGB[g] for g in GHOSTS], np.uint8)
        self.ghost_links = [
            s.add_batched_meshes_simple(
                f"/ghosts/{name}", verts, faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                batched_positions=np.zeros((n, 3)), batched_scales=np.zeros(n),
                batched_colors=colours, opacity=GHOST_OPACITY, cast_shadow=False, wireframe=True,
                receive_shadow=False, lod="off", visible=False,
            )
            for name, verts, faces in ghost_meshes(self.model)
        ]  # fmt: skip

    def _on_gizmo(self, event) -> None:
        phase = getattr(event, "phase", "update")
        self._dragging = phase != "end"
        lb, _ = self.base_offsets_m()
        p = clamp_target(np.asarray(self.gizmo.position) - lb - GIZMO_OFFSET_M)
        try:
            self.runner.set_target(p)
        except ValueError as e:
            self._error_msg = str(e)

    def draw_frame(self) -> None:
        """One frame of the view, as its thread draws them: the robots, the belief, the
        trails, and (each at its own rate) the charts, the readout, the controller list."""
        snap = self.runner.snapshot()
        rec = snap.record
        lb, fb = self.base_offsets_m()
        self.pose.pose(rec.leader_q, rec.follower_q, self.overlay)
        self.scene.update_from_mjdata(self.data)
        self.sample_marker.position = tuple(snap.sample_tcp_m + lb)
        if snap.estimate_tcp_m is not None:
            self.estimate_marker.position = tuple(snap.estimate_tcp_m + lb)
        self.estimate_marker.visible = snap.estimate_tcp_m is not None
        want = snap.target_m + lb + GIZMO_OFFSET_M
        if not self._dragging and np.linalg.norm(np.asarray(self.gizmo.position) - want) > 1e-3:
            self.gizmo.position = tuple(want)
        self._draw_ghosts(snap, lb, fb)
        self._trail_l.append(rec.leader_x_m + lb)
        self._trail_f.append(rec.follower_x_m + fb)
        if snap.compare is not None:
            self._trail_c.append(np.asarray(snap.compare["x_m"]) + fb)
        elif self._trail_c:
            self._trail_c.clear()
            if self.trail_c is not None:
                self.trail_c.remove()
                self.trail_c = None
        keep = max(3, int(TRAIL_S * self.pacer.hz))  # a trail spans TRAIL_S at any rate
        for trail in (self._trail_l, self._trail_f, self._trail_c):
            while len(trail) > keep:
                trail.popleft()
        if self.frames % 3 == 0:
            self._draw_rollout(lb)
        if self.frames % 3 == 0 and len(self._trail_l) > 2:
            self.trail_l = self._trail("/trails/leader", self._trail_l, LEADER_TRAIL_RGB)
            self.trail_f = self._trail("/trails/follower", self._trail_f, FOLLOWER_TRAIL_RGB)
            if len(self._trail_c) > 2:
                self.trail_c = self._trail("/trails/compare", self._trail_c, COMPARE_RGB)
        self._draw_panels(snap)
        self.frames += 1

    def _draw_ghosts(self, snap, lb: np.ndarray, fb: np.ndarray) -> None:
        """Pose the wireframe arms that are on (at the view's rate, not the loop's)."""
        rec = snap.record
        view = self.runner.view
        shown = {
            "compare": (None if snap.compare is None or not view["compare_arm"]
                        else (snap.compare["q"], fb)),
            "sample": (rec.sample.q, lb) if view["sample_arm"] else None,
            "estimate": (None if snap.estimate_q is None or not view["estimate_arm"]
                         else (snap.estimate_q, lb)),
        }  # fmt: skip
        scales = np.array([0.0 if shown[g] is None else 1.0 for g in GHOSTS], np.float32)
        if not scales.any():
            if self._ghost_scales.any():
                for h in self.ghost_links:
                    h.visible = False
                self._ghost_scales = scales
            return
        nl = len(self.ghost_links)
        pos = np.zeros((len(GHOSTS), nl, 3))
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(GHOSTS), nl, 1))
        for i, g in enumerate(GHOSTS):
            if shown[g] is not None:
                pos[i], quat[i] = self._ghost_poser.poses(*shown[g])
        changed = not np.array_equal(scales, self._ghost_scales)
        with self.server.atomic():
            for j, h in enumerate(self.ghost_links):
                h.batched_positions = pos[:, j]
                h.batched_wxyzs = quat[:, j]
                if changed:
                    h.batched_scales = scales
                    h.visible = True
        self._ghost_scales = scales

    def _trail(self, name: str, pts: deque, rgb) -> viser.LineSegmentsHandle:
        segs = trail_segments(pts)
        return self.server.scene.add_line_segments(name, segs, rgb, thickness=0.006)

    # -- trails and rollout ---------------------------------------------------------------

    def clear_trails(self) -> None:
        for trail in (self._trail_l, self._trail_f, self._trail_c):
            trail.clear()

    def reset(self) -> None:
        """The Run tab's reset: the loop restarts, the robots' trails with it."""
        self.runner.reset()
        self._trail_l.clear()
        self._trail_f.clear()

    def _draw_rollout(self, lb: np.ndarray) -> None:
        """The estimator's rollout as a polyline (redrawn every few frames: it re-anchors)."""
        b = self.runner.belief() if self.runner.view["rollout"] else None
        pts = None if b is None else b["rollout_ee_m"]
        if pts is None or len(pts) < 2:
            if self.rollout_line is not None:
                self.rollout_line.remove()
                self.rollout_line = None
            return
        segs = trail_segments(np.asarray(pts) + lb)
        self.rollout_line = self.server.scene.add_line_segments(
            "/agent/rollout", segs, ESTIMATE_RGB, thickness=0.012
        )

    # -- thread ---------------------------------------------------------------------------

    def _run(self, stop: threading.Event) -> None:
        next_t = time.perf_counter()
        while not stop.is_set():
            # The simulation first: the view's rate follows the loop's real time (see
            # app.view.pacer); motion matters more than frame rate.
            rtf = 0.0 if self.runner.paused else self.runner.realtime_factor
            period = self.pacer.period_s(rtf, time.perf_counter(), self.lag.lag_s)
            # A browser still working through what it was sent gets nothing more until it is
            # through: the queue (and what the view shows) stays within HOLD_AFTER_S of now.
            if self.lag.pending_s <= HOLD_AFTER_S:
                try:
                    self.draw_frame()
                except Exception as e:  # a drawing glitch must not stop the view
                    self._error_msg = f"view: {type(e).__name__}: {e}"
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                stop.wait(delay)
            else:
                next_t = time.perf_counter()

    def start(self) -> None:
        self._thread.start()
        self.lag.start()

    def stop(self) -> None:
        self._thread.stop()
        self.server.stop()  # first: a probe waiting on a client then ends as it disconnects
        self.lag.stop()

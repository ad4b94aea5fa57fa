"""The view's GUI: the control tabs, the docked panel of readout and charts, and the sync of
both with the runner's config.

A mixin of :class:`~app.view.viewer.Viewer`: the controls (``app.view.controls``) call these
methods on the viewer they are given, and the runner's listener is ``_sync_gui``.
"""

from __future__ import annotations

import time

import numpy as np

from app.sim.config import MAX_DELAY_MS, LiveCfg
from app.view.charts.ab import ABChart
from app.view.charts.axes import chart_px, panel_px, time_range
from app.view.charts.delay import AgeHistogramChart, PacketsChart, delay_text
from app.view.charts.residual import ResidualCharts
from app.view.charts.time_series import TimeChart
from app.view.controls import COMPARE_OFF, TABS, lesson_caption
from app.view.scene import slider_range, stats_text, torque_text
from drrl_core.panda import TORQUE_LIMIT_NM

CHART_PERIOD_S = 0.2
"""The time charts at 5 Hz (or each frame, when the view runs slower)."""
NETWORK_PERIOD_S = 0.4
"""The delay charts at 2.5 Hz."""
STATS_PERIOD_S = 0.2
"""The readout at 5 Hz: in wall time, so a slower view does not leave it behind the
header (which polls 4 times a second)."""
CONTROLLERS_PERIOD_S = 2.0
"""How often the controller list is refreshed (one registered later shows up)."""
CHARTS_PANEL_PX = 380
LEGEND = (
    "**Leader** red, **follower** blue (and their trails); **purple**: the compare follower "
    "(A/B). The agent's belief: **orange** its delayed sample, **green** its estimate "
    "(spheres, or wireframe arms; green line: the estimator's rollout)."
)
"""The view's legend: every colour drawn in the scene (the charts have their own)."""
TORQUES_OFF = 'Turn on "Show torques" in the View tab.'
TORQUE_TABLES = "This step's torques, per joint"
"""The Torques tab's folder of tables (the nominal torque, the residual and its parts)."""


class ViewerGui:
    """The controls and panels of a :class:`~app.view.viewer.Viewer`."""

    @property
    def _syncing(self) -> bool:
        """Whether this thread is showing the config in the controls, so that a control's
        callback is the echo of that, not a user's change. Per thread: viser runs a client's
        changes in its thread pool, and a flag shared with an API call's sync dropped a
        change typed meanwhile."""
        return getattr(self._sync_state, "on", False)

    @_syncing.setter
    def _syncing(self, on: bool) -> None:
        self._sync_state.on = on

    def _add_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown(LEGEND)
        # The controls in tabs and the readout and charts in a panel of their own, docked on
        # the left: at 1280 x 800 every control of a tab, the readout and both charts show
        # without scrolling (tests/test_browser.py checks it at 1280 x 800 and 1920 x 1080).
        tabs = gui.add_tab_group()
        for name, add_tab in TABS.items():
            with tabs.add_tab(name):
                add_tab(self, gui, self.runner.cfg)
        self._add_charts()

    def _attempt(self, change, *args) -> None:
        """A change from a control; a refusal is shown in the readout."""
        try:
            change(*args)
            self._error_msg = ""
        except ValueError as e:
            self._error_msg = str(e)

    def _add_charts(self) -> None:
        """The readout and the charts: a panel docked on the left, in four tabs."""
        gui = self.server.gui
        self.charts = gui.add_panel()
        with self.charts.add_tab("Tracking"):
            # The readout keeps its number of lines: nothing moves under the pointer.
            self.stats = gui.add_markdown("starting...")
            self.error_chart = TimeChart(gui, "Tracking error", "error (mm)", "#d62728")
            self.age_chart = TimeChart(gui, "Age of the agent's sample", "sample age (ms)",
                                       "#ff9900")  # fmt: skip
        with self.charts.add_tab("A/B"):
            self.ab_chart = ABChart(gui)
        with self.charts.add_tab("Torques"):  # its own tab: the bars push no chart down
            # The line and the two charts first; the per-joint tables (13 rows) in a folder
            # closed at first: open, the tab needed scrolling at 1280 x 800 and 1920 x 1080.
            self.residual_charts = ResidualCharts(gui)
            with gui.add_folder(TORQUE_TABLES, expand_by_default=False):
                self.torques = gui.add_markdown(TORQUES_OFF)
        with self.charts.add_tab("Delay"):
            self.network_text = gui.add_markdown("")
            self.age_histogram = AgeHistogramChart(gui)
            self.packets = PacketsChart(gui)
        self.charts.dock_left()
        self.charts.set_width(CHARTS_PANEL_PX)
        charts = (self.error_chart, self.age_chart, self.ab_chart, self.age_histogram,
                  self.packets)  # fmt: skip
        self._plots = [c.plot for c in charts]
        self._plots += [self.residual_charts.learned, self.residual_charts.cancel]
        self._laid_out_for = None
        # Docked, not floating: the robots stand in the canvas between the two panels.
        gui.main_panel.dock_right()

    @staticmethod
    def _slider_range(cfg: LiveCfg) -> tuple[int, int]:
        return slider_range(cfg.state_delay_ms, MAX_DELAY_MS)

    def _preset_patch(self, preset: str) -> dict:
        if preset == "custom":
            lo, hi = self.delay_min.value, self.delay_max.value
            return {"state_delay_ms": [float(lo), float(hi)]}
        return {"delay": preset}

    def _set_view(self, key: str, box) -> None:
        if not self._syncing and bool(box.value) != self.runner.view[key]:
            self.runner.set_view({key: bool(box.value)})

    def _apply(self, patch: dict, handle=None) -> None:
        """A change from a control (``handle``): applied, or refused and the control put
        back."""
        if not patch:
            return  # (nothing to apply; the control said why in the readout)
        cur = self.runner.cfg
        if "state_delay_ms" in patch and cur.state_delay_ms is not None:
            if tuple(patch["state_delay_ms"]) == tuple(cur.state_delay_ms):
                return  # the slider echoing the config, not a change
        try:
            self.runner.apply(patch)
            self._error_msg = ""
            if id(handle) in self._put_back:
                self._put_back.discard(id(handle))
                self._echo(handle)
        except ValueError as e:
            self._error_msg = str(e)
            self._sync_gui(self.runner.cfg)  # put the refused control back
            if handle is not None:
                self._put_back.add(id(handle))

    def _echo(self, handle) -> None:
        """Send ``handle``'s value to the page again. A box refused a typed value (loss "2"),
        the server put the old one back, and the box clamped the text on leaving (0.95),
        which the server took: the put-back, still on its way, then overwrote the box, which
        showed 0 while the loop ran at 0.95. Viser sends only a changed value, so the value
        goes out twice, the second time the one in force."""
        value = handle.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return  # (only the number boxes clamp what they were given)
        self._syncing = True
        try:
            handle.value = value + 1
            handle.value = value
        finally:
            self._syncing = False

    def _lay_out(self, window_px: list[int] | None) -> None:
        """The charts and their panel sized for the browser window the page reported."""
        if window_px == self._laid_out_for:
            return
        self._laid_out_for = window_px
        self.charts.set_width(panel_px(window_px, CHARTS_PANEL_PX))
        h = chart_px(window_px)
        for plot in self._plots:
            plot.height = h

    def _sync_gui(self, cfg: LiveCfg) -> None:
        """Show ``cfg`` in the controls (a change from the API, or a refused GUI input)."""
        self._lay_out(self.runner.view["window_px"])
        self._syncing = True
        try:
            if cfg.controller not in self.controller.options:
                self.controller.options = tuple(self.runner.refresh_controllers())
            self.controller.value = cfg.controller
            if cfg.compare is not None and cfg.compare not in self.compare.options:
                self.compare.options = (COMPARE_OFF, *self.controller.options)
            self.compare.value = cfg.compare or COMPARE_OFF
            self.delay_preset.value = cfg.delay_preset
            if cfg.state_delay_ms is not None:
                self.delay_min.value, self.delay_max.value = self._slider_range(cfg)
            self.obs_delay.value = cfg.loop.obs_delay_ms
            self.action_delay.value = cfg.loop.action_delay_ms
            self.loss.value = cfg.loop.loss
            self.receiver.value = cfg.loop.receiver
            self.plant.value = cfg.plant_preset
            self.leader_mode.value = cfg.leader_mode
            self.speed.value = cfg.speed
            self.sim_speed.value = cfg.sim_speed
            self.paused_box.value = self.runner.paused
            for key, box in self._view_boxes.items():
                box.value = self.runner.view[key]
            caption = lesson_caption(self.lesson_chosen(), cfg)
            if self.lesson_caption.content != caption:
                self.lesson_caption.content = caption
        finally:
            self._syncing = False

    def _draw_panels(self, snap) -> None:
        """The charts, the readout and the controller list, each at its own rate."""
        now = time.perf_counter()
        if self._due("charts", CHART_PERIOD_S, now):
            t, e, a, ce, fault = self.runner.chart_data()
            # A fixed time range, moved in 0.5 s steps (the lecture issue's blank charts).
            span = time_range(t) if len(t) >= 2 else None
            if span is not None:
                self.error_chart.update(t, e * 1000.0, fault, span)
                self.age_chart.update(t, a, fault, span)
            self.ab_chart.update(t, e, ce, snap.compare, span)
            if self.runner.view["torques"]:  # (the runner's history keeps them either way)
                tr, cancel, learned = self.runner.residual_chart_data()
                self.residual_charts.update(
                    self.runner.cfg.controller, tr, cancel, learned,
                    time_range(tr) if len(tr) >= 2 else None,
                )  # fmt: skip
            else:
                self.residual_charts.off()
        if self._due("network", NETWORK_PERIOD_S, now):
            nw = self.runner.network()
            self.age_histogram.update(nw["histogram"])
            self.packets.update(nw["packets"])
            self.network_text.content = delay_text(nw)
        if self._due("stats", STATS_PERIOD_S, now):
            self.stats.content = self._stats_text()
            if self.runner.view["torques"]:
                self.torques.content = torque_text(snap.torque_nm, snap.gains, TORQUE_LIMIT_NM)
            elif self.torques.content != TORQUES_OFF:
                self.torques.content = TORQUES_OFF
        if self._due("controllers", CONTROLLERS_PERIOD_S, now):
            # Controllers registered later show up; ones that cannot be built do not.
            names = tuple(self.runner.refresh_controllers())
            if tuple(self.controller.options) != names:
                self.controller.options = names
                self.compare.options = (COMPARE_OFF, *names)

    def _due(self, part: str, period_s: float, now_s: float) -> bool:
        """Whether ``part`` of the frame is due (wall time: the view's rate varies)."""
        if now_s - self._last_s.get(part, -np.inf) < period_s:
            return False
        self._last_s[part] = now_s
        return True

    def _stats_text(self) -> str:
        s = self.runner.snapshot()
        return stats_text(self.runner.metrics(), s.record.error_m, s.sample_age_ms,
                          self._error_msg)  # fmt: skip

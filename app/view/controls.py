"""The controls panel of the 3D view, a function per tab: each adds its widgets to the viewer
``v`` (a :class:`~app.view.viewer.Viewer`, which syncs them from the config in ``_sync_gui``;
not imported here, so the viewer alone imports this module) with their handlers beside them.
Every control changes the same config as ``PUT /api/config``."""

from __future__ import annotations

from app.sim import lessons
from app.sim.config import (
    DELAY_PRESETS,
    MAX_DELAY_MS,
    PLANT_PRESETS,
    SIM_SPEED_RANGE,
    SPEED_RANGE,
    LiveCfg,
)
from app.view.scene import preset_hint
from drrl_core.channel import RECEIVERS
from drrl_core.operator import LEADER_MODES

MODE_HINT = (
    "what moves the leader's target: drag (you, with the gizmo's arrows beside the leader's "
    "gripper; grabbing the gizmo switches here) or an autopilot path (lissajous, figure8, "
    "circle)"
)
COMPARE_OFF = "off"
"""The compare dropdown's entry for no compare follower."""
FAULT_BUTTONS = {
    "Outage 2 s": "outage:0:2",
    "Loss burst 2 s (50 %)": "burst:0:2:0.5",
    "Delay spike (5 % of packets, +300 ms)": "spike:0.05:300",
}
"""One click, one fault from now (the specs of ``drrl eval --fault``)."""


def _on(v, handle, make_patch) -> None:
    """A control whose every change (not the config's echo) applies ``make_patch(value)``."""

    @handle.on_update
    def _(_event) -> None:
        if not v._syncing:
            v._apply(make_patch(handle.value), handle)


def add_agent_tab(v, gui, cfg: LiveCfg) -> None:
    v.controller = gui.add_dropdown(
        "Controller", tuple(v.runner.available), initial_value=cfg.controller
    )
    v.compare = gui.add_dropdown(
        "Compare with", (COMPARE_OFF, *v.runner.available),
        initial_value=cfg.compare or COMPARE_OFF,
        hint="A/B: a second follower (purple) driven by this controller on the same "
        "leader and the same delayed samples",
    )  # fmt: skip
    v.receiver = gui.add_dropdown("Receiver", RECEIVERS, initial_value=cfg.loop.receiver)
    v.plant = gui.add_dropdown(
        "Follower plant", (*PLANT_PRESETS, "custom"), initial_value=cfg.plant_preset,
        hint="the simulated follower; the agent's model stays the nominal one",
    )  # fmt: skip
    _on(v, v.controller, lambda x: {"controller": x})
    _on(v, v.compare, lambda x: {"compare": None if x == COMPARE_OFF else x})
    _on(v, v.receiver, lambda x: {"receiver": x})
    _on(v, v.plant, lambda x: {} if x == "custom" else {"plant": x})


def add_network_tab(v, gui, cfg: LiveCfg) -> None:
    v.delay_preset = gui.add_dropdown(
        "State delay", (*DELAY_PRESETS, "custom"), initial_value=cfg.delay_preset,
        hint=preset_hint(),
    )  # fmt: skip
    # The uniform delay's two ends, each a slider with its number box (typed, or the arrow
    # keys): a range slider showed neither number and took no keys.
    lo, hi = v._slider_range(cfg)
    hint = "a uniform per-packet delay U(min, max) ms (the preset becomes custom)"
    v.delay_min = gui.add_slider("Delay min (ms)", 0, MAX_DELAY_MS, 5, lo, hint=hint)
    v.delay_max = gui.add_slider("Delay max (ms)", 0, MAX_DELAY_MS, 5, hi, hint=hint)
    v.obs_delay = gui.add_slider("Obs. delay (ms)", 0.0, MAX_DELAY_MS, 4.0, cfg.loop.obs_delay_ms)
    v.action_delay = gui.add_slider(
        "Action delay (ms)", 0.0, MAX_DELAY_MS, 4.0, cfg.loop.action_delay_ms
    )
    v.loss = gui.add_slider("Packet loss", 0.0, 0.95, 0.01, cfg.loop.loss)
    _on(v, v.delay_preset, v._preset_patch)
    _on(v, v.delay_min, lambda x: _delay_ends(v, "min", x))
    _on(v, v.delay_max, lambda x: _delay_ends(v, "max", x))
    _on(v, v.obs_delay, lambda x: {"obs_delay_ms": float(x)})
    _on(v, v.action_delay, lambda x: {"action_delay_ms": float(x)})
    _on(v, v.loss, lambda x: {"loss": float(x)})


def _delay_ends(v, end: str, x: float) -> dict:
    """The uniform delay with one end moved. An end past the other is not applied (said in
    the readout): the box sends each keystroke, and "3" on the way to a max of "300" would
    otherwise have pulled the min down to 3."""
    lo, hi = (x, v.delay_max.value) if end == "min" else (v.delay_min.value, x)
    if lo > hi:
        v._error_msg = (f"Delay {end} {x:g} ms: the min would be above the max ({lo:g} > "
                        f"{hi:g} ms), not applied")  # fmt: skip
        return {}
    return {"state_delay_ms": [float(lo), float(hi)]}


def add_leader_tab(v, gui, cfg: LiveCfg) -> None:
    v.leader_mode = gui.add_dropdown(
        "Mode", LEADER_MODES, initial_value=cfg.leader_mode, hint=MODE_HINT
    )
    v.speed = gui.add_slider("Speed", SPEED_RANGE[0], SPEED_RANGE[1], 0.05, cfg.speed)
    v.overlay_box = gui.add_checkbox("Overlay the robots", False)
    _on(v, v.leader_mode, lambda x: {"leader_mode": x})
    _on(v, v.speed, lambda x: {"speed": float(x)})

    @v.overlay_box.on_update
    def _(_event) -> None:
        v.overlay = bool(v.overlay_box.value)
        v.clear_trails()


def add_view_tab(v, gui, cfg: LiveCfg) -> None:
    v.sample_arm_box = gui.add_checkbox(
        "Arm at its sample", False, hint="an orange wireframe Panda at the delayed "
        "sample the agent holds, on the leader's base",
    )  # fmt: skip
    v.estimate_arm_box = gui.add_checkbox(
        "Arm at its estimate", False, hint="a green wireframe Panda at the "
        "estimator's prediction for the time the torque acts",
    )  # fmt: skip
    v.rollout_box = gui.add_checkbox(
        "Estimator's rollout", False, hint="a green line of the tool positions the "
        "estimator predicts, from its anchor sample to the time the torque acts",
    )  # fmt: skip
    v.compare_arm_box = gui.add_checkbox(
        "Compare arm", True, hint="the compare follower (purple) when one runs"
    )
    v.torque_box = gui.add_checkbox(
        "Show torques", False, hint="per-joint bars of the command's parts (the "
        "charts' Torques tab), and PMDC's gains"
    )  # fmt: skip
    v._view_boxes = {
        "sample_arm": v.sample_arm_box,
        "estimate_arm": v.estimate_arm_box,
        "rollout": v.rollout_box,
        "compare_arm": v.compare_arm_box,
        "torques": v.torque_box,  # a lesson that talks of the torques turns it on
    }
    for key, box in v._view_boxes.items():
        box.on_update(lambda _e, k=key, b=box: v._set_view(k, b))


def add_run_tab(v, gui, cfg: LiveCfg) -> None:
    v.sim_speed = gui.add_slider(
        "Slow motion", SIM_SPEED_RANGE[0], SIM_SPEED_RANGE[1], 0.05, cfg.sim_speed,
        hint="the whole simulation at this fraction of real time",
    )  # fmt: skip
    v.paused_box = gui.add_checkbox("Paused", v.runner.paused)
    v.step_button = gui.add_button(f"Step ({v.runner.period_s * 1000:g} ms)")
    v.reset_button = gui.add_button("Reset")
    v.fault_buttons = {
        label: gui.add_button(label, hint=f"the channel fault {spec}; shaded on the charts")
        for label, spec in FAULT_BUTTONS.items()
    }
    v.clear_faults_button = gui.add_button("Clear faults")
    _on(v, v.sim_speed, lambda x: {"sim_speed": float(x)})

    @v.paused_box.on_update
    def _(_event) -> None:
        if not v._syncing:
            v.runner.set_paused(bool(v.paused_box.value))

    v.step_button.on_click(lambda _e: v.runner.step(1))
    v.reset_button.on_click(lambda _e: v.reset())
    for label, button in v.fault_buttons.items():
        button.on_click(lambda _e, spec=FAULT_BUTTONS[label]: v._attempt(v.runner.inject_fault,
                                                                         spec))  # fmt: skip
    v.clear_faults_button.on_click(lambda _e: v.runner.clear_faults())


def lesson_caption(les: lessons.Lesson, cfg: LiveCfg) -> str:
    """The lesson's caption, its two settings, and which of them runs now (a line always
    there, so that the buttons below never move)."""
    on = lessons.in_force(les, cfg)
    state = (f"**Now: {on}** ({les.setting(on).label})" if on else
             "Now: neither (press Show A or Show B)")  # fmt: skip
    return f"{les.caption[0]}  \n{les.caption[1]}  \nA: {les.a.label}; B: {les.b.label}  \n{state}"


def add_lessons_tab(v, gui, cfg: LiveCfg) -> None:
    v.lesson = gui.add_dropdown(
        "Lesson", tuple(les.title for les in lessons.LESSONS),
        hint="a one-click scene: show A, then B, and watch the difference",
    )  # fmt: skip
    v.lesson_caption = gui.add_markdown(lesson_caption(lessons.LESSONS[0], cfg))
    v.lesson_buttons = {x: gui.add_button(f"Show {x}") for x in lessons.VARIANTS}

    def chosen() -> lessons.Lesson:
        return next(les for les in lessons.LESSONS if les.title == v.lesson.value)

    v.lesson_chosen = chosen  # the GUI's sync shows which variant runs (app.view.gui)

    @v.lesson.on_update
    def _(_event) -> None:
        v.lesson_caption.content = lesson_caption(chosen(), v.runner.cfg)

    for variant, button in v.lesson_buttons.items():
        button.on_click(lambda _e, x=variant: v._attempt(lessons.start, v.runner, chosen().name, x))


TABS = {
    "Agent": add_agent_tab,
    "Network": add_network_tab,
    "Leader": add_leader_tab,
    "View": add_view_tab,
    "Run": add_run_tab,
    "Lessons": add_lessons_tab,
}
"""The controls' tabs, in order."""

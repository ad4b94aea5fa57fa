"""One-click scenes for a class: each lesson is two settings, A and B, whose difference is the
point, with a two-line caption. A setting is a config patch (the fields of ``PUT
/api/config``) and, optionally, a fault injected right after it (``POST /api/fault``).

Every patch names the whole scene (controller, comparison, delay, loss, plant, leader path),
so a lesson looks the same whatever ran before it. The figures in the captions are this
repository's benchmark tables (docs/results.md), not the live run's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from app.sim.runner import VIEW_DEFAULTS

VARIANTS = ("A", "B")

_SCENE = {"leader_mode": "lissajous", "speed": 1.0, "sim_speed": 1.0, "loss": 0.0,
          "plant": "nominal", "receiver": "resample", "compare": None}  # fmt: skip
"""What a lesson resets that another may have changed."""


@dataclass(frozen=True)
class Setting:
    """One side of a lesson."""

    label: str
    patch: dict
    fault: str | None = None
    """A fault spec of ``drrl eval --fault``, injected after the patch (it starts T s from
    then)."""


@dataclass(frozen=True)
class Lesson:
    name: str
    title: str
    caption: tuple[str, str]
    a: Setting
    b: Setting
    tags: tuple[str, ...] = field(default=())
    view: dict = field(default_factory=dict)
    """What the 3D view draws for this lesson (fields of ``PUT /api/view``, over the
    defaults): every view its caption names is on."""

    def setting(self, variant: str) -> Setting:
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        return self.a if variant == "A" else self.b

    def patch(self, variant: str) -> dict:
        """The full config patch of ``variant``: the scene's defaults, then the setting's."""
        return {**_SCENE, **self.setting(variant).patch}

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "title": self.title,
            "caption": list(self.caption),
            "A": {"label": self.a.label, "patch": self.patch("A"), "fault": self.a.fault},
            "B": {"label": self.b.label, "patch": self.patch("B"), "fault": self.b.fault},
        }


def _s(label: str, fault: str | None = None, **patch) -> Setting:
    return Setting(label, patch, fault)


def _mirrored(label_a: str, a: str, label_b: str, b: str, **scene) -> tuple[Setting, Setting]:
    """An A/B pair on one scene: each side runs its controller with the other's as the
    compare follower."""
    return (_s(label_a, controller=a, compare=b, **scene),
            _s(label_b, controller=b, compare=a, **scene))  # fmt: skip


LESSONS: tuple[Lesson, ...] = (
    Lesson(
        "no-prediction",
        "No prediction: unstable loop",
        (
            "pd sees the leader 200-240 ms late and the follower 52 ms late, and its torque "
            "acts 52 ms later: it diverges within about a second (the readout counts the resets);",
            "hold adds the follower-side predictor and never diverges, but lags by the whole "
            "delay: its mean error is above pd's only as each reset restarts pd on the leader.",
        ),  # fmt: skip
        _s("pd (no predictor)", controller="pd", delay="paper-high"),
        _s("hold (follower-side predictor)", controller="hold", delay="paper-high"),
    ),
    Lesson(
        "hold-vs-predict",
        "Hold the sample, or predict",
        (
            "Under 200-240 ms, holding the newest sample lags by the whole delay;",
            "the Kalman extrapolation rolls it forward to the time the torque acts (green arm).",
        ),
        *_mirrored("hold", "hold", "extrapolate", "extrapolate", delay="paper-high"),
        view={"estimate_arm": True, "rollout": True},
    ),
    Lesson(
        "variance",
        "Same mean, different variance",
        (
            "Both hand over samples 140 ms old on average ('sample age'). With 130-150 ms the "
            "newest sample received is as old; with 40-240 ms some arrive within 40-80 ms,",
            "and the Kalman filter extrapolates from the newest it has: 'newest received' "
            "averages about 75 ms against 139, and the error is less than half.",
        ),
        _s("U(130, 150) ms", controller="extrapolate", delay="uniform:130:150"),
        _s("U(40, 240) ms", controller="extrapolate", delay="paper-var"),
    ),
    Lesson(
        "loss",
        "Packet loss",
        (
            "A lost packet never comes: the agent keeps the newest one it has, which ages until "
            "the next. At 250 Hz the next is 4 ms away:",
            "30 % loss adds about 3 ms to the sample's age and the error hardly moves. The Delay "
            "tab's timeline shows the lost packets in its bottom row.",
        ),
        # The newest receiver, so that a lost packet is what ages the held sample (under
        # resample every step draws its own delay: 141 against 142 ms at 31 % lost).
        _s("no loss", controller="drrl-nominal", delay="paper-low", receiver="newest"),
        _s(
            "30 % loss", controller="drrl-nominal", delay="paper-low", receiver="newest", loss=0.3
        ),  # fmt: skip
    ),
    Lesson(
        "outage",
        "A 2 s outage",
        (
            "Nothing arrives for 2 s (starting 1 s after the click). hold freezes the follower;",
            "a predictor rolls on, caps its horizon, then holds at rest until packets return.",
        ),
        _s("hold", fault="outage:1:2", controller="hold", delay="paper-low"),
        _s("drrl-nominal", fault="outage:1:2", controller="drrl-nominal", delay="paper-low"),
    ),
    Lesson(
        "payload",
        "A payload the model does not know",
        (
            "1 kg at the tool that the agent's model lacks. A: the hand-written cancel pushes back "
            "on what the predictor got wrong, about 100 ms late, so the follower lags and sags;",
            "B: drrl reads the payload's size and feeds its torque forward where the arm will be. "
            "Show torques: 'cancel' carries it; 'learned' is zero (the shipped student is).",
        ),
        *_mirrored(
            "drrl-nominal-dob (hand-written cancel)",
            "drrl-nominal-dob",
            "drrl (adaptive cancel + learned residual)",
            "drrl",
            delay="paper-var",
            plant="payload:1",
        ),  # fmt: skip
        view={"torques": True},
    ),
    Lesson(
        "friction",
        "Friction the model does not know",
        (
            "Twice the joint friction of the agent's model. A: the law feeds the model's own "
            "friction forward and no more, so the follower lags at every reversal;",
            "B: drrl reads the Coulomb and the viscous friction apart and feeds both forward. "
            "Show torques: 'cancel' carries the correction; 'learned' is zero.",
        ),
        *_mirrored(
            "drrl-nominal-ff (the model's friction fed forward)",
            "drrl-nominal-ff",
            "drrl (adaptive cancel + learned residual)",
            "drrl",
            delay="paper-var",
            plant="friction:2",
        ),  # fmt: skip
        view={"torques": True},
    ),
    Lesson(
        "learned",
        "What the residual learned",
        (
            "1 kg at the tool that the agent's model lacks. A: drrl-nominal, no residual: the "
            "follower sags (38 mm on the paper-row table);",
            "B: drrl-paper, a SAC residual alone (the paper's design). Show torques, 'learned': "
            "J4 near the payload's +4.3 Nm, J2 at half its -4.1 (22 mm; the teacher 4.7). It "
            "learned levels, not their shape, and adds 1-2 Nm on the nominal plant too.",
        ),
        *_mirrored(
            "drrl-nominal (no residual)",
            "drrl-nominal",
            "drrl-paper (a SAC residual alone)",
            "drrl-paper",
            delay="paper-var",
            plant="payload:1",
        ),  # fmt: skip
        view={"torques": True},
    ),
    Lesson(
        "misread",
        "A tilted base the cancel misreads",
        (
            "The follower's base is tilted 3 degrees: joint 1 feels gravity the model says is "
            "zero. A: drrl's adaptive cancel reads it as payload and friction and feeds the "
            "wrong torque forward (12.9 mm on the room table, 8.1 without a cancel);",
            "B: the gated cancel, also hand-written, uses that reading only as far as its "
            "predictions come true: 5.0 mm, the privileged teacher's 4.7 (docs: the gated cancel).",
        ),
        *_mirrored(
            "drrl-nominal-adapt (drrl's cancel)",
            "drrl-nominal-adapt",
            "drrl-nominal-gated (the gated cancel)",
            "drrl-nominal-gated",
            delay="paper-var",
            plant="tilt:3",
        ),  # fmt: skip
    ),
)

BY_NAME = {lesson.name: lesson for lesson in LESSONS}


def lesson(name: str) -> Lesson:
    try:
        return BY_NAME[name]
    except KeyError:
        raise ValueError(f"unknown lesson {name!r}; choose one of {', '.join(BY_NAME)}") from None


def in_force(les: Lesson, cfg) -> str | None:
    """Which variant of ``les`` the config ``cfg`` (a ``LiveCfg``) runs: the one whose whole
    patch it already holds (applying it changes nothing), or None (neither, or the config has
    changed since)."""
    for variant in VARIANTS:
        try:
            if cfg.patched(les.patch(variant)) == cfg:
                return variant
        except ValueError:  # a patch this config cannot take (a controller not built here)
            continue
    return None


def start(runner, name: str, variant: str = "A") -> dict:
    """Show ``variant`` of lesson ``name`` on ``runner`` (a ``LiveRunner`` or its
    ``SimClient``): its config, then its fault. Raises ``ValueError`` before anything changes
    for an unknown lesson or variant."""
    les = lesson(name)
    setting = les.setting(variant)
    runner.apply(les.patch(variant))
    runner.set_view({**VIEW_DEFAULTS, **les.view})
    fault = runner.inject_fault(setting.fault) if setting.fault else None
    return {"name": name, "variant": variant, "label": setting.label,
            "caption": list(les.caption), "fault": fault}  # fmt: skip

"""The residual's configuration (Sec. 3.2): what the policy observes, what its action means
and the bounds it acts within, and the two designs the shipped controllers use.

The policy's residual tau_rl (Eq. 5) is bounded per joint by ``bound_nm`` on joints 1-6
(the authors' code bounded it to about +-1 Nm; joint 7 turns the tool about its own axis and
does not move the TCP, so it gets none). A hand-written cancel may sit under it
(``cancel_bound_nm``: :mod:`drrl_core.controllers.adaptive_cancel`); the policy then learns
what that cancel misses.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from drrl_core import panda
from drrl_core.controllers.mismatch_basis import unit_plants

N = panda.NUM_JOINTS
ESTIMATORS = ("lstm", "extrapolate")
CANCELS = ("dob", "adaptive", "gated")
BASIS_CANCELS = ("adaptive", "gated")
"""The cancels built on the adaptive cancel's reading."""
ACTIONS = ("torque", "plant", "plant-scale", "gate")
PLANT_ACTIONS = ("plant", "plant-scale")
OBSERVATIONS = ("full", "gate", "gate-memory")
GATE_OBSERVATIONS = ("gate", "gate-memory")
PLANT_ACTION_SPAN = np.array([1.0, 0.3, 2.0, 2.0])
"""The ``plant`` action's correction at +-1: 1 kg of payload, 30 % of link mass, twice the
identified friction (the training plants' spread about what the estimate reads); with the
viscous column, twice each of its two parts."""
PLANT_SCALE_SPAN = 3.0
"""The ``plant-scale`` action's correction at +-1: the cancel's own reading times 1 + 3 (or
1 - 3). Sized for the cancel of one friction column read on all seven joints, which read
`friction:2`'s +1.0 as 0.36 (`tools/residual_known_answer.py`)."""
BASIS_SCALE_PER_NM = 0.2
"""The basis's torques of a unit plant (5 Nm for 1 kg on joint 2) scaled to order one."""


@dataclass(frozen=True)
class ResidualCfg:
    """Observation and action of the residual policy."""

    bound_nm: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    """Residual torque bound on joints 1-6 (Nm); joint 7 gets none."""
    history_steps: int = 3
    """Follower history length N of Sec. 3.2.1 (control steps)."""
    observe_mismatch: bool = False
    """Also observe what the nominal model gets wrong: the follower-side predictor's
    innovation and its disturbance estimate (:mod:`drrl_core.controllers.innovation`), the
    sample's age, the estimator's re-anchor gap and the previous action. Off: Sec. 3.2.1's
    observation alone (the first shipped policy)."""
    replay_residual: bool = False
    """Let the follower-side predictor replay the residual as if the nominal model moved the
    arm with it. Off (the default): Eq. (5)'s residual is there for what Eq. (1)'s d(q, qd)
    adds, so the plant under tau_nom + tau_rl moves as the model under tau_nom alone; replayed,
    the model moves by a torque that only cancels what it lacks, and the law fights it (the
    known-answer payload measures both: :mod:`drrl_core.training.known_answer`). On: the
    first shipped policy's design."""
    law_friction: bool = False
    """Build on the law with the identified Coulomb friction fed forward (``drrl-nominal-ff``,
    the strongest hand-written law) instead of Eq. (3)'s."""
    d_hat_filter_steps: float = 10.0
    """Time constant (control periods) of the disturbance estimate's low-pass filter."""
    cancel_bound_nm: tuple[float, ...] | None = None
    """Add minus the disturbance estimate, within this bound on joints 1-6 (Nm), before the
    policy's correction: the policy then learns what that hand-written cancel misses, and a
    zero action is ``drrl-nominal-dob``. None: the policy's output alone."""
    cancel: str = "dob"
    """The hand-written cancel under the policy (with ``cancel_bound_nm``): ``dob``, minus the
    disturbance estimate; ``adaptive``, the mismatch basis times the plant's size read from
    the disturbance estimate
    (:class:`~drrl_core.controllers.adaptive_cancel.AdaptiveCancel`), which also says where
    the arm will be when the torque acts; ``gated``, minus the disturbance estimate plus the
    change of it that the adaptive cancel's reading predicts, per joint as far as that
    prediction has come true (:mod:`drrl_core.controllers.prediction_gate`)."""
    observe_basis: bool = False
    """Also observe the mismatch basis now and filtered, and the adaptive cancel's estimate
    of the plant (:mod:`drrl_core.controllers.mismatch_basis`)."""
    replay_lag: bool = True
    """Where the adaptive cancel reads an actuator lag (with ``cancel='adaptive'`` or
    ``observe_basis``), the follower-side predictor replays the sent torques through it
    (:mod:`drrl_core.controllers.lag_replay`). Off: the predictor of Sec. 3's law, whatever
    the reading."""
    observe_in_flight: bool = False
    """Also observe the mean of the policy's own actions still in the action delay line: the
    reward of a step depends on them, and without them the state is not Markov."""
    observe_cancel: bool = False
    """Also observe the hand-written cancel's torque on joints 1-6 (with
    ``cancel_bound_nm``): beside the disturbance estimate, what the cancel leaves of it is
    one difference away, the part a plant outside the cancel's basis adds."""
    action_filter_steps: float = 0.0
    """Time constant (control periods) of a low-pass filter on the policy's action before
    it acts (0: none). A plant's size is constant: a student's step-to-step noise about it
    is not worth acting on."""
    decision_steps: int = 1
    """Control steps one decision of the policy holds (1: a new action every step). A
    residual whose effect shows only after the 50 ms action delay is scored over many steps
    (the known-answer case holds each for 10: :mod:`drrl_core.training.known_answer`)."""
    plant_terms: tuple[int, ...] = (0, 1, 2)
    """Which of the plant estimate's sizes (payload, mass, friction) a ``plant`` action
    corrects; the others stay the adaptive cancel's."""
    viscous_basis: bool = False
    """The mismatch basis's friction split in two columns, Coulomb and viscous
    (:func:`~drrl_core.controllers.mismatch_basis.unit_plants`): the adaptive cancel reads
    each, and ``plant_terms`` index 2 is the Coulomb part. Off: one friction column (the
    policies trained before it)."""
    viscous_prior: bool = True
    """With ``viscous_basis``: the adaptive cancel's prior toward the model's viscous
    friction (:attr:`~drrl_core.controllers.adaptive_cancel.AdaptiveCancel.VISCOUS_RIDGE`).
    Off: that column's ridge is the others' (the known-answer cases of the least squares
    alone)."""
    cancel_joints: int = N
    """The adaptive cancel's least squares reads the disturbance estimate of the first
    ``cancel_joints`` joints. 6: not the wrist roll, which the cancel does not drive: it is
    light and has the largest identified Coulomb friction (1.21 Nm), so a doubled friction
    stalls it, and what the plant applies there is not the sliding friction the basis
    evaluates at the law's planned state (on `friction:2` its equations pulled the whole
    Coulomb reading to 0.36 of the truth; 0.97 without them)."""
    action: str = "torque"
    """What the policy outputs: ``torque``, a residual torque per joint (Eq. 5, within
    ``bound_nm``); ``plant``, a correction of the adaptive cancel's plant estimate (payload,
    mass, friction; :data:`PLANT_ACTION_SPAN` at +-1) that the mismatch basis turns into
    torque where the arm will be (then clipped to ``bound_nm``): the physics is built in,
    the policy learns what the hand-written estimate gets wrong; ``gate``, per joint, the
    share (the action clipped to [0, 1]) of the step from the adaptive cancel to the gated
    cancel that the residual adds (within ``bound_nm``): 0 leaves the adaptive cancel, 1
    is the gated one (:mod:`drrl_core.controllers.prediction_gate`), and the policy learns
    when which holds."""
    observation: str = "full"
    """What the policy observes: ``full``, the tracking features, the follower history and
    what the ``observe_*`` flags add; ``gate``, per joint on joints 1-6 only the gate's
    weight w, the step from the adaptive to the gated cancel and the disturbance estimate
    (18 numbers: what tells a plant the adaptive cancel reads from one it misreads);
    ``gate-memory``, those and per joint the step's mean size over the last 2 s
    (:attr:`~drrl_core.controllers.prediction_gate.PredictionGate.step_memory_nm`, 24
    numbers: one step's inputs do not identify the plant; the step's size over seconds
    separates more of the plants the cancel spans from those it misreads)."""

    def __post_init__(self) -> None:
        if len(self.bound_nm) != 6 or min(self.bound_nm) <= 0:
            raise ValueError(f"bound_nm needs 6 positive values, got {self.bound_nm}")
        lim = panda.TORQUE_LIMIT_NM[:6]
        if np.any(np.asarray(self.bound_nm) > lim):
            raise ValueError(f"bound_nm {self.bound_nm} exceeds the torque limits {lim}")
        if self.history_steps < 0:
            raise ValueError("history_steps must be >= 0")
        if not (isinstance(self.decision_steps, int) and self.decision_steps >= 1):
            raise ValueError(f"decision_steps must be a whole number >= 1: {self.decision_steps}")
        if not self.action_filter_steps >= 0:
            raise ValueError(f"action_filter_steps must be >= 0: {self.action_filter_steps}")
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {self.action!r}")
        if self.action == "gate" and (self.cancel != "adaptive" or self.cancel_bound_nm is None):
            raise ValueError("action 'gate' steps from the adaptive cancel: set cancel to "
                             "'adaptive' and give cancel_bound_nm")  # fmt: skip
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got "
                             f"{self.observation!r}")  # fmt: skip
        reads_basis = self.cancel in BASIS_CANCELS and self.cancel_bound_nm is not None
        if self.observation in GATE_OBSERVATIONS and not reads_basis:
            raise ValueError(f"observation {self.observation!r} reads the adaptive cancel's "
                             f"reading: set cancel to one of {BASIS_CANCELS} and give "
                             f"cancel_bound_nm")  # fmt: skip
        if self.action in PLANT_ACTIONS and self.cancel not in BASIS_CANCELS:
            raise ValueError(
                f"action {self.action!r} corrects the adaptive cancel's reading: set cancel "
                f"to one of {BASIS_CANCELS}"
            )
        if not 1 <= self.cancel_joints <= N:
            raise ValueError(f"cancel_joints must be in 1..{N}, got {self.cancel_joints}")
        terms, n_basis = self.plant_terms, self.n_basis
        if not terms or len(set(terms)) != len(terms) or not set(terms) <= set(range(n_basis)):
            raise ValueError(f"plant_terms must be distinct indices of 0..{n_basis - 1}: {terms}")
        if self.cancel not in CANCELS:
            raise ValueError(f"cancel must be one of {CANCELS}, got {self.cancel!r}")
        if (self.observe_basis or self.cancel in BASIS_CANCELS) and not self.observe_mismatch:
            raise ValueError("observe_basis and the adaptive cancel need observe_mismatch")
        if self.observe_cancel and self.cancel_bound_nm is None:
            raise ValueError("observe_cancel needs cancel_bound_nm (a cancel to observe)")
        if self.cancel_bound_nm is not None:
            if not self.observe_mismatch:
                raise ValueError("cancel_bound_nm needs observe_mismatch (the estimate it cancels)")
            if len(self.cancel_bound_nm) != 6 or min(self.cancel_bound_nm) <= 0:
                raise ValueError(f"cancel_bound_nm needs 6 positive values: {self.cancel_bound_nm}")
            total = np.asarray(self.cancel_bound_nm) + np.asarray(self.bound_nm)
            if np.any(total > lim):
                raise ValueError(
                    f"cancel_bound_nm + bound_nm {tuple(total)} exceed the limits {lim}"
                )

    @property
    def n_basis(self) -> int:
        """Columns of the mismatch basis (the plant sizes the adaptive cancel reads)."""
        return len(unit_plants(self.viscous_basis))

    @property
    def action_obs_columns(self) -> tuple[int, ...]:
        """The observation's entries that are the agent's own residual actions: the last one
        (the end of the mismatch part) and the mean of those in flight. A critic's prior on
        them is a prior on the action (``SACCfg.critic_action_zero_init``)."""
        if self.observation in GATE_OBSERVATIONS:
            return ()  # (they observe no action)
        start = 6 * N + 2 * N * self.history_steps
        cols: list[int] = []
        if self.observe_mismatch:
            end = start + 4 * N + 1 + self.act_dim
            cols += range(end - self.act_dim, end)
            start = end
        if self.observe_in_flight:
            cols += range(start, start + self.act_dim)
        return tuple(cols)

    @property
    def obs_dim(self) -> int:
        if self.observation in GATE_OBSERVATIONS:
            return (4 if self.observation == "gate-memory" else 3) * 6
        mismatch = 4 * N + 1 + self.act_dim if self.observe_mismatch else 0
        in_flight = self.act_dim if self.observe_in_flight else 0
        basis = (2 * self.n_basis * 6 + self.n_basis) if self.observe_basis else 0
        cancel = 6 if self.observe_cancel else 0
        return 6 * N + 2 * N * self.history_steps + mismatch + in_flight + basis + cancel

    @property
    def act_dim(self) -> int:
        return len(self.plant_terms) if self.action in PLANT_ACTIONS else len(self.bound_nm)

    def plant_correction(self, action: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """What a plant action adds to the cancel's estimate of ``plant_terms``' sizes:
        ``plant``, a size (``PLANT_ACTION_SPAN`` at +-1); ``plant-scale``, a multiple of the
        cancel's own reading ``theta`` (no reading, no correction)."""
        terms = list(self.plant_terms)
        if self.action == "plant-scale":
            return action * PLANT_SCALE_SPAN * np.asarray(theta)[terms]
        return action * PLANT_ACTION_SPAN[terms]

    def residual_nm(self, action: np.ndarray, basis_nm: np.ndarray | None = None,
                    theta: np.ndarray | None = None,
                    gate_step_nm: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """The learned torque of ``action`` (for a plant action, ``basis_nm``: the mismatch
        basis now, and ``theta``: the adaptive cancel's estimate; for ``gate``,
        ``gate_step_nm``: the gated cancel minus the adaptive one, joints 1-6)."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        out = np.zeros(N)
        bound = np.asarray(self.bound_nm)
        if self.action == "gate":
            share = np.clip(a, 0.0, 1.0)
            out[:6] = np.clip(share * np.asarray(gate_step_nm)[:6], -bound, bound)
        elif self.action in PLANT_ACTIONS:
            terms = list(self.plant_terms)
            d_theta = self.plant_correction(a, theta)
            out[:6] = np.clip((basis_nm[terms].T @ d_theta)[:6], -bound, bound)
        else:
            out[:6] = a * bound
        return out

    @classmethod
    def from_dict(cls, d: dict) -> ResidualCfg:
        """The fields of this config in ``d`` (a policy file's ``residual`` block, which may
        also hold the reward's weights it was trained with)."""
        names = {f.name for f in fields(cls)}
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
        # (tuples, not lists: a frozen config compares and hashes by value)
        return cls(**kw)


MISMATCH_RESIDUAL = ResidualCfg(
    # The learned correction: friction (0.15-0.36 Nm identified on joints 1-6, x2.5 at most
    # in training) and the inertia the cancel's 100 ms old estimate misses.
    bound_nm=(4.0, 4.0, 3.0, 3.0, 1.0, 1.0),
    observe_mismatch=True,
    replay_residual=False,
    law_friction=True,
    # A 1 kg payload needs about 5 Nm on joint 2 against gravity, 20 % more link mass about
    # 8 Nm; joints 5-6 carry the wrist (limit 12 Nm).
    cancel_bound_nm=(12.0, 12.0, 8.0, 8.0, 2.0, 2.0),
)
"""The residual of the mismatch design's SAC stage and ``drrl-nominal-dob``."""
LEARNED_RESIDUAL = replace(MISMATCH_RESIDUAL, cancel="adaptive", observe_basis=True,
                           observe_in_flight=True, action="plant-scale", plant_terms=(2,),
                           action_filter_steps=10.0, viscous_basis=True,
                           cancel_joints=6)  # fmt: skip
"""The residual the supervised student learns (``drrl train-residual``, stage ``bc``): the
adaptive cancel underneath (Coulomb and viscous friction apart, read on joints 1-6), the
mismatch basis and the actions in flight observed; the policy corrects the cancel's Coulomb
friction as a multiple of its reading. (The previous cancel read friction at about a third
of its size, which a student learned to scale; this one reads it within 0.1 of the truth
and the student retrained on it never beat the zero correction. On plants held out of a
first student's data, an MLP predicted the friction estimate's error with a quarter of the
zero guess's squared error, and the payload's and the link mass's no better than zero: a
correction of those only added noise. A student that output the friction's size itself,
the ``plant`` action, added +0.15 of the model's friction on the nominal plant, its
training prior's lean.)"""
STUDENT_RESIDUAL = replace(LEARNED_RESIDUAL, action="torque", observe_cancel=True,
                           bound_nm=(3.0, 3.0, 3.0, 3.0, 1.5, 1.5))  # fmt: skip
"""The residual the supervised student learns today (``drrl train-residual``, stage ``bc``):
a torque on joints 1-6 on top of :data:`LEARNED_RESIDUAL`'s adaptive cancel, observing the
cancel's torque beside the disturbance estimate. For what the cancel's basis cannot
represent (a tilted base, perturbed links, a torque ripple): the teacher's torque minus the
cancel is 1-1.6 Nm at its 95th percentile on `tilt:3` and under 1 Nm on `links:0.2:1` and
`ripple:0.3:32`, and it follows minus the disturbance estimate minus the cancel (correlation
0.95-1.0 per joint on `tilt:3`, 0.6-0.94 on `links:0.2:1`)."""
GATE_RESIDUAL = replace(LEARNED_RESIDUAL, action="gate", observation="gate",
                        observe_basis=False, observe_in_flight=False,
                        bound_nm=(3.0, 3.0, 3.0, 3.0, 1.5, 1.5))  # fmt: skip
"""The learned gate (``drrl train-residual --student gate``): on top of
:data:`LEARNED_RESIDUAL`'s adaptive cancel, per joint the share of the step to the gated
cancel, observing the gate's weight, that step and the disturbance estimate. On a plant the
basis spans (a payload) the gated cancel's horizon-old base costs 5-13 % against the
adaptive cancel; on a tilted base or per-link errors the adaptive cancel misreads and costs
up to 3x (results/room-gated): which one a plant wants is what the policy learns."""
GATE_MEMORY_RESIDUAL = replace(GATE_RESIDUAL, observation="gate-memory")
"""The learned gate observing also the step's mean size over 2 s per joint (``drrl
train-residual --student gate-memory``): one step's inputs leave a student unsure between a
plant the cancel spans and one it misreads (docs/residual.md, "Why the first gate
under-shared the wrist"); the step's size over seconds separates more of them (not per-link
errors, whose step is within 3x a payload's)."""

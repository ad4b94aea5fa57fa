"""DR-RL's residual policy (Sec. 3.2): the nominal computed torque plus a learned, bounded
residual torque, tau_cmd = tau_nom + tau_rl (Eq. 5).

Observation (Sec. 3.2.1), all at the time the torque acts: the follower state the
follower-side predictor gives, the estimator's leader state, the tracking errors between the
two, and the follower history of the last ``history_steps`` control steps (the agent's own
earlier predictions). Scaled so every block is of order one
(:mod:`drrl_core.controllers.observation`).

Action: a residual in [-1, 1]^6 scaled by ``bound_nm`` on joints 1-6 (the authors' code
bounded it to about +-1 Nm; joint 7 turns the tool about its own axis and does not move the
TCP, so it gets none). The mismatch design (:data:`MISMATCH_RESIDUAL`) also observes what
the nominal model gets wrong (:mod:`drrl_core.controllers.innovation`) and adds a
hand-written cancel of it under the policy's correction. The shipped policy's design and
bounds are read from its ``.json``.

This module is what runs beside the follower; the reward and the gym spaces are training's
(:mod:`drrl_core.training.residual`).
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from drrl_core import panda
from drrl_core.controllers import weights
from drrl_core.controllers.innovation import InnovationTracker
from drrl_core.controllers.lag_replay import LaggedReplay
from drrl_core.controllers.learned import agent_estimator
from drrl_core.controllers.mismatch_basis import VISCOUS_COLUMN, MismatchBasis, unit_plants
from drrl_core.controllers.nominal import NominalAgent, NominalCfg
from drrl_core.controllers.observation import (
    AGE_SCALE_PER_STEP,
    D_HAT_SCALE_PER_NM,
    GAP_SCALE,
    INNOV_Q_SCALE,
    INNOV_QD_SCALE,
    QD_SCALE,
    observation,
    tracking_features,
)
from drrl_core.controllers.registry import AgentContext, register
from drrl_core.dynamics import ArmDynamics, DynamicsCfg
from drrl_core.estimators import KalmanExtrapolator
from drrl_core.estimators.base import Estimator
from drrl_core.policy_io import NumpyPolicy, PolicyFileError, load_policy

N = panda.NUM_JOINTS
ESTIMATORS = ("lstm", "extrapolate")
CANCELS = ("dob", "adaptive")
ACTIONS = ("torque", "plant", "plant-scale")
PLANT_ACTIONS = ("plant", "plant-scale")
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
THETA_RANGE = np.array([[0.0, 3.0], [-0.5, 1.0], [-1.0, 4.0], [-1.0, 9.0]])
"""The adaptive cancel's plant estimate is kept to the sizes :mod:`drrl_core.plants` allows
(payload kg, mass scale - 1, friction (or Coulomb) scale - 1; viscous scale - 1, which
friction x damping sets, kept to x10)."""

DRRL_WEIGHTS = ("estimator.pt", "residual_policy.pt")
BC_FILE, SAC_FILE = "residual_bc.pt", "residual_sac.pt"
"""Each stage's own shipped policy (``drrl`` runs the one that won validation)."""
BC_SIZE_FILE = "residual_bc_size.pt"
"""An earlier supervised student, whose action was the friction's size (``plant``)."""
BC_SCALE_FILE = "residual_bc_scale.pt"
"""The previous shipped student: a multiple of the cancel's friction reading, on the cancel
of one friction column read on all seven joints."""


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
    replay_residual: bool = True
    """Let the follower-side predictor replay the residual as if the nominal model moved the
    arm with it. A residual that cancels an unmodelled torque must not be replayed."""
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
    the disturbance estimate (:class:`AdaptiveCancel`), which also says where the arm
    will be when the torque acts."""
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
    action_filter_steps: float = 0.0
    """Time constant (control periods) of a low-pass filter on the policy's action before
    it acts (0: none). A plant's size is constant: a student's step-to-step noise about it
    is not worth acting on."""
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
    friction (:attr:`AdaptiveCancel.VISCOUS_RIDGE`). Off: that column's ridge is the
    others' (the known-answer cases of the least squares alone)."""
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
    the policy learns what the hand-written estimate gets wrong."""

    def __post_init__(self) -> None:
        if len(self.bound_nm) != 6 or min(self.bound_nm) <= 0:
            raise ValueError(f"bound_nm needs 6 positive values, got {self.bound_nm}")
        lim = panda.TORQUE_LIMIT_NM[:6]
        if np.any(np.asarray(self.bound_nm) > lim):
            raise ValueError(f"bound_nm {self.bound_nm} exceeds the torque limits {lim}")
        if self.history_steps < 0:
            raise ValueError("history_steps must be >= 0")
        if not self.action_filter_steps >= 0:
            raise ValueError(f"action_filter_steps must be >= 0: {self.action_filter_steps}")
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {self.action!r}")
        if self.action in PLANT_ACTIONS and self.cancel != "adaptive":
            raise ValueError(
                f"action {self.action!r} corrects the adaptive cancel: set cancel='adaptive'"
            )
        if not 1 <= self.cancel_joints <= N:
            raise ValueError(f"cancel_joints must be in 1..{N}, got {self.cancel_joints}")
        terms, n_basis = self.plant_terms, self.n_basis
        if not terms or len(set(terms)) != len(terms) or not set(terms) <= set(range(n_basis)):
            raise ValueError(f"plant_terms must be distinct indices of 0..{n_basis - 1}: {terms}")
        if self.cancel not in CANCELS:
            raise ValueError(f"cancel must be one of {CANCELS}, got {self.cancel!r}")
        if (self.observe_basis or self.cancel == "adaptive") and not self.observe_mismatch:
            raise ValueError("observe_basis and the adaptive cancel need observe_mismatch")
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
    def obs_dim(self) -> int:
        mismatch = 4 * N + 1 + self.act_dim if self.observe_mismatch else 0
        in_flight = self.act_dim if self.observe_in_flight else 0
        basis = (2 * self.n_basis * 6 + self.n_basis) if self.observe_basis else 0
        return 6 * N + 2 * N * self.history_steps + mismatch + in_flight + basis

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
                    theta: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """The learned torque of ``action`` (for a plant action, ``basis_nm``: the mismatch
        basis now, and ``theta``: the adaptive cancel's estimate)."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        out = np.zeros(N)
        bound = np.asarray(self.bound_nm)
        if self.action in PLANT_ACTIONS:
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


class AdaptiveCancel:
    """A hand-written adaptive cancel: the plant's size theta read from the disturbance
    estimate by least squares with exponential forgetting on the filtered basis
    (d_hat ~= -Y_filt theta, one equation a joint a step, the last ``MEMORY_STEPS``
    weighted; ``ResidualCfg.cancel_joints`` says which joints),
    then Y_now theta, the torque that plant asks for where the arm will be when the torque
    acts. One step's equations alone confuse friction with a payload (both can look like a
    steady torque: `friction:2` read as 0.44 kg); a second of motion tells them apart.

    The least squares also reads an actuator lag, so that it is not read as friction: a
    first-order lag of time constant T applies tau - T dtau/dt, so its column is the rate
    of the commanded torque (per ``LAG_UNIT_S`` of T), filtered as the basis is. Without it
    a 5 ms lag read as -0.09 of the model's friction, and a student that scales the reading
    scaled that too. The lag is read, not cancelled: a lead of T dtau/dt on a torque that
    steps at every re-anchor would amplify the steps."""

    RIDGE = 1e-2
    """Keeps theta at zero along a basis the motion does not excite (a friction term at
    rest)."""
    MEMORY_STEPS = 250.0
    """The forgetting's time constant (1 s): long enough to span a velocity reversal,
    short enough to follow a payload picked up."""
    LAG_UNIT_S = 0.01
    """The lag's unit: 10 ms (the plants allow up to 50)."""
    LAG_RANGE = (0.0, 5.0)
    """The lag reading is kept physical: none to 50 ms."""
    LAG_RIDGE = 20.0
    """A prior toward no lag, worth about 0.15 s of `lissajous`'s torque rates (whose lag
    equations weigh about 150 over the memory): the start's transient (the law's feedback
    against the sag, whose rate correlates with the disturbance it answers) must not read
    as a lag; it weighs about 20 at rest (`mass:1.2` read 0.23 of link mass without it)."""

    VISCOUS_RIDGE = 2.0
    """A prior toward the model's viscous friction, worth about 0.1 s of a 0.5 Hz circle's
    viscous equations and 1 s of a 0.2 Hz one's: on the nominal plant a slow path's small,
    poorly excited velocities read as -0.17 of the model's viscous friction without it
    (-0.05 with it), which the cancel then took away. With it `drrl-nominal-adapt` fell on
    every cell of a one-seed check but the nominal plant on `lissajous` (+0.006 mm): slow
    circle 0.31 -> 0.22 mm under `paper-var`, `damping:3` 4.68 -> 4.62 on `lissajous`,
    although it shrinks a real viscous term (tripled damping reads 1.5 of its 2 on the
    fast circle)."""

    def __init__(self, basis: MismatchBasis, period_s: float, joints: int = N,
                 viscous_ridge: float | None = None):  # fmt: skip
        """``viscous_ridge``: the viscous column's ridge (None: :attr:`VISCOUS_RIDGE`)."""
        self.basis = basis
        self.period_s = period_s
        self.joints = joints
        """The least squares reads the equations of the first ``joints`` joints."""
        self._forget = math.exp(-1.0 / self.MEMORY_STEPS)
        ridge = [self.RIDGE] * basis.n
        if basis.viscous:
            ridge[VISCOUS_COLUMN] = self.VISCOUS_RIDGE if viscous_ridge is None else viscous_ridge
        self._ridge = np.diag(ridge + [self.LAG_RIDGE])
        self._theta_range = THETA_RANGE[: basis.n]

    def reset(self, n: int) -> None:
        self.basis.reset(n)
        self.theta = np.zeros(self.basis.n)
        self.lag = 0.0
        """The actuator lag read (units of ``LAG_UNIT_S``)."""
        k = self.basis.n + 1
        self._gram = np.zeros((k, k))
        self._rhs = np.zeros(k)
        h = self.basis.horizon_steps
        # The torques commanded, newest last: d_hat of step j sees those of j-2h+1 .. j-h
        # (the basis's window), whose mean rate is (tau[j-h] - tau[j-2h]) / h.
        self._sent: deque[np.ndarray] = deque(maxlen=2 * h + 1)
        self._lag_filtered = np.zeros(n)

    def _lag_column(self, tau_prev_nm: np.ndarray) -> np.ndarray:
        self._sent.append(np.asarray(tau_prev_nm, dtype=np.float64))
        h = self.basis.horizon_steps
        if len(self._sent) == 2 * h + 1:
            # (the deque holds tau[j-2h-1] .. tau[j-1] at step j)
            rate = (self._sent[h + 1] - self._sent[1]) / (h * self.period_s)
            self._lag_filtered = self.basis.low_pass(self._lag_filtered, rate)
        return self.LAG_UNIT_S * self._lag_filtered

    def update(self, law_state, d_hat_nm: np.ndarray, tau_prev_nm: np.ndarray,
               replayed_lag: float = 0.0) -> None:  # fmt: skip
        """This step's acting state, its disturbance estimate and the previous step's
        commanded torque less this cancel's own part: the cancel's ramp toward a payload
        would otherwise correlate with the disturbance it chases and read as a lag (a
        closed-loop bias; at rest, `mass:1.2` read as 0.24 of link mass). ``replayed_lag``
        (units of ``LAG_UNIT_S``): the lag the follower-side predictor replayed, whose part
        the disturbance estimate therefore lacks; it is added back, so the reading stays the
        plant's lag instead of what the predictor still misses of it."""
        self.basis.step(*law_state)
        lag_col = self._lag_column(tau_prev_nm)
        if replayed_lag:
            d_hat_nm = d_hat_nm - replayed_lag * lag_col
        a = np.column_stack([self.basis.filtered.T, lag_col])[: self.joints]
        gram = self._forget * self._gram + a.T @ a
        rhs = self._forget * self._rhs - a.T @ d_hat_nm[: self.joints]
        if not math.isfinite(gram.sum() + rhs.sum()):
            return  # a non-finite estimate (a diverging arm) must not stick in the memory
        self._gram, self._rhs = gram, rhs
        sol = np.linalg.solve(gram + self._ridge, rhs)
        nb = self.basis.n
        lag = min(max(float(sol[nb]), self.LAG_RANGE[0]), self.LAG_RANGE[1])
        theta = sol[:nb]
        if lag != sol[nb]:
            # The plant's sizes given the lag held in its range: a lag that would read
            # negative must not pull friction with it.
            b = slice(0, nb)
            theta = np.linalg.solve(gram[b, b] + self._ridge[b, b],
                                    rhs[b] - gram[b, nb] * lag)  # fmt: skip
        if math.isfinite(theta.sum() + lag):
            self.theta = np.clip(theta, self._theta_range[:, 0], self._theta_range[:, 1])
            self.lag = lag

    @property
    def lag_s(self) -> float:
        """The actuator lag read (s)."""
        return self.lag * self.LAG_UNIT_S

    def torque_nm(self) -> np.ndarray:
        return self.basis.now.T @ self.theta


class ResidualAgent(NominalAgent):
    """A nominal agent whose command adds the residual of ``policy`` (None while training:
    the environment supplies the action)."""

    def __init__(
        self,
        name: str,
        estimator: Estimator,
        cfg: NominalCfg,
        dyn: ArmDynamics,
        rcfg: ResidualCfg = ResidualCfg(),
        policy: NumpyPolicy | None = None,
    ):
        super().__init__(name, estimator, cfg, dyn)
        self.rcfg = rcfg
        self.policy = policy
        self._constant_action = (
            policy.constant_action() if isinstance(policy, NumpyPolicy) else None
        )
        self.anchor: NumpyPolicy | None = None
        """Training only: a policy whose action this step's is compared with
        (``anchor_gap``, the SAC fine-tuning's trust region)."""
        self.anchor_gap = 0.0
        self.replay_residual = rcfg.replay_residual
        bound = np.asarray(rcfg.bound_nm) + np.asarray(rcfg.cancel_bound_nm or 0.0)
        self._bound_nm = np.append(bound, 0.0)  # per joint; joint 7 gets none
        self._learned_bound_nm = np.append(np.asarray(rcfg.bound_nm), 0.0)
        self.innovation = (
            InnovationTracker(dyn, self.horizon_steps, dyn.cfg.timestep_s, rcfg.d_hat_filter_steps)
            if rcfg.observe_mismatch
            else None
        )
        uses_basis = rcfg.observe_basis or rcfg.cancel == "adaptive"
        self.adaptive = None
        if uses_basis:
            basis = MismatchBasis(dyn, self.horizon_steps, rcfg.d_hat_filter_steps,
                                  rcfg.viscous_basis)  # fmt: skip
            ridge = None if rcfg.viscous_prior else AdaptiveCancel.RIDGE
            self.adaptive = AdaptiveCancel(basis, dyn.cfg.timestep_s, rcfg.cancel_joints, ridge)
        self.lag_replay = None
        if (self.adaptive is not None and rcfg.replay_lag and cfg.follower_predictor
                and self.horizon_steps >= 1):  # fmt: skip
            self.lag_replay = LaggedReplay(self.horizon_steps, dyn.cfg.timestep_s)

    def reset(self, q0: np.ndarray) -> np.ndarray:
        tau0 = super().reset(q0)
        h = self.rcfg.history_steps
        self._hist_q = np.tile(np.asarray(q0, float), (h, 1))
        self._hist_qd = np.zeros((h, N))
        self.last_residual_nm = np.zeros(N)
        self.last_learned_nm = np.zeros(N)  # the policy's part (what the reward regularises)
        self._last_action = np.zeros(self.rcfg.act_dim)
        self._action_f = np.zeros(self.rcfg.act_dim)
        tc = self.rcfg.action_filter_steps
        self._action_decay = 1.0 - math.exp(-1.0 / tc) if tc > 0 else 1.0
        # The policy's actions in the action delay line and the residuals in the predictor's
        # window, a row a step, the newest last (arrays shifted in place: a deque's mean
        # copies it into one every step).
        self._in_flight = np.zeros((max(self.cfg.action_delay_steps, 1), self.rcfg.act_dim))
        self._sent_residual = np.zeros((max(self.horizon_steps, 1), N))
        self._law_torque_nm = None
        if self.innovation is not None:
            self.innovation.reset(q0)
        if self.adaptive is not None:
            self.adaptive.reset(len(q0))
        if self.lag_replay is not None:
            self.lag_replay.reset(tau0)
        self._uncancelled_nm = np.asarray(tau0, dtype=np.float64)
        return tau0

    def predict_follower(self, obs) -> tuple[np.ndarray, np.ndarray]:
        """The follower state at the step the new torque acts, over the torques the
        actuators apply under the lag the adaptive cancel reads (``replay_lag``)."""
        if self.lag_replay is None:
            return super().predict_follower(obs)
        return self.dyn.rollout(obs.follower_q, obs.follower_qd, self.lag_replay.torques_nm)

    def prepare(self, obs) -> None:
        self._law_torque_nm = None
        super().prepare(obs)
        if self.innovation is not None:
            tr, info = self.innovation, self.info
            tr.observe(obs.follower_q, obs.follower_qd)
            unreplayed = (
                np.zeros(N) if self.replay_residual else np.mean(self._sent_residual, axis=0)
            )
            tr.predicted(info.follower_q, info.follower_qd, unreplayed)
            self._age_steps = obs.sample.age_steps
            if self.adaptive is not None:
                # (the lag the predictor replayed over d_hat's window: the last reading)
                replayed = self.adaptive.lag if self.lag_replay is not None else 0.0
                self.adaptive.update(self.law_state(), tr.d_hat_nm, self._uncancelled_nm,
                                     replayed)  # fmt: skip
                self._law_torque_nm = self.adaptive.basis.base_nm

    def nominal_torque(self, lq, lqd, lqdd, fq, fqd, kp=None, kd=None) -> np.ndarray:
        # The basis computed Eq. (3) at the law's state (law_state is command's own clip and
        # Eq. 4): one inverse dynamics a step fewer.
        if self._law_torque_nm is not None and kp is None and kd is None:
            return self._law_torque_nm
        return super().nominal_torque(lq, lqd, lqdd, fq, fqd, kp, kd)

    def policy_observation(self) -> np.ndarray:
        hist = [self._hist_q.ravel(), QD_SCALE * self._hist_qd.ravel()]
        parts = tracking_features(self.info) + hist
        if self.innovation is not None:
            tr = self.innovation
            gap = getattr(self.estimator, "reanchor_gap_q", None)
            parts += [
                INNOV_Q_SCALE * tr.innovation_q,
                INNOV_QD_SCALE * tr.innovation_qd,
                D_HAT_SCALE_PER_NM * tr.d_hat_nm,
                [AGE_SCALE_PER_STEP * self._age_steps],
                np.zeros(N) if gap is None else GAP_SCALE * gap,
                self._last_action,
            ]
        if self.rcfg.observe_in_flight:
            parts.append(np.mean(self._in_flight, axis=0))
        if self.rcfg.observe_basis:
            b = self.adaptive.basis
            parts += [
                BASIS_SCALE_PER_NM * b.now[:, :6].ravel(),
                BASIS_SCALE_PER_NM * b.filtered[:, :6].ravel(),
                self.adaptive.theta,
            ]
        return observation(parts)

    def cancel_nm(self) -> np.ndarray:
        """The hand-written cancel of the prepared step: minus the disturbance estimate,
        within ``cancel_bound_nm`` on joints 1-6 (zeros without a cancel)."""
        out = np.zeros(N)
        if self.rcfg.cancel_bound_nm is not None:
            cb = np.asarray(self.rcfg.cancel_bound_nm)
            if self.rcfg.cancel == "adaptive":
                want = self.adaptive.torque_nm()
            else:
                want = -self.innovation.d_hat_nm
            out[:6] = np.clip(want[:6], -cb, cb)
        return out

    def command_from_action(self, action: np.ndarray) -> np.ndarray:
        info = self.info
        if self.anchor is not None:
            gap = np.clip(action, -1.0, 1.0) - self.anchor(self.policy_observation())
            self.anchor_gap = float(np.mean(gap * gap))
        basis = self.adaptive.basis.now if self.adaptive is not None else None
        theta = self.adaptive.theta if self.adaptive is not None else None
        if self.rcfg.action_filter_steps > 0:
            a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
            if np.all(np.isfinite(a)):  # (a non-finite action must not stick in the filter)
                self._action_f += self._action_decay * (a - self._action_f)
                action = self._action_f.copy()
        learned = self.rcfg.residual_nm(action, basis, theta)
        res = learned + self.cancel_nm()
        if not np.all(np.isfinite(res)):
            # A non-finite policy output or estimate: the nominal torque alone.
            learned = res = np.zeros(N)
            action = np.zeros(self.rcfg.act_dim)
        tau = self.command(residual=res)
        if self.lag_replay is not None:
            self.lag_replay.push(self._sent[-1], self.adaptive.lag_s)
        self._uncancelled_nm = tau - (res - learned)
        info.torque_nm["bound"] = self._bound_nm
        # The residual's two parts apart (the playground's torque bars and charts).
        info.torque_nm["learned"] = learned
        info.torque_nm["cancel"] = res - learned
        info.torque_nm["learned_bound"] = self._learned_bound_nm
        self.last_residual_nm = res
        self.last_learned_nm = learned
        _shift_in(self._sent_residual, res)
        self._last_action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        _shift_in(self._in_flight, self._last_action)
        if self.rcfg.history_steps:
            # Shift the follower history: the newest (this step's prediction) first.
            self._hist_q[1:] = self._hist_q[:-1]  # (numpy copies overlapping slices safely)
            self._hist_qd[1:] = self._hist_qd[:-1]
            self._hist_q[0], self._hist_qd[0] = info.follower_q, info.follower_qd
        return tau

    def act(self, obs) -> np.ndarray:
        self.prepare(obs)
        if self.policy is None:
            return self.command_from_action(np.zeros(self.rcfg.act_dim))
        if self._constant_action is not None:
            # (a policy that reads nothing: its observation need not be built)
            return self.command_from_action(self._constant_action.copy())
        return self.command_from_action(self.policy(self.policy_observation()))


def _shift_in(rows: np.ndarray, new: np.ndarray) -> None:
    """Drop the oldest row (the first), append ``new`` last."""
    rows[:-1] = rows[1:]  # (numpy copies overlapping slices safely)
    rows[-1] = new


def make_estimator(kind: str, ctx: AgentContext) -> Estimator:
    """The estimator the residual is trained and deployed with: ``lstm``, the agent's (the
    shipped LSTM fused with the Kalman filter, :func:`learned.agent_estimator`) or, for quick
    smoke runs, the Kalman ``extrapolate`` alone."""
    if kind == "extrapolate":
        return KalmanExtrapolator(period_s=ctx.period_s)
    if kind != "lstm":
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {kind!r}")
    return agent_estimator(ctx, "lstm")


def agent_dynamics(ctx: AgentContext, rcfg: ResidualCfg) -> ArmDynamics:
    """The agent's nominal model, with the friction feed-forward when ``rcfg`` asks for it."""
    return ArmDynamics(DynamicsCfg(law_friction=True)) if rcfg.law_friction else ctx.dyn()


def load_policy_file(path: Path) -> tuple[NumpyPolicy, ResidualCfg]:
    """A residual policy file and the config its ``.json`` names (not cached)."""
    return _load_policy(Path(path))


def _load_policy(path: Path) -> tuple[NumpyPolicy, ResidualCfg]:
    meta_path = path.with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        rcfg = ResidualCfg.from_dict(dict(meta.get("residual", {})))
    except (ValueError, TypeError) as e:
        raise PolicyFileError(f"policy config {meta_path} is unusable: {e}") from None
    return load_policy(path, rcfg.obs_dim, rcfg.act_dim)[0], rcfg


def shipped_policy(path: Path | None = None) -> tuple[NumpyPolicy, ResidualCfg]:
    """The shipped residual policy (or ``path``) and the config it was trained with, loaded
    once per process; the file's sizes are checked against that config."""
    path = Path(path or weights.shipped("residual_policy.pt")).resolve()
    return weights.cached("residual", path, lambda: _load_policy(path))


@register("drrl", "DR-RL: the LSTM estimator, the nominal law with the follower-side "
          "predictor, and the learned SAC residual torque (Eq. 5)",
          weights=DRRL_WEIGHTS)  # fmt: skip
def _drrl(ctx: AgentContext) -> ResidualAgent:
    policy, rcfg = shipped_policy()
    est = make_estimator("lstm", ctx)
    return ResidualAgent("drrl", est, ctx.nominal, agent_dynamics(ctx, rcfg), rcfg, policy)


def _policy_agent(name: str, file: str, ctx: AgentContext) -> ResidualAgent:
    policy, rcfg = shipped_policy(weights.shipped(file))
    est = make_estimator("lstm", ctx)
    return ResidualAgent(name, est, ctx.nominal, agent_dynamics(ctx, rcfg), rcfg, policy)


@register("drrl-bc", "ablation: the residual's supervised stage alone (the student of the "
          "privileged teacher, on its adaptive cancel)",
          weights=("estimator.pt", BC_FILE))  # fmt: skip
def _drrl_bc(ctx: AgentContext) -> ResidualAgent:
    return _policy_agent("drrl-bc", BC_FILE, ctx)


@register("drrl-bc-size", "ablation: the previous supervised student, which outputs the "
          "friction's size (the plant action) instead of a multiple of the cancel's reading",
          weights=("estimator.pt", BC_SIZE_FILE))  # fmt: skip
def _drrl_bc_size(ctx: AgentContext) -> ResidualAgent:
    return _policy_agent("drrl-bc-size", BC_SIZE_FILE, ctx)


@register("drrl-bc-scale", "ablation: the previous shipped student, a multiple of the "
          "adaptive cancel's friction reading, on the cancel it was trained with (one friction "
          "column, read on all seven joints)", weights=("estimator.pt", BC_SCALE_FILE))  # fmt: skip
def _drrl_bc_scale(ctx: AgentContext) -> ResidualAgent:
    return _policy_agent("drrl-bc-scale", BC_SCALE_FILE, ctx)


@register("drrl-sac", "ablation: the residual's SAC stage from a zero correction on the "
          "disturbance-estimate cancel (the mismatch design's SAC run)",
          weights=("estimator.pt", SAC_FILE))  # fmt: skip
def _drrl_sac(ctx: AgentContext) -> ResidualAgent:
    return _policy_agent("drrl-sac", SAC_FILE, ctx)


def _cancel_agent(name: str, rcfg: ResidualCfg, ctx: AgentContext) -> ResidualAgent:
    """A hand-written cancel alone: ``rcfg``'s residual with no policy."""
    est = make_estimator("lstm", ctx)
    return ResidualAgent(name, est, ctx.nominal, agent_dynamics(ctx, rcfg), rcfg)


@register("drrl-nominal-dob", "drrl-nominal-ff plus minus the follower-side predictor's "
          "disturbance estimate as the residual (hand-written: drrl-sac's cancel with a "
          "zero policy)", weights=("estimator.pt",))  # fmt: skip
def _drrl_nominal_dob(ctx: AgentContext) -> ResidualAgent:
    return _cancel_agent("drrl-nominal-dob", MISMATCH_RESIDUAL, ctx)


@register("drrl-nominal-adapt", "drrl-nominal-ff plus a hand-written adaptive cancel: the "
          "plant's payload, mass and friction read from the disturbance estimate by least "
          "squares with forgetting on the mismatch basis, their torque fed forward (drrl's "
          "cancel with a zero policy)", weights=("estimator.pt",))  # fmt: skip
def _drrl_nominal_adapt(ctx: AgentContext) -> ResidualAgent:
    return _cancel_agent("drrl-nominal-adapt", LEARNED_RESIDUAL, ctx)

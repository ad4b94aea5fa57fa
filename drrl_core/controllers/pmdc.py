"""``pmdc``: the paper's state-of-the-art baseline, PMDC (McCutcheon et al., IROS 2023), as the
DR-RL paper describes it: the SBSP predictor (:mod:`drrl_core.estimators.sbsp`) and a PD law
whose per-joint gains a SAC policy adapts every control step.

Law. PMDC's PD on the SBSP prediction, through :meth:`NominalAgent.command` with per-joint
gains: tau = M(q_f) (Kp e + Kd e_dot) + C qd_f + D qd_f + g(q_f), e = q_hat_l - q_f, with
no acceleration feed-forward (a PD law; SBSP predicts none). For a fair comparison the
follower state is the follower-side predictor's, as for every controller but ``pd``.

Action. a in [-1, 1]^14, every control step: the first 7 set each joint's natural frequency
w, the last 7 its damping ratio zeta, both mapped linearly onto their bounds (``PMDCCfg``: w
in [5, 60] rad/s, zeta in [0.5, 1.5]); Kp = w^2, Kd = 2 zeta w. a = 0 gives w = 32.5 rad/s
and zeta = 1, close to the nominal law's w = 30, critically damped. The gains follow the
action through a first-order filter, u_k = u_(k-1) + beta (a_k - u_(k-1)), beta = 0.1 (a
40 ms time constant): measured on validation references, gains switched at random every step
between their bounds drive the arm out of its joint limits within 2 s (time-varying gains
behind a 104 ms loop), while the same random actions filtered stay on track; without the
filter SAC's exploration kept ending its episodes that way (two 60k/50k-step runs whose
validation return fell after 5k steps). Every gain the filter produces is a convex
combination of in-bound actions, so it stays within the bounds.

Observation (scaled to order one): the follower state the predictor gives, the SBSP
estimate, their differences, the held sample's age and the steps since the SBSP output was
last refreshed (the policy can see how stale its prediction is), both over 60 steps, and the
filter state u (so that the filter and the smoothness term below stay Markov).

Reward. r = clip(1 - ||x_l - x_f|| / e0, -1, 1) - lambda_da mean((a - a_prev)^2), e0 =
0.05 m: the negative task-space tracking error (``record.error_m``) scaled, plus a constant 1
so that every step the arm stays on the track is worth more than ending the episode, minus a
small price on switching gains from one step to the next; a diverged step (which ends it)
costs ``diverge_penalty``. The true leader is known in simulation, so the error is the true
one. The smoothness term and the filter are ours (see Action).

The shipped files (``weights/pmdc_sbsp.pt`` and ``weights/pmdc_policy.pt``, each with its
``.json``) are loaded once per process; training swaps in its own with :func:`using`.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import gymnasium as gym
import numpy as np

from drrl_core import panda
from drrl_core.controllers.nominal import NominalAgent, NominalCfg
from drrl_core.controllers.registry import AgentContext, register
from drrl_core.dynamics import ArmDynamics
from drrl_core.estimators.sbsp import FastSBSP, SBSPEstimator, load_sbsp
from drrl_core.leader import LeaderSource
from drrl_core.loop import StepRecord
from drrl_core.observation import OBS_LIMIT, observation, tracking_features
from drrl_core.policy_io import WEIGHTS_DIR, NumpyPolicy, PolicyFileError, load_policy

N = panda.NUM_JOINTS
SBSP_FILE = WEIGHTS_DIR / "pmdc_sbsp.pt"
POLICY_FILE = WEIGHTS_DIR / "pmdc_policy.pt"
_STEP_SCALE = 1.0 / 60.0  # ages in steps: the largest paper delay is 60


@dataclass(frozen=True)
class PMDCCfg:
    """Gain bounds and reward of PMDC's adaptive PD."""

    w_range_rad_s: tuple[float, float] = (5.0, 60.0)
    """Bounds of each joint's natural frequency w: Kp = w^2."""
    zeta_range: tuple[float, float] = (0.5, 1.5)
    """Bounds of each joint's damping ratio: Kd = 2 zeta w."""
    error_scale_m: float = 0.05
    """e0 of the reward's tracking term clip(1 - error / e0, -1, 1)."""
    gain_filter: float = 0.1
    """beta of the first-order filter u_k = u_(k-1) + beta (a_k - u_(k-1)) the gains follow
    (1: the raw action every step)."""
    smooth_penalty: float = 0.25
    """lambda_da: price of mean((a - a_prev)^2), the step-to-step change of the action."""
    diverge_penalty: float = -100.0
    """Reward of the step at which the arm diverges (the episode ends there)."""

    def __post_init__(self) -> None:
        lo, hi = self.w_range_rad_s
        if not (0 < lo < hi):
            raise ValueError(f"PMDCCfg.w_range_rad_s must be 0 < lo < hi, got {self.w_range_rad_s}")
        zlo, zhi = self.zeta_range
        if not (0 < zlo < zhi):
            raise ValueError(f"PMDCCfg.zeta_range must be 0 < lo < hi, got {self.zeta_range}")
        if not self.error_scale_m > 0:
            raise ValueError(f"PMDCCfg.error_scale_m must be > 0, got {self.error_scale_m}")
        if not (0 < self.gain_filter <= 1):
            raise ValueError(f"PMDCCfg.gain_filter must be in (0, 1], got {self.gain_filter}")
        if self.smooth_penalty < 0:
            raise ValueError("PMDCCfg.smooth_penalty must be >= 0")
        if self.diverge_penalty > 0:
            raise ValueError("PMDCCfg.diverge_penalty must be <= 0")

    obs_dim = 6 * N + 2 + 2 * N
    act_dim = 2 * N

    def gains(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint (Kp, Kd) of ``action`` in [-1, 1]^14 (clipped), within the bounds."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        u = 0.5 * (a + 1.0)
        (lo, hi), (zlo, zhi) = self.w_range_rad_s, self.zeta_range
        w = lo + u[:N] * (hi - lo)
        zeta = zlo + u[N:] * (zhi - zlo)
        return w * w, 2.0 * zeta * w

    @classmethod
    def from_dict(cls, d: dict) -> PMDCCfg:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


class PMDCAgent(NominalAgent):
    """PD on the SBSP estimate with the gains of ``policy`` (None while training: the
    environment supplies the action; a = 0 when acting alone)."""

    def __init__(
        self,
        est: SBSPEstimator,
        cfg: NominalCfg,
        dyn: ArmDynamics,
        pcfg: PMDCCfg = PMDCCfg(),
        policy: NumpyPolicy | None = None,
        name: str = "pmdc",
    ):
        super().__init__(name, est, replace(cfg, acceleration_feedforward=False), dyn)
        self.pcfg = pcfg
        self.policy = policy
        self.observation_space = gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, (pcfg.obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (pcfg.act_dim,), np.float32)

    def reset(self, q0: np.ndarray) -> np.ndarray:
        self.last_kp, self.last_kd = self.pcfg.gains(np.zeros(self.pcfg.act_dim))
        self.prev_action = np.zeros(self.pcfg.act_dim)
        self.gain_state = np.zeros(self.pcfg.act_dim)
        self._da = np.zeros(self.pcfg.act_dim)
        return super().reset(q0)

    def policy_observation(self) -> np.ndarray:
        obs = self._obs
        stale = obs.step - self.estimator.last_update_step
        ages = [_STEP_SCALE * obs.sample.age_steps, _STEP_SCALE * stale]
        return observation(tracking_features(self.info) + [ages, self.gain_state])

    def command_from_action(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.gain_state = self.gain_state + self.pcfg.gain_filter * (a - self.gain_state)
        kp, kd = self.pcfg.gains(self.gain_state)
        self.last_kp, self.last_kd = kp, kd
        self._da = a - self.prev_action
        self.prev_action = a
        return self.command(kp=kp, kd=kd)

    def act(self, obs) -> np.ndarray:
        self.prepare(obs)
        if self.policy is None:
            return self.command_from_action(np.zeros(self.pcfg.act_dim))
        return self.command_from_action(self.policy(self.policy_observation()))

    def reward(self, record: StepRecord, action: np.ndarray, leader: LeaderSource) -> float:
        return pmdc_reward(self.pcfg, record, self._da)


def pmdc_reward(pcfg: PMDCCfg, record: StepRecord, da: np.ndarray) -> float:
    """The reward of the step ``record`` describes, ``da`` the action's change (module
    docstring)."""
    if record.diverged or not np.isfinite(record.error_m):
        return pcfg.diverge_penalty
    track = float(np.clip(1.0 - record.error_m / pcfg.error_scale_m, -1.0, 1.0))
    return track - pcfg.smooth_penalty * float(np.mean(np.square(da)))


# ---------------------------------------------------------------------------------------
# Shipped weights, loaded once per process

_CACHE: dict[tuple[Path, Path], tuple[FastSBSP, NumpyPolicy, PMDCCfg]] = {}
_OVERRIDE: list[tuple[FastSBSP, NumpyPolicy | None, PMDCCfg]] = []


def load_pmdc(
    sbsp_file: Path = SBSP_FILE, policy_file: Path = POLICY_FILE
) -> tuple[FastSBSP, NumpyPolicy, PMDCCfg]:
    """The SBSP ensemble, the gain policy and its config; errors name the file."""
    key = (Path(sbsp_file).resolve(), Path(policy_file).resolve())
    if key not in _CACHE:
        model, _ = load_sbsp(key[0])
        meta_path = key[1].with_suffix(".json")
        if not meta_path.is_file():
            raise PolicyFileError(f"PMDC policy config not found: {meta_path}")
        try:
            import json

            pcfg = PMDCCfg.from_dict(json.loads(meta_path.read_text())["pmdc"])
        except (ValueError, KeyError, TypeError) as e:
            raise PolicyFileError(f"PMDC policy config {meta_path} is unreadable: {e}") from None
        policy, _ = load_policy(key[1], pcfg.obs_dim, pcfg.act_dim)
        _CACHE[key] = (model, policy, pcfg)
    return _CACHE[key]


@contextmanager
def using(model: FastSBSP, policy: NumpyPolicy | None, pcfg: PMDCCfg = PMDCCfg()):
    """Build ``pmdc`` on these instead of the shipped files (training's validation)."""
    _OVERRIDE.append((model, policy, pcfg))
    try:
        yield
    finally:
        _OVERRIDE.pop()


def make_pmdc(ctx: AgentContext, adaptive: bool = True) -> PMDCAgent:
    model, policy, pcfg = _OVERRIDE[-1] if _OVERRIDE else load_pmdc()
    name = "pmdc" if adaptive else "pmdc-fixed"
    return PMDCAgent(SBSPEstimator(model), ctx.nominal, ctx.dyn(), pcfg,
                     policy if adaptive else None, name)  # fmt: skip


@register("pmdc", "PMDC (IROS 2023), the paper's SOTA baseline: PD on the SBSP state-buffer "
          "prediction with per-joint gains adapted every step by a SAC policy")  # fmt: skip
def _pmdc(ctx: AgentContext) -> PMDCAgent:
    return make_pmdc(ctx)


@register("pmdc-fixed", "pmdc without the gain policy: PD on the SBSP prediction with the "
          "fixed gains of a = 0 (w = 32.5 rad/s, zeta = 1; ablation)")  # fmt: skip
def _pmdc_fixed(ctx: AgentContext) -> PMDCAgent:
    return make_pmdc(ctx, adaptive=False)


def config_dict(pcfg: PMDCCfg) -> dict:
    return asdict(pcfg)

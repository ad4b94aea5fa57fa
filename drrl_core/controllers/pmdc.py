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

The shipped files (``weights/pmdc_sbsp.pt`` and ``weights/pmdc_policy.pt``, each with its
``.json``) are loaded once per process (:mod:`drrl_core.controllers.weights`); training swaps
in its own with :func:`using`. The reward and the gym spaces are training's
(:mod:`drrl_core.training.pmdc`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from drrl_core import panda
from drrl_core.controllers import weights
from drrl_core.controllers.nominal import NominalAgent, NominalCfg
from drrl_core.controllers.observation import observation, tracking_features
from drrl_core.controllers.registry import AgentContext, register
from drrl_core.dynamics import ArmDynamics
from drrl_core.estimators.sbsp import FastSBSP, SBSPEstimator, load_sbsp
from drrl_core.policy_io import NumpyPolicy, PolicyFileError, load_policy

N = panda.NUM_JOINTS
_STEP_SCALE = 1.0 / 60.0  # ages in steps: the largest paper delay is 60

PMDC_WEIGHTS = ("pmdc_sbsp.pt", "pmdc_policy.pt")


@dataclass(frozen=True)
class PMDCCfg:
    """Gain bounds and gain filter of PMDC's adaptive PD."""

    w_range_rad_s: tuple[float, float] = (5.0, 60.0)
    """Bounds of each joint's natural frequency w: Kp = w^2."""
    zeta_range: tuple[float, float] = (0.5, 1.5)
    """Bounds of each joint's damping ratio: Kd = 2 zeta w."""
    gain_filter: float = 0.1
    """beta of the first-order filter u_k = u_(k-1) + beta (a_k - u_(k-1)) the gains follow
    (1: the raw action every step)."""

    def __post_init__(self) -> None:
        lo, hi = self.w_range_rad_s
        if not (0 < lo < hi):
            raise ValueError(f"PMDCCfg.w_range_rad_s must be 0 < lo < hi, got {self.w_range_rad_s}")
        zlo, zhi = self.zeta_range
        if not (0 < zlo < zhi):
            raise ValueError(f"PMDCCfg.zeta_range must be 0 < lo < hi, got {self.zeta_range}")
        if not (0 < self.gain_filter <= 1):
            raise ValueError(f"PMDCCfg.gain_filter must be in (0, 1], got {self.gain_filter}")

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
        """The fields of this config in ``d`` (a policy file's ``pmdc`` block, which may also
        hold the reward's weights it was trained with)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()
                      if k in names})  # fmt: skip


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

    def reset(self, q0: np.ndarray) -> np.ndarray:
        self.last_kp, self.last_kd = self.pcfg.gains(np.zeros(self.pcfg.act_dim))
        self.prev_action = np.zeros(self.pcfg.act_dim)
        self.gain_state = np.zeros(self.pcfg.act_dim)
        self.action_change = np.zeros(self.pcfg.act_dim)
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
        self.action_change = a - self.prev_action  # what training's smoothness term prices
        self.prev_action = a
        return self.command(kp=kp, kd=kd)

    def act(self, obs) -> np.ndarray:
        self.prepare(obs)
        if self.policy is None:
            return self.command_from_action(np.zeros(self.pcfg.act_dim))
        return self.command_from_action(self.policy(self.policy_observation()))


# ---------------------------------------------------------------------------------------
# Shipped weights, loaded once per process

PMDCFiles = tuple[FastSBSP, NumpyPolicy | None, PMDCCfg]


def _load(sbsp_file: Path, policy_file: Path) -> PMDCFiles:
    model, _ = load_sbsp(sbsp_file)
    meta_path = policy_file.with_suffix(".json")
    if not meta_path.is_file():
        raise PolicyFileError(f"PMDC policy config not found: {meta_path}")
    try:
        pcfg = PMDCCfg.from_dict(json.loads(meta_path.read_text())["pmdc"])
    except (ValueError, KeyError, TypeError) as e:
        raise PolicyFileError(f"PMDC policy config {meta_path} is unreadable: {e}") from None
    policy, _ = load_policy(policy_file, pcfg.obs_dim, pcfg.act_dim)
    return model, policy, pcfg


def load_pmdc(sbsp_file: Path | None = None, policy_file: Path | None = None) -> PMDCFiles:
    """The SBSP ensemble, the gain policy and its config (default: the shipped files), loaded
    once per process; errors name the file."""
    sbsp_file = sbsp_file or weights.shipped("pmdc_sbsp.pt")
    policy_file = policy_file or weights.shipped("pmdc_policy.pt")
    key = (Path(sbsp_file).resolve(), Path(policy_file).resolve())
    return weights.cached("pmdc", key, lambda: _load(*key))


def using(model: FastSBSP, policy: NumpyPolicy | None, pcfg: PMDCCfg = PMDCCfg()):
    """Build ``pmdc`` on these instead of the shipped files (training's validation)."""
    return weights.override("pmdc", (model, policy, pcfg))


def make_pmdc(ctx: AgentContext, adaptive: bool = True) -> PMDCAgent:
    model, policy, pcfg = load_pmdc()
    name = "pmdc" if adaptive else "pmdc-fixed"
    return PMDCAgent(SBSPEstimator(model), ctx.nominal, ctx.dyn(), pcfg,
                     policy if adaptive else None, name)  # fmt: skip


@register("pmdc", "PMDC (IROS 2023), the paper's SOTA baseline: PD on the SBSP state-buffer "
          "prediction with per-joint gains adapted every step by a SAC policy",
          weights=PMDC_WEIGHTS)  # fmt: skip
def _pmdc(ctx: AgentContext) -> PMDCAgent:
    return make_pmdc(ctx)


@register("pmdc-fixed", "pmdc without the gain policy: PD on the SBSP prediction with the "
          "fixed gains of a = 0 (w = 32.5 rad/s, zeta = 1; ablation)",
          weights=PMDC_WEIGHTS)  # fmt: skip
def _pmdc_fixed(ctx: AgentContext) -> PMDCAgent:
    return make_pmdc(ctx, adaptive=False)

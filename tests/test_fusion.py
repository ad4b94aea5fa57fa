"""The innovation-weighted fusion: known answers with arms whose errors are set by hand."""

import numpy as np
import pytest

from drrl_core.channel import Received
from drrl_core.estimators.base import EstimatorInput, LeaderEstimate
from drrl_core.estimators.fusion import FusionCfg, InnovationFusion
from drrl_core.estimators.kalman import KalmanExtrapolator

DELAY, LEAD = 30, 13


def truth(step: int, moving: bool) -> tuple[np.ndarray, np.ndarray]:
    """The leader's (q, qd): joint 0 on a sine (or at rest), the others still."""
    q, qd = np.zeros(7), np.zeros(7)
    if moving:
        q[0] = 0.3 * np.sin(2.0 * step * 0.004)
        qd[0] = 0.6 * np.cos(2.0 * step * 0.004)
    return q, qd


class Scripted:
    """An arm that answers the truth at the target time plus ``bias`` (rad, and rad/s)."""

    privileged = False

    def __init__(self, name: str, bias: float, moving_only: bool = False):
        self.name, self.bias, self.moving_only = name, bias, moving_only

    def reset(self, q0):
        pass

    def estimate(self, inp: EstimatorInput) -> LeaderEstimate:
        q, qd = truth(inp.step + inp.lead_steps, self.moving)
        return LeaderEstimate(q + self.bias, qd + self.bias, np.zeros(7))


def run(fusion: InnovationFusion, steps: int, moving: bool, start: int = 0):
    """Feed ``steps`` ticks of a constant-delay channel; the last fused estimate's error."""
    for arm in (fusion.base, fusion.correction):
        if isinstance(arm, Scripted):
            arm.moving = moving
    err = None
    for k in range(start, start + steps):
        j = max(k - DELAY, -1)
        sample = Received(*truth(j, moving), j, k - j, True)
        est = fusion.estimate(EstimatorInput(k, sample, LEAD))
        err = est.q - truth(k + LEAD, moving)[0]
    return err


def test_the_better_arm_wins_each_way():
    # A right network and a biased base: the weight goes to 1 and the bias disappears.
    f = InnovationFusion(Scripted("base", 0.01), Scripted("net", 0.0), FusionCfg(memory_s=0.2))
    f.reset(np.zeros(7))
    err = run(f, 1000, moving=True)
    assert f.weight[0] > 0.99 and f.weight[1] > 0.95  # (velocities: a 10x larger eps)
    assert np.max(np.abs(err)) < 1e-4
    # Swapped: the biased arm is the correction and gets no weight.
    f = InnovationFusion(Scripted("base", 0.0), Scripted("net", 0.01), FusionCfg(memory_s=0.2))
    f.reset(np.zeros(7))
    err = run(f, 1000, moving=True)
    assert np.all(f.weight < 1e-3)
    assert np.max(np.abs(err)) < 1e-5


def test_a_biased_network_at_rest_never_reaches_the_estimate():
    """The LSTM's failure the issue measured (14-15 mm at rest off-centre) against a Kalman
    filter, which is exact for a still leader: the fused estimate is the Kalman filter's."""
    q0 = truth(0, False)[0]
    f = InnovationFusion(KalmanExtrapolator(), Scripted("net", 0.02), FusionCfg())
    f.reset(q0)
    err = run(f, 600, moving=False)
    assert np.max(np.abs(err)) < 1e-9
    assert np.all(f.weight == 0.0)


def test_the_weight_follows_a_change_of_regime():
    """A network that is right while the leader moves, biased once it stops: the weight
    leaves 1 within a few memory time constants."""

    class RightWhenMoving(Scripted):
        def estimate(self, inp):
            q, qd = truth(inp.step + inp.lead_steps, self.moving)
            bias = 0.0 if self.moving else 0.02
            return LeaderEstimate(q + bias, qd + bias, np.zeros(7))

    cfg = FusionCfg(memory_s=0.25)
    f = InnovationFusion(Scripted("base", 0.005), RightWhenMoving("net", 0.0), cfg)
    f.reset(np.zeros(7))
    run(f, 1000, moving=True)
    assert f.weight[0] > 0.99 and f.weight[1] > 0.8
    run(f, 1000, moving=False, start=1000)  # 4 s = 16 time constants at rest
    assert np.all(f.weight < 0.3)


class SwitchesAt(Scripted):
    """A network exact until step ``at`` and 0.01 rad off from then on (or the reverse)."""

    def __init__(self, at: int, exact_first: bool):
        super().__init__("net", 0.0)
        self.at, self.exact_first = at, exact_first

    def estimate(self, inp):
        q, qd = truth(inp.step + inp.lead_steps, True)
        bias = 0.01 if (inp.step >= self.at) == self.exact_first else 0.0
        return LeaderEstimate(q + bias, qd + bias, np.zeros(7))


def _switch_time_s(cfg: FusionCfg, exact_first: bool) -> float:
    """Seconds from the network's change (at 6 s, the Kalman arm 0.004 rad off throughout)
    until the fused position weight has followed the right arm (below 0.1, or above 0.9)."""
    at = 1500
    base = Scripted("base", 0.004)
    base.moving = True
    f = InnovationFusion(base, SwitchesAt(at, exact_first), cfg)
    f.reset(np.zeros(7))
    for k in range(at + 750):
        j = max(k - DELAY, -1)
        f.estimate(EstimatorInput(k, Received(*truth(j, True), j, k - j, True), LEAD))
        if k == at - 1:
            assert (f.weight[0] > 0.99) if exact_first else (f.weight[0] < 0.01)
        followed = (f.weight[0] < 0.1) if exact_first else (f.weight[0] > 0.9)
        if k >= at and followed:
            return (k - at) * 0.004
    return float("inf")


@pytest.mark.parametrize("exact_first", [True, False], ids=["goes-wrong", "comes-right"])
def test_the_selecting_fusion_follows_the_exact_arm_within_half_a_second(exact_first):
    """The issue's known answer: one arm exact, the other off, and then the other way round.
    The first evidence reaches the fusion 0.17 s after the change (the samples' 120 ms delay
    and the 52 ms lead); with the selection (0.1 s) the weight has followed within 0.5 s,
    where the least-squares weight alone takes over a second or does not follow in 3 s."""
    fast = _switch_time_s(FusionCfg(select_memory_s=0.1), exact_first)
    slow = _switch_time_s(FusionCfg(), exact_first)
    assert fast <= 0.5 and slow > 1.0, (fast, slow)


def test_a_zero_threshold_is_the_plain_least_squares_weight():
    f = InnovationFusion(Scripted("base", 0.01), Scripted("net", 0.0), FusionCfg(threshold=0.0))
    f.reset(np.zeros(7))
    run(f, 500, moving=True)
    assert f.weight[0] > 0.99


def test_velocities_get_weight_only_where_positions_do():
    """A network right about velocities and biased in position: its velocities are not used
    while its positions earn nothing (the gate)."""

    class RightVelocity(Scripted):
        def estimate(self, inp):
            q, qd = truth(inp.step + inp.lead_steps, True)
            return LeaderEstimate(q + 0.01, qd, np.zeros(7))

    f = InnovationFusion(Scripted("base", 0.0), RightVelocity("net", 0.0), FusionCfg(memory_s=0.2))
    f.reset(np.zeros(7))
    run(f, 1000, moving=True)
    assert f.weight[0] < 1e-3 and f.weight[1] <= 3 * f.weight[0]


@pytest.mark.parametrize(
    "kw,field",
    [
        ({"memory_s": 0.0}, "memory_s"),
        ({"agree_rad": float("nan")}, "agree_rad"),
        ({"ring_steps": 1}, "ring_steps"),
        ({"threshold": 0.5}, "threshold"),
        ({"select_memory_s": 0.0}, "select_memory_s"),
    ],  # fmt: skip
)
def test_bad_config_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        FusionCfg(**kw)


# -- the shipped estimator with a leader at rest ---------------------------------------------

# A grid over the playground's workspace (drrl_core.operator: z 0.05-0.8 m, at least 0.2 m
# from the base axis, within 0.7 m of the shoulder): low, high, to either side, near and far.
REST_GRID_M = [
    (0.4, 0.0, 0.4),
    (0.3, 0.3, 0.15),
    (0.3, -0.3, 0.15),
    (0.55, 0.2, 0.2),
    (0.25, -0.15, 0.6),
    (0.5, -0.35, 0.45),
    (0.6, 0.0, 0.1),
    (0.2, 0.25, 0.35),
]
REST_STEPS = 750  # 3 s


@pytest.fixture(scope="module")
def rest_paths():
    from drrl_core import ik, references

    solver = ik.LeaderIK()
    return [ik.solve_path(references.rest(p), REST_STEPS + 100, 0.004, solver) for p in REST_GRID_M]


@pytest.mark.slow
def test_a_leader_at_rest_is_held_anywhere_in_the_workspace(rest_paths):
    """The issue's measurement: the network alone held 14-15 mm (max 22) at rest low and to
    the side (up to 23 mm on this grid). With the fusion the agent holds every grid point
    within 1 mm (drrl adds its residual on the same estimate)."""
    controller = "drrl-nominal"
    from drrl_core.evaluate import simulate
    from drrl_core.loop import LoopCfg

    for point, path in zip(REST_GRID_M, rest_paths, strict=True):
        res = simulate(controller, LoopCfg(delay="paper-var"), path, REST_STEPS, seed=3)
        err = res.trace.error_m
        assert not res.metrics["diverged"], point
        assert np.max(err[REST_STEPS // 2 :]) < 1e-3, (point, float(np.max(err)))

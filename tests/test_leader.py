import numpy as np

from drrl_core import leader
from drrl_core.ik import LeaderIK
from drrl_core.leader import LiveLeader


def test_a_rest_solved_before_is_the_same_configuration_without_a_new_solve(monkeypatch):
    """The playground builds a new leader at each network or controller change; its rest
    configuration on a target solved before is remembered, the same to the bit."""
    rest_solves = []
    solve = LeaderIK.solve

    def counted(self, target_m, iterations=None, dt_s=1.0):
        if iterations == 200:
            rest_solves.append(np.asarray(target_m).copy())
        return solve(self, target_m, iterations, dt_s)

    monkeypatch.setattr(LeaderIK, "solve", counted)
    monkeypatch.setattr(leader, "_rest_solves", {})
    here = np.array([0.45, 0.123, 0.35])
    first = LiveLeader(lambda t: here)
    again = LiveLeader(lambda t: here)
    assert len(rest_solves) == 1
    for k in (0, 5):
        first.advance(k)
        again.advance(k)
        assert first.state(k)[0].tobytes() == again.state(k)[0].tobytes()
        assert first.tcp_m(k).tobytes() == again.tcp_m(k).tobytes()
    elsewhere = LiveLeader(lambda t: here + [0.0, 0.05, 0.0])
    assert len(rest_solves) == 2
    assert not np.allclose(elsewhere.state(0)[0], first.state(0)[0])
    # Remembered or solved anew, the same configuration.
    monkeypatch.setattr(leader, "_rest_solves", {})
    fresh = LiveLeader(lambda t: here)
    assert len(rest_solves) == 3
    assert fresh.state(0)[0].tobytes() == first.state(0)[0].tobytes()


def test_the_remembered_rests_are_bounded(monkeypatch):
    monkeypatch.setattr(leader, "_rest_solves", {})
    for i in range(leader.REST_SOLVES_KEPT + 3):
        LiveLeader(lambda t, y=0.1 + 0.005 * i: np.array([0.45, y, 0.35]))
    assert len(leader._rest_solves) == leader.REST_SOLVES_KEPT

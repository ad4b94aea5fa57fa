import numpy as np
import pytest

from drrl_core import ik, references
from drrl_core.references import ReferenceError


def test_ik_tracks_lissajous_within_1mm(lissajous_path_10s):
    p = lissajous_path_10s
    miss = np.linalg.norm(p.x_m - p.x_ref_m, axis=1)
    assert miss.max() < 1e-3
    # Tool pointing down, start at rest.
    assert np.abs(p.qd[0]).max() < 1e-3


def test_path_derivatives_are_consistent_central_differences(lissajous_path_10s):
    p = lissajous_path_10s
    k = 1000
    np.testing.assert_allclose(p.qd[k], (p.q[k + 1] - p.q[k - 1]) / (2 * p.dt_s))
    # Integrating the velocity reproduces the positions (no lag).
    q_int = p.q[0] + np.cumsum(p.qd[:-1] * p.dt_s, axis=0)
    assert np.abs(q_int[-1] - p.q[-1]).max() < 5e-3


def test_unreachable_reference_names_time_and_point(tmp_path):
    f = tmp_path / "far.csv"
    f.write_text("t,x,y,z\n0,0.4,0,0.4\n1,0.4,0,0.4\n2,1.5,0,0.4\n")
    ref = references.parse_trajectory(f"csv:{f}")
    with pytest.raises(ReferenceError, match=r"unreachable at t=(\d+\.\d+) s: point \[") as e:
        ik.solve_path(ref, 1000, 0.004)
    t = float(e.value.args[0].split("t=")[1].split(" ")[0])
    assert 1.0 < t < 4.0  # the ramped clock reaches the far row after t = 1 s

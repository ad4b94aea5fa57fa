import numpy as np
import pytest

from drrl_core.metrics import estimate_rmse_rad, summarise, tracking_metrics


def test_tracking_metrics_by_hand():
    err = np.array([0.0, 1.0, 2.0, 3.0])
    lq = np.zeros((4, 2))
    fq = np.array([[3.0, 4.0], [0, 0], [0, 0], [0, 0]])
    tau = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [0.0, 0.0]])
    m = tracking_metrics(err, lq, fq, tau, diverged=False)
    assert m["mean_m"] == 1.5 and m["max_m"] == 3.0
    assert m["std_m"] == pytest.approx(np.std(err))
    assert m["p95_m"] == pytest.approx(2.85)
    assert m["joint_rmse_rad"] == pytest.approx(np.sqrt(25 / 4))
    assert m["chatter_nm"] == pytest.approx(np.sqrt((25 + 0 + 25) / 3))
    assert m["diverged"] is False
    with pytest.raises(ValueError):
        tracking_metrics(np.array([]), lq[:0], fq[:0], tau[:0], False)


def test_estimate_rmse():
    assert estimate_rmse_rad(np.array([[3.0, 4.0], [0, 0]]), np.zeros((2, 2))) == pytest.approx(
        np.sqrt(12.5)
    )


def test_summary_means_over_seeds():
    def run(seed, mean, diverged=False):
        m = dict(
            mean_m=mean,
            p95_m=mean,
            max_m=mean,
            std_m=0.0,
            chatter_nm=1.0,
            joint_rmse_rad=0.0,
            diverged=diverged,
        )
        return dict(
            controller="pd", delay="none", trajectory="t", receiver="resample", seed=seed, metrics=m
        )

    (row,) = summarise([run(0, 1.0), run(1, 3.0, True)])
    assert row["mean_m"] == 2.0 and row["mean_m_seed_std"] == 1.0
    assert row["diverged_runs"] == 1 and row["runs"] == 2

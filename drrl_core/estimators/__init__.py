"""Leader-state estimators behind one protocol (:mod:`drrl_core.estimators.base`)."""

from drrl_core.estimators.base import Estimator, EstimatorInput, LeaderEstimate, LeaderTruth
from drrl_core.estimators.kalman import KalmanCfg, KalmanExtrapolator
from drrl_core.estimators.simple import HoldEstimator, OracleEstimator

__all__ = [
    "Estimator",
    "EstimatorInput",
    "HoldEstimator",
    "KalmanCfg",
    "KalmanExtrapolator",
    "LeaderEstimate",
    "LeaderTruth",
    "OracleEstimator",
]

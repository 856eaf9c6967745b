"""fusion: SE(2) state estimation for ground robots.

`Estimator` fuses SE(2) increments with covariance (visual odometry, any odometry), wheel
odometry, a rate gyro, ranges to known anchors and absolute fixes, on an EKF (filterpy) or a GTSAM
pose graph (iSAM2 or a fixed-lag smoother), and keeps a relative point-goal up to date.
"""

from . import metrics, se2
from .config import Backend, EstimatorConfig, LatePolicy
from .ekf import Innovation
from .estimator import Estimator
from .measurements import DiscreteAction, action_increment, wheel_increment
from .results import GoalEstimate, Recovery, SourceHealth, State

__all__ = [
    "Backend",
    "DiscreteAction",
    "Estimator",
    "EstimatorConfig",
    "GoalEstimate",
    "Innovation",
    "LatePolicy",
    "Recovery",
    "SourceHealth",
    "State",
    "action_increment",
    "metrics",
    "se2",
    "wheel_increment",
]

"""What the estimator returns: the state, the point-goal and per-source health."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["State", "GoalEstimate", "SourceHealth", "SourceCounts", "Recovery"]


@dataclass(frozen=True)
class State:
    """Estimate at stamp `t` (s).

    pose: (x, y, yaw) of the body in the world frame (the frame of the reset pose's parent);
    cov: 3x3 covariance over additive perturbations of (x, y, yaw) in the world frame;
    gyro_bias: rad/s, with variance `gyro_bias_var`.
    velocity (2,), m/s, world frame, with 2x2 `velocity_cov`; accel_bias (2,), m/s^2, body
    frame, with 2x2 `accel_bias_cov`; accel_scale (2,), the accelerometer's scale-factor error
    per body axis (dimensionless), with 2x2 `accel_scale_cov`: only once accelerations or
    zero-velocity updates arrived (None before).
    """

    t: float
    pose: np.ndarray
    cov: np.ndarray
    gyro_bias: float
    gyro_bias_var: float
    velocity: np.ndarray | None = None
    velocity_cov: np.ndarray | None = None
    accel_bias: np.ndarray | None = None
    accel_bias_cov: np.ndarray | None = None
    accel_scale: np.ndarray | None = None
    accel_scale_cov: np.ndarray | None = None


@dataclass(frozen=True)
class GoalEstimate:
    """The point-goal in the current body frame (x forward, y left), metres.

    cov is its 2x2 covariance, propagated from the pose covariance (the goal itself is known
    exactly in the world frame). distance (m) and bearing (rad, counter-clockwise from x) are
    given with their first-order variances.
    """

    xy: np.ndarray
    cov: np.ndarray
    distance: float
    bearing: float
    distance_var: float
    bearing_var: float


@dataclass(frozen=True)
class SourceHealth:
    """Per-source bookkeeping.

    accepted / rejected: measurements fused / refused by the gate or as too late (`late` counts the
    latter); last_nis: normalised innovation squared of the last gated measurement (None if none);
    last_stamp: the newest stamp seen from this source.
    """

    accepted: int
    rejected: int
    late: int
    last_nis: float | None
    last_stamp: float | None


@dataclass(frozen=True)
class Recovery:
    """One gate recovery (`EstimatorConfig.gate_recovery`): `refused` of the last `of` fixes of
    `source` were refused, so the pose covariance was widened at node `t` (s) by sigma_xy (m, on
    x and y) and sigma_yaw (rad) and the fixes from `t` on were gated again."""

    t: float
    source: str
    refused: int
    of: int
    sigma_xy: float
    sigma_yaw: float


@dataclass
class SourceCounts:
    """Running decision counts of one source: fused, refused (gate or age), and refused as late."""

    accepted: int = 0
    rejected: int = 0
    late: int = 0

    def count(self, accepted: bool | None) -> None:
        """Count one gating decision (None, a measurement the filter could not use, is a refusal)."""
        if accepted:
            self.accepted += 1
        else:
            self.rejected += 1

    def count_late(self) -> None:
        self.rejected += 1
        self.late += 1

    def copy(self) -> "SourceCounts":
        return replace(self)

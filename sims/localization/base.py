"""The localization seam between the simulator and the navigation policy.

A `Localizer` turns what one `PointNavEnv.step` reports into an estimated pose and an estimated
point-goal. Frames (REP-103; metres, radians):
- the estimate's world frame is the episode start frame: the body frame at reset, so the start
  pose is (0, 0, 0) unless `reset` is given another one;
- `pose()` is the body pose (x, y, yaw) in that frame;
- `goal()` is the goal in the current estimated body frame; it updates as
  g_t1 = inverse(increment) * g_t0, i.e. g_body = inverse(pose) * g_world.

Only `OracleLocalizer` may read the true pose (or `StepResult.true_delta`); every other localizer
sees only the action, the collision flag, the observations and the IMU and wheel readings.
"""

from __future__ import annotations

import abc
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike

from fusion import se2
from fusion.measurements import FORWARD_STEP, TURN_STEP
from sims.world.types import Action, Observation, StepResult

__all__ = ["NOMINAL_MOTION", "LocalizationMode", "Localizer", "IntegratingLocalizer", "as_pose", "as_point"]

NOMINAL_MOTION: dict[Action, tuple[float, float, float]] = {
    Action.STOP: (0.0, 0.0, 0.0),
    Action.FORWARD: (FORWARD_STEP, 0.0, 0.0),
    Action.LEFT: (0.0, 0.0, TURN_STEP),
    Action.RIGHT: (0.0, 0.0, -TURN_STEP),
}
"""Commanded SE(2) increment (dx, dy, dyaw) of each action in the body frame at t0."""


class LocalizationMode(Enum):
    """Which source drives the pose and goal estimate (FUSED: VO + IMU + wheels)."""

    ORACLE = "oracle"
    BLIND = "blind"
    WHEEL_IMU = "wheel_imu"
    VO = "vo"
    FUSED = "fused"


class Localizer(abc.ABC):
    """Estimated pose and point-goal of one episode (frames in the module docstring)."""

    name: str = "localizer"

    @abc.abstractmethod
    def reset(self, goal_xy: ArrayLike, start_pose: ArrayLike = (0.0, 0.0, 0.0), t: float = 0.0) -> None:
        """Start an episode at time `t` (s), at `start_pose` in the estimate's world frame, with the
        goal `goal_xy` (m) in the start body frame (the PointGoal sensor's reading at reset)."""

    @abc.abstractmethod
    def update(self, step: StepResult, prev_obs: Observation) -> None:
        """Consume one step: `step` is what `PointNavEnv.step` returned, `prev_obs` the observation
        before the action (for frame-to-frame odometry)."""

    @abc.abstractmethod
    def pose(self) -> np.ndarray:
        """Estimated body pose (x, y, yaw), shape (3,), in the estimate's world frame."""

    @abc.abstractmethod
    def goal(self) -> np.ndarray:
        """Estimated goal (x, y), shape (2,), in the current estimated body frame, metres."""

    def covariance(self) -> np.ndarray | None:
        """3x3 covariance of `pose()` over (x, y, yaw) in the estimate's world frame, or None for
        localizers that keep no uncertainty."""
        return None

    def accel_scale(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The accelerometer's learned scale-factor error (2,) and its 2x2 covariance, for
        localizers that fuse the accelerometer; None for the others."""
        return None

    def health(self) -> dict[str, dict] | None:
        """Per measurement source of a fusing localizer: {"accepted", "rejected", "late"} counts
        (`fusion.Estimator.health`); None for the others."""
        return None

    def flush(self) -> None:
        """Fuse what is still in flight at the end of an episode (a background refinement's last
        alignment); a no-op for localizers that fuse each step as it comes."""

    def vo_prediction(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The VO increment (dx, dy, dyaw) and its 3x3 covariance of the last update, as the VO
        front end gave them (before any inflation), or None when the last update used no VO."""
        return None


class IntegratingLocalizer(Localizer):
    """Shared state of localizers that keep a pose and a fixed world-frame goal: a subclass's
    `update` composes `self._pose` with its increment."""

    def __init__(self) -> None:
        self._pose = np.zeros(3)
        self._goal_world = np.zeros(2)

    def reset(self, goal_xy: ArrayLike, start_pose: ArrayLike = (0.0, 0.0, 0.0), t: float = 0.0) -> None:
        start = as_pose("start_pose", start_pose)
        self._pose = start
        self._goal_world = se2.transform_point(start, as_point("goal_xy", goal_xy))

    def pose(self) -> np.ndarray:
        return self._pose.copy()

    def goal(self) -> np.ndarray:
        return se2.transform_point(se2.inverse(self._pose), self._goal_world)


def as_pose(name: str, value: ArrayLike) -> np.ndarray:
    """`value` as a finite (x, y, yaw) array; ValueError naming `name` otherwise."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite (x, y, yaw), got {value!r}")
    return arr.copy()


def as_point(name: str, value: ArrayLike) -> np.ndarray:
    """`value` as a finite (x, y) array; ValueError naming `name` otherwise."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite (x, y), got {value!r}")
    return arr.copy()

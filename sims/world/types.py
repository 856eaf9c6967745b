"""Plain data types shared by the simulator, the policy, the runner and data collection.

Frames follow ROS REP-103 (x forward, y left, z up, yaw counter-clockwise). Units are metres,
radians and seconds. World poses are (x, y, yaw) in the scene's map frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum, IntEnum

import numpy as np


class Action(IntEnum):
    """Discrete PointNav actions (Habitat numbering)."""

    STOP = 0
    FORWARD = 1  # 0.25 m
    LEFT = 2  # +30 deg
    RIGHT = 3  # -30 deg


class Split(str, Enum):
    """Dataset splits; each owns a disjoint range of scene seeds (see sims.world.scene)."""

    TRAIN = "train"
    VAL = "val"
    TEST = "test"

    @property
    def code(self) -> int:
        """0, 1, 2 for train, val, test: the split's entry in random-seed sequences."""
        return _SPLIT_CODES[self]


_SPLIT_CODES = {Split.TRAIN: 0, Split.VAL: 1, Split.TEST: 2}


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the RGB-D camera, in pixels; `mount_height` in metres above the floor."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    mount_height: float
    near: float
    far: float


@dataclass
class OccupancyGrid:
    """A 2-D boolean grid, True = occupied. Cell (i, j) covers x in [x0 + j*res, x0 + (j+1)*res),
    y in [y0 + i*res, y0 + (i+1)*res): row index grows with y, column index with x."""

    occupied: np.ndarray  # (rows, cols) bool
    resolution: float  # metres per cell
    origin: tuple[float, float]  # (x0, y0) of cell (0, 0)'s corner, metres

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell that contains world point (x, y)."""
        return (int(np.floor((y - self.origin[1]) / self.resolution)),
                int(np.floor((x - self.origin[0]) / self.resolution)))

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) of the centre of cell (row, col)."""
        return (self.origin[0] + (col + 0.5) * self.resolution,
                self.origin[1] + (row + 0.5) * self.resolution)


@dataclass(frozen=True)
class Episode:
    """One PointGoal episode: start pose and goal position in the map frame of scene `scene_seed`."""

    episode_id: int
    split: Split
    scene_seed: int
    start: tuple[float, float, float]  # x, y, yaw
    goal: tuple[float, float]  # x, y
    geodesic_distance: float  # metres, start to goal, on the inflated grid


@dataclass
class Observation:
    """What the agent's sensors give after a reset or a step.

    rgb: (H, W, 3) uint8; depth: (H, W) float32 metres, 0 where invalid (beyond range or noise
    dropout). `t` is the simulation time stamp of the frame in seconds.
    """

    t: float
    rgb: np.ndarray
    depth: np.ndarray


@dataclass
class ImuSamples:
    """IMU samples taken through one action's sub-steps.

    t: (N,) seconds; gyro_z: (N,) rad/s (with noise and bias); accel_xy: (N, 2) m/s^2 in the body frame.
    """

    t: np.ndarray
    gyro_z: np.ndarray
    accel_xy: np.ndarray


@dataclass
class WheelReading:
    """Wheel-encoder odometry over one step: arc length `distance` (m) and heading change `dyaw` (rad),
    as the encoders report them (slip, calibration error, spinning while blocked included)."""

    t0: float
    t1: float
    distance: float
    dyaw: float


@dataclass
class StepResult:
    """Everything one `PointNavEnv.step` returns.

    true_delta: the true SE(2) increment (dx, dy, dyaw) of the body frame at t1 expressed in the body
    frame at t0 (REP-103). Only the oracle, data collection and evaluation may read it.
    """

    obs: Observation
    t0: float
    t1: float
    action: Action
    collided: bool
    true_delta: np.ndarray
    imu: ImuSamples
    wheel: WheelReading
    info: dict = field(default_factory=dict)

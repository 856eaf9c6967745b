"""Measurement records as the estimator stores them in its history window, and the models that
turn raw wheel readings and commanded actions into SE(2) increments."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = ["Kind", "Relative", "Absolute", "GyroInterval", "NodeGroup", "MOTION_KINDS", "wheel_increment",
           "action_increment", "DiscreteAction"]


class Kind(IntEnum):
    """Measurement kinds, in the order they are applied at one stamp (why: gyro first, then
    odometry; the wheels, which slip, are gated against the odometry; the action prior last)."""

    ODOMETRY = 1
    WHEEL = 2
    ACTION = 3
    POSITION = 4
    HEADING = 5
    RANGE = 6
    VELOCITY = 7  # a zero-velocity update at one stamp (Absolute, z (2,) world frame)
    STATIONARY = 8  # the pose unchanged over a standing interval (Relative, z = 0)


# Increments that may serve as the motion prior's mean over the node intervals they span.
MOTION_KINDS = (Kind.ODOMETRY, Kind.WHEEL, Kind.ACTION)


class DiscreteAction(IntEnum):
    """PointNav actions: STOP=0, FORWARD=1 (0.25 m), LEFT=2 (+30 deg), RIGHT=3 (-30 deg)."""

    STOP = 0
    FORWARD = 1
    LEFT = 2
    RIGHT = 3


@dataclass
class Relative:
    """An SE(2) increment z = inverse(T_t0) T_t1 with 3x3 covariance over additive (dx, dy, dyaw)."""

    t0: float
    t1: float
    z: np.ndarray
    cov: np.ndarray
    source: str
    kind: Kind
    seq: int
    accepted: bool | None = None
    nis: float | None = None

    @property
    def stamp(self) -> float:
        return self.t1

    @property
    def earliest(self) -> float:
        return self.t0


@dataclass
class Absolute:
    """An absolute fix at stamp t. POSITION: z (2,), cov 2x2; HEADING: z (1,), cov 1x1;
    RANGE: z (1,) distance to `anchor` (2,), cov 1x1."""

    t: float
    z: np.ndarray
    cov: np.ndarray
    source: str
    kind: Kind
    seq: int
    anchor: np.ndarray | None = None
    accepted: bool | None = None
    nis: float | None = None
    residual2: float | None = None  # squared innovation per degree of freedom (m^2 or rad^2)

    @property
    def stamp(self) -> float:
        return self.t

    @property
    def earliest(self) -> float:
        return self.t


@dataclass(frozen=True)
class GyroInterval:
    """Rate-gyro samples preintegrated over one node interval: `z` (rad) is the integral of the
    measured rate over `dt` (s), a measurement of yaw(t) - yaw(t_prev) + bias * dt with white-noise
    variance `var` (rad^2)."""

    z: float
    dt: float
    var: float


@dataclass(frozen=True)
class NodeGroup:
    """What one node contributes to a factor graph, built by the estimator for the graph backend.

    t: the node's stamp (s); t_prev: the previous node's (None for the oldest node kept).
    pose (x, y, yaw; world frame) and bias (rad/s): the filter's estimate after the node, used as
    the smoother's initial values for new variables.
    motion: mean (dx, dy, dyaw) of the motion prior over (t_prev, t], in the frame at t_prev.
    segment, prev_segment: gyro-bias segments of t and t_prev (the bias is constant within one).
    gyro: the interval's accepted gyro measurement, if any; events: the accepted measurements at t.
    velocity, accel_bias, accel_segment, prev_accel_segment, accel: see the fields' comment.
    """

    t: float
    t_prev: float | None
    pose: np.ndarray
    bias: float
    motion: np.ndarray
    segment: int
    prev_segment: int | None
    gyro: GyroInterval | None
    events: list
    # Inertial layout only (fusion.inertial): the filter's velocity (2,) and accelerometer bias
    # (2,) after the node, the bias segments of t and t_prev, and the interval's accepted
    # preintegrated accelerations; fixed_scale: None when the interval calibrates the
    # accelerometer's scale-factor error (odometry covers it), else the filter's scale (2,), which
    # the interval's factor then takes as known.
    velocity: np.ndarray | None = None
    accel_bias: np.ndarray | None = None
    accel_segment: int = 0
    prev_accel_segment: int | None = None
    accel: object | None = None
    fixed_scale: np.ndarray | None = None


def wheel_increment(distance: float, dyaw: float, cov2: np.ndarray, lateral_var: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Arc model of differential-drive odometry.

    A constant-curvature arc of length `distance` (m) and heading change `dyaw` (rad) ends at
    dx = s sin(th)/th, dy = s (1 - cos(th))/th. The 2x2 covariance over (s, th) maps through the
    Jacobian; `lateral_var` (m^2) adds side slip across the chord so the 3x3 result is full rank.
    Returns (increment (3,), covariance 3x3 over additive (dx, dy, dyaw)).
    """
    s, th = float(distance), float(dyaw)
    if abs(th) < 1e-6:
        a, b = 1.0 - th * th / 6.0, th / 2.0
        da, db = -th / 3.0, 0.5
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th
        da = (th * math.cos(th) - math.sin(th)) / (th * th)
        db = (th * math.sin(th) - (1.0 - math.cos(th))) / (th * th)
    z = np.array([s * a, s * b, th])
    j = np.array([[a, s * da], [b, s * db], [0.0, 1.0]])
    cov = j @ cov2 @ j.T
    # Side slip is perpendicular to the chord, whose direction is th/2.
    n = np.array([-math.sin(th / 2.0), math.cos(th / 2.0), 0.0])
    cov = cov + lateral_var * np.outer(n, n)
    return z, 0.5 * (cov + cov.T)


# PyRobot LoCoBot actuation noise of the Habitat challenge: noise means and diagonal variances of
# the unscaled model; a sample is scaled by the noise multiplier (0.5 in the challenge), so the
# mean scales by m and the variance by m^2.
_FORWARD_NOISE_MEAN = np.array([0.017, 0.042, 0.031])
_FORWARD_NOISE_VAR = np.array([0.007, 0.023, 0.026])
_TURN_NOISE_MEAN = np.array([0.001, 0.005, 0.043])
_TURN_NOISE_VAR = np.array([0.001, 0.004, 0.017])
FORWARD_STEP = 0.25  # m
TURN_STEP = math.radians(30.0)  # rad


def action_increment(action: DiscreteAction, noise_multiplier: float = 0.5
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Prior increment (mean (3,), 3x3 covariance) of a commanded discrete action.

    Nominal motion plus the actuation noise mean; RIGHT mirrors LEFT (y and yaw negated); STOP does
    not move (a tiny covariance keeps it full rank).
    """
    action = DiscreteAction(action)
    m = float(noise_multiplier)
    if action == DiscreteAction.FORWARD:
        mean = np.array([FORWARD_STEP, 0.0, 0.0]) + m * _FORWARD_NOISE_MEAN
        return mean, np.diag(m * m * _FORWARD_NOISE_VAR)
    if action in (DiscreteAction.LEFT, DiscreteAction.RIGHT):
        mean = np.array([0.0, 0.0, TURN_STEP]) + m * _TURN_NOISE_MEAN
        if action == DiscreteAction.RIGHT:
            mean = mean * np.array([1.0, -1.0, -1.0])
        return mean, np.diag(m * m * _TURN_NOISE_VAR)
    return np.zeros(3), np.diag([1e-6, 1e-6, 1e-6])

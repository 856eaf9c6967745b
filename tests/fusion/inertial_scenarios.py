"""A simulated planar robot with an accelerometer whose noise is exactly the estimator's model.

Discrete actions of T seconds: FORWARD moves d along the body x axis along the profile
s(tau) = tau - sin(2 pi tau) / (2 pi) (at rest at both ends), a turn changes the heading along
the same profile without translating, STOP stands. The true acceleration is piecewise constant
over the IMU samples (each sample's value is the mean of the smooth profile's over its period),
and the true motion is its exact double integral, so the preintegration of noise-free samples is
exact and the only errors are the white noise and biases the estimator is told about.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fusion import se2

RATE = 50.0  # Hz
ACCEL_DENSITY = 0.03  # m/s^2/sqrt(Hz)
GYRO_DENSITY = 0.005  # rad/s/sqrt(Hz)
FORWARD, LEFT, RIGHT, STOP = 1, 2, 3, 0


@dataclass
class InertialStream:
    """Calls in time order, the true pose and world velocity at each step end, and the stamps."""

    calls: list = field(default_factory=list)
    truth: list = field(default_factory=list)
    stamps: list = field(default_factory=list)
    actions: list = field(default_factory=list)


def profile_rates(total: float, n: int, T: float) -> np.ndarray:
    """Mean rate of change over each of n sample periods of a motion of size `total` along s(tau)."""
    tau = np.arange(n + 1) / n
    s = tau - np.sin(2.0 * np.pi * tau) / (2.0 * np.pi)
    return np.diff(s) * total / (T / n)


def make_inertial_stream(rng: np.random.Generator, steps: int, accel_bias=(0.06, -0.04), gyro_bias: float = 0.004,
                         T: float = 1.0, zupt: bool = True, accel: bool = True, actions=None,
                         noise: bool = True, accel_scale=(0.0, 0.0)) -> InertialStream:
    """`steps` actions (random FORWARD/LEFT/RIGHT/STOP unless `actions`), IMU samples at RATE with
    constant biases, the accelerometer's scale-factor error `accel_scale` (per body axis) and
    white noise of ACCEL_DENSITY / GYRO_DENSITY, and a zero-velocity update at every action
    boundary (`zupt`; a STOP also says the whole step stood)."""
    out = InertialStream()
    n = int(round(RATE * T))
    h = T / n
    ba = np.asarray(accel_bias, dtype=float)
    pose = np.zeros(3)
    t = 0.0
    if zupt:
        out.calls.append(("add_stationary", (0.0,)))
    for k in range(steps):
        a = int(rng.choice([FORWARD, FORWARD, LEFT, RIGHT, STOP])) if actions is None else int(actions[k])
        w = np.zeros(n)
        acc_body = np.zeros((n, 2))
        if a == FORWARD:
            d = 0.25 + 0.02 * rng.standard_normal()
            # The piecewise-constant acceleration that takes the body from rest through the smooth
            # profile's velocities at the sample stamps and back to rest:
            tau = np.arange(n + 1) / n
            vel = d / T * (1.0 - np.cos(2.0 * np.pi * tau))
            acc_body[:, 0] = np.diff(vel) / h
        elif a in (LEFT, RIGHT):
            dyaw = (0.5 if a == LEFT else -0.5) + 0.03 * rng.standard_normal()
            w = profile_rates(dyaw, n, T)
        # Exact motion under piecewise-constant acceleration and rate: yaw is integrated exactly;
        # translation happens only while the yaw is constant (FORWARD), so body = start frame.
        lever = T - (np.arange(n) + 0.5) * h
        dp = acc_body.T @ (h * lever)
        dyaw_true = float(np.sum(w) * h)
        for i in range(n):
            ti = t + (i + 1) * h
            gz = w[i] + gyro_bias + (GYRO_DENSITY / math.sqrt(h) * rng.standard_normal() if noise else 0.0)
            am = (1.0 + np.asarray(accel_scale)) * acc_body[i] + ba + (ACCEL_DENSITY / math.sqrt(h) * rng.standard_normal(2) if noise else 0.0)
            out.calls.append(("add_imu", (ti, float(gz), (float(am[0]), float(am[1])) if accel else None)))
        pose = se2.compose(pose, np.array([dp[0], dp[1], dyaw_true]))
        t1 = t + T
        if zupt:
            out.calls.append(("add_stationary", (t, t1) if a == STOP else (t1,)))
        out.truth.append(pose.copy())
        out.stamps.append(t1)
        out.actions.append(a)
        t = t1
    return out


def feed(est, calls) -> None:
    for name, args in calls:
        getattr(est, name)(*args)

"""Planar inertial odometry: accelerometer samples kept over the history window, their
preintegration between two nodes, and the measurement model both backend families use.

Model (REP-103, SI units). The accelerometer reads, in the body frame, a_m = (I + diag(s)) a +
b_a + n with a the body's acceleration, s the per-axis scale-factor error (dimensionless; on a
base that pitches under acceleration the gravity it then sees, g sin(pitch), is such a scale on
the forward axis), b_a the accelerometer bias (m/s^2) and n white noise of density q
(m/s^2/sqrt(Hz); on a wheeled base the vibration, not the sensor, sets it). A sample (t_i, a_i,
w_i) stands for the mean over (t_{i-1}, t_i], like a gyro sample, and carries the yaw rate w_i
read with it. Over a node interval [t_0, t_1] of length T, with theta_k the yaw (integrated raw
gyro rate) of piece k's midpoint relative to the body frame at t_0, h_k the piece's length and
m_k its midpoint:

    dv = sum_k R(theta_k) a_k h_k                      B_v = sum_k R(theta_k) h_k
    dp = sum_k R(theta_k) a_k h_k (t_1 - m_k)          B_p = sum_k R(theta_k) h_k (t_1 - m_k)

(dp is the exact double integral of a piecewise-constant acceleration). With the velocity v
(world frame, m/s) and the bias in the state, the preintegrated pair is the 4-vector measurement

    z = [dp; dv] = h(x) + n_z,
    h(x) = [(I + diag(s)) R(yaw_0)^T (p_1 - p_0 - v_0 T) + B_p b_a;  (I + diag(s)) R(yaw_0)^T (v_1 - v_0) + B_v b_a],

(the scale acts on the motion the state implies, not on the noisy samples, whose noise would
otherwise enter the measurement's Jacobian and bias the scale; it is exact when the yaw does not
change over the interval, as in a differential-drive base's straight moves and turns in place,
and off by about s times the yaw change times the displacement otherwise),

with n_z ~ N(0, kron([[T^3/3, T^2/2], [T^2/2, T]], q^2 I_2)), the exact covariance of
continuous white noise integrated once and twice. The rotations use the raw gyro rate: a gyro
bias of 2e-3 rad/s turns dv by 2e-3 rad over a 1 s interval, well below the vibration noise, so
the gyro bias is left out of this measurement (it stays observable through the gyro factor).
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass

import numpy as np

from .gyro import GyroBuffer

__all__ = ["AccelBuffer", "AccelInterval", "preintegrate", "predict", "jacobians", "scale_jacobian"]


@dataclass(frozen=True)
class AccelInterval:
    """Accelerometer samples preintegrated over one node interval of `dt` seconds.

    dp (2,), m and dv (2,), m/s: the position and velocity change in the body frame at the
    interval's start, as the biased samples say; Bp (2x2, s^2) and Bv (2x2, s): their derivatives
    with respect to the bias; cov (4x4): covariance of [dp; dv] from the white-noise density.
    """

    dp: np.ndarray
    dv: np.ndarray
    Bp: np.ndarray
    Bv: np.ndarray
    dt: float
    cov: np.ndarray

    @property
    def z(self) -> np.ndarray:
        return np.concatenate([self.dp, self.dv])


class AccelBuffer(GyroBuffer):
    """Time-sorted accelerometer samples (t, ax, ay) with the yaw rate `w` read at the same
    stamp; the stamps and their segments are the gyro buffer's."""

    def __init__(self) -> None:
        super().__init__()
        self.a: list[tuple[float, float]] = []
        self.revision = 0  # counts changes, so that a preintegration can be reused until the next
        self._cache: dict[tuple[float, float], tuple[int, AccelInterval | None]] = {}

    def add(self, t: float, a: tuple[float, float], w: float) -> float:  # type: ignore[override]
        """Insert a sample; returns the earliest stamp whose preintegration it changes."""
        self.revision += 1
        # The index GyroBuffer.add gives the rate, so that a[i] and w[i] stay one sample.
        i = len(self.t) if not self.t or t > self.t[-1] else bisect_left(self.t, t)
        self.a.insert(i, a)
        return super().add(t, w)

    def pieces(self, a: float, b: float, tol: float = 1e-6):
        """(starts, ends, rates, accels) of the constant pieces covering [a, b], or None when the
        samples do not cover it (a stopped accelerometer gives no measurement, not a wrong one).
        A last sample up to `tol` before b is held to b."""
        t = self.t
        n = len(t)
        if n < 2 or t[-1] < b - tol or self.segment_start(0) > a + tol:
            return None
        i = min(bisect_right(t, a), n - 1)  # first sample whose segment ends after a
        j = min(bisect_left(t, b), n - 1)  # the sample whose segment holds b
        ends = np.minimum(np.array(t[i:j + 1]), b)
        ends[-1] = b
        starts = np.empty_like(ends)
        starts[0] = a
        starts[1:] = ends[:-1]
        return starts, ends, np.array(self.w[i:j + 1]), np.array(self.a[i:j + 1])

    def prune(self, before: float) -> None:
        """Forget samples whose segments end before `before`, keeping one for segment starts."""
        k = bisect_left(self.t, before) - 1
        if k > 0:
            del self.a[:k]
        super().prune(before)
        self._cache = {key: v for key, v in self._cache.items() if key[0] >= before}

    def preintegrated(self, a: float, b: float, density: float, tol: float = 1e-6) -> AccelInterval | None:
        """`preintegrate(self, a, b, ...)`, reused while no sample was added since (a replay
        integrates the same intervals again)."""
        hit = self._cache.get((a, b))
        if hit is not None and hit[0] == self.revision:
            return hit[1]
        m = preintegrate(self, a, b, density, tol)
        self._cache[(a, b)] = (self.revision, m)
        return m


def preintegrate(buffer: AccelBuffer, a: float, b: float, density: float, tol: float = 1e-6
                 ) -> AccelInterval | None:
    """The module docstring's dp, dv, B_p, B_v and covariance over [a, b] (None: not covered)."""
    p = buffer.pieces(a, b, tol)
    if p is None:
        return None
    starts, ends, w, acc = p
    h = ends - starts
    wh = w * h
    theta = np.cumsum(wh) - 0.5 * wh  # yaw at each piece's midpoint, relative to the frame at a
    c, s = np.cos(theta), np.sin(theta)
    lever = b - 0.5 * (starts + ends)  # t_1 - m_k
    # R(theta) a for each piece, and the entries of sum R(theta) weights.
    ax = c * acc[:, 0] - s * acc[:, 1]
    ay = s * acc[:, 0] + c * acc[:, 1]
    hl = h * lever
    dv = np.array([ax @ h, ay @ h])
    dp = np.array([ax @ hl, ay @ hl])
    ch, sh, cl, sl = c @ h, s @ h, c @ hl, s @ hl
    Bv = np.array([[ch, -sh], [sh, ch]])
    Bp = np.array([[cl, -sl], [sl, cl]])
    T = b - a
    q2 = density * density
    cov = np.zeros((4, 4))
    cov[0, 0] = cov[1, 1] = q2 * T ** 3 / 3.0
    cov[0, 2] = cov[2, 0] = cov[1, 3] = cov[3, 1] = q2 * T * T / 2.0
    cov[2, 2] = cov[3, 3] = q2 * T
    return AccelInterval(dp, dv, Bp, Bv, T, cov)


def predict(m: AccelInterval, p0: np.ndarray, yaw0: float, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray,
            ba: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """h(x) of the module docstring: the [dp; dv] the state predicts (4,)."""
    c, s = math.cos(yaw0), math.sin(yaw0)
    dx = p1 - p0 - v0 * m.dt
    dw = v1 - v0
    gx, gy = 1.0 + scale[0], 1.0 + scale[1]
    out = np.empty(4)
    out[0] = gx * (c * dx[0] + s * dx[1])
    out[1] = gy * (-s * dx[0] + c * dx[1])
    out[2] = gx * (c * dw[0] + s * dw[1])
    out[3] = gy * (-s * dw[0] + c * dw[1])
    out[0:2] += m.Bp @ ba
    out[2:4] += m.Bv @ ba
    return out


def jacobians(m: AccelInterval, p0: np.ndarray, yaw0: float, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray,
              scale: np.ndarray) -> dict[str, np.ndarray]:
    """d h / d (p0, yaw0, v0, p1, v1, ba), each 4 x n, with R^T = R(yaw0)^T and
    G = I + diag(scale); d R^T u / d yaw0 = (w_1, -w_0) for w = R^T u. The scale's Jacobian is
    `scale_jacobian`, apart because the backends evaluate it at another point (or not at all)."""
    c, s = math.cos(yaw0), math.sin(yaw0)
    g = np.array([1.0 + scale[0], 1.0 + scale[1]])
    Rt = np.array([[c, s], [-s, c]])
    GRt = g[:, None] * Rt
    wp = Rt @ (p1 - p0 - v0 * m.dt)
    wv = Rt @ (v1 - v0)
    Z = np.zeros((2, 2))
    return {
        "p0": np.vstack([-GRt, Z]),
        "yaw0": np.array([[g[0] * wp[1]], [-g[1] * wp[0]], [g[0] * wv[1]], [-g[1] * wv[0]]]),
        "v0": np.vstack([-GRt * m.dt, -GRt]),
        "p1": np.vstack([GRt, Z]),
        "v1": np.vstack([Z, GRt]),
        "ba": np.vstack([m.Bp, m.Bv]),
    }


def scale_jacobian(m: AccelInterval, p0: np.ndarray, yaw0: float, v0: np.ndarray, p1: np.ndarray,
                   v1: np.ndarray) -> np.ndarray:
    """d h / d scale (4 x 2): diag(w) for w = R(yaw0)^T (p1 - p0 - v0 T) and R(yaw0)^T (v1 - v0)."""
    c, s = math.cos(yaw0), math.sin(yaw0)
    dx, dw = p1 - p0 - v0 * m.dt, v1 - v0
    out = np.zeros((4, 2))
    out[0, 0] = c * dx[0] + s * dx[1]
    out[1, 1] = -s * dx[0] + c * dx[1]
    out[2, 0] = c * dw[0] + s * dw[1]
    out[3, 1] = -s * dw[0] + c * dw[1]
    return out

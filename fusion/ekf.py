"""The EKF engine: filterpy's ExtendedKalmanFilter over the current pose, the gyro bias and
stochastic clones of past poses.

State vector: [x, y, yaw, b, (x, y, yaw) of each clone]. World frame, additive errors. Once
accelerations or zero-velocity updates arrive (`fusion.inertial`), the base block grows to
[x, y, yaw, b, v_x, v_y, ba_x, ba_y, s_x, s_y, v0_x, v0_y]: the world-frame velocity (m/s), the
body-frame accelerometer bias (m/s^2), its scale-factor error (dimensionless, constant) and a
clone of the velocity at the interval's start, which the
preintegrated accelerometer measurement relates to the velocity now. A relative
increment z = inverse(T_t0) T_t1 is an update that involves the clone taken at t0 and the pose at
t1 (stochastic cloning), so one interval can be measured by any number of sources. Between stamps
the pose follows a random walk around a given mean motion (the estimator passes the interpolated
odometry that covers the interval, or zero), so an interval measured by one odometry source ends
exactly where that odometry says.

Every update is gated: the innovation y, its covariance S = H P H^T + R and the normalised
innovation squared NIS = y^T S^-1 y are computed first and the update is skipped when NIS exceeds
the gate. filterpy does not wrap angles: residuals and the state's yaws are wrapped here.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from . import inertial, se2
from .inertial import AccelInterval

__all__ = ["EkfEngine", "Innovation"]

POSE = slice(0, 3)
BIAS = 3
BASE_DIM = 4
VEL = slice(4, 6)  # inertial layout only
ACCEL_BIAS = slice(6, 8)
ACCEL_SCALE = slice(8, 10)
VEL0 = slice(10, 12)
INERTIAL_DIM = 12


def inv_small(S: np.ndarray) -> np.ndarray:
    """Inverse of a 1x1, 2x2 or 3x3 matrix by the adjugate (numpy's inv costs ~10 us of overhead
    at this size); larger matrices go to numpy."""
    n = S.shape[0]
    if n == 1:
        return np.array([[1.0 / S[0, 0]]])
    if n == 2:
        (a, b), (c, d) = S.tolist()
        det = a * d - b * c
        return np.array([[d / det, -b / det], [-c / det, a / det]])
    if n == 3:
        (a, b, c), (d, e, f), (g, h, i) = S.tolist()
        A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
        r = 1.0 / (a * A + b * B + c * C)
        return np.array([[A * r, (c * h - b * i) * r, (b * f - c * e) * r],
                         [B * r, (a * i - c * g) * r, (c * d - a * f) * r],
                         [C * r, (b * g - a * h) * r, (a * e - b * d) * r]])
    return np.linalg.inv(S)


class Innovation:
    """The innovation of one measurement, kept for inspection: y, S, NIS and the decision."""

    __slots__ = ("y", "S", "nis", "accepted")

    def __init__(self, y: np.ndarray, S: np.ndarray, nis: float, accepted: bool) -> None:
        self.y, self.S, self.nis, self.accepted = y, S, nis, accepted


class EkfEngine:
    """Pose + gyro bias + clones, on filterpy."""

    def __init__(self) -> None:
        self.kf = ExtendedKalmanFilter(dim_x=BASE_DIM, dim_z=1)
        self.clones: list[float] = []  # stamps of the cloned poses, in state order
        self._eye: dict[int, np.ndarray] = {}
        self._q: dict[int, np.ndarray] = {}  # process-noise buffers by state size (diagonal only)
        self._qi: dict[int, np.ndarray] = {}  # the same for the inertial layout
        self.base = BASE_DIM  # size of the block before the clones
        self.last: Innovation | None = None

    # -- state management -------------------------------------------------------------------
    def reset(self, pose: np.ndarray, cov: np.ndarray, bias_var: float) -> None:
        x = np.zeros(BASE_DIM)
        x[POSE] = pose
        P = np.zeros((BASE_DIM, BASE_DIM))
        P[POSE, POSE] = cov
        P[BIAS, BIAS] = bias_var
        self.clones = []
        self.base = BASE_DIM
        self._set(x, P)

    def _set(self, x: np.ndarray, P: np.ndarray) -> None:
        n = x.shape[0]
        kf = self.kf
        if n not in self._eye:
            self._eye[n] = np.eye(n)
        kf.dim_x = n
        kf.x, kf.P = x, P
        kf._I = self._eye[n]
        kf.F = self._eye[n]

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, tuple[float, ...]]:
        return self.kf.x.copy(), self.kf.P.copy(), tuple(self.clones)

    def restore(self, snap: tuple[np.ndarray, np.ndarray, tuple[float, ...]]) -> None:
        x, P, clones = snap
        self.clones = list(clones)
        self.base = x.shape[0] - 3 * len(clones)
        self._set(x.copy(), P.copy())

    @staticmethod
    def with_inertial(snap: tuple[np.ndarray, np.ndarray, tuple[float, ...]], vel_var: float,
                      accel_bias_var: float, accel_scale_var: float,
                      accel_scale_mean: tuple[float, float] = (0.0, 0.0)
                      ) -> tuple[np.ndarray, np.ndarray, tuple[float, ...]]:
        """`snap` of the plain layout with velocity N(0, vel_var I), accelerometer bias
        N(0, accel_bias_var I), scale-factor error N(accel_scale_mean, accel_scale_var I) and the
        velocity clone (an exact copy) inserted before the clones."""
        x, P, clones = snap
        n = x.shape[0]
        m = n + INERTIAL_DIM - BASE_DIM
        idx = list(range(BASE_DIM)) + list(range(INERTIAL_DIM, m))  # where the old entries go
        x2 = np.zeros(m)
        x2[idx] = x
        P2 = np.zeros((m, m))
        P2[np.ix_(idx, idx)] = P
        P2[VEL, VEL] = P2[VEL0, VEL0] = P2[VEL, VEL0] = P2[VEL0, VEL] = np.eye(2) * vel_var
        P2[ACCEL_BIAS, ACCEL_BIAS] = np.eye(2) * accel_bias_var
        P2[ACCEL_SCALE, ACCEL_SCALE] = np.eye(2) * accel_scale_var
        x2[ACCEL_SCALE] = accel_scale_mean
        return x2, P2, clones

    @property
    def inertial(self) -> bool:
        return self.base == INERTIAL_DIM

    @property
    def dim(self) -> int:
        return self.kf.x.shape[0]

    @property
    def pose(self) -> np.ndarray:
        return self.kf.x[POSE].copy()

    @property
    def pose_cov(self) -> np.ndarray:
        return self.kf.P[POSE, POSE].copy()

    @property
    def bias(self) -> tuple[float, float]:
        return float(self.kf.x[BIAS]), float(self.kf.P[BIAS, BIAS])

    def clone_index(self, stamp: float) -> int | None:
        """State index of the clone taken at `stamp` (exact stamp of a node)."""
        for k, s in enumerate(self.clones):
            if s == stamp:
                return self.base + 3 * k
        return None

    # -- prediction -------------------------------------------------------------------------
    def begin_interval(self, t_prev: float, t_next: float, keep: set[float], motion: np.ndarray | None,
                       q_xy: float, q_yaw: float, bias_var: float, q_vel: float = 0.0,
                       accel_bias_var: float = 0.0) -> None:
        """Move from node t_prev to node t_next.

        Keeps the clones whose stamps are in `keep`, clones the current pose (at t_prev), then
        predicts x = f(x, u), P = F P F^T + Q with f the composition of the pose with the mean
        increment u = `motion` (frame at t_prev; None: no motion, F = I), F its Jacobian on the
        pose block (identity on bias and clones), and Q = diag(q_xy dt, q_xy dt, q_yaw dt,
        bias_var) with q_xy, q_yaw variance rates (m^2/s, rad^2/s) and `bias_var` (rad^2/s^2) the
        bias random walk accumulated over the interval.

        Inertial layout: the velocity clone is set to the velocity (v0 = v), then v = v + w_v and
        ba = ba + w_a, Q adding q_vel dt (q_vel in m^2/s^3) on v and `accel_bias_var` (m^2/s^4) on ba;
        the scale-factor error is constant.
        """
        x, P = self.kf.x, self.kf.P
        base = self.base
        if len(self.clones) == 1 and self.clones[0] not in keep:
            # The usual step: the previous clone is done with; overwrite it in place.
            x[base:base + 3] = x[POSE]
            P[base:base + 3, :] = P[POSE, :]
            P[:, base:base + 3] = P[:, POSE]
            self.clones = [t_prev]
        else:
            idx = list(range(base))
            clones = []
            for k, s in enumerate(self.clones):
                if s in keep and s != t_prev:
                    idx.extend(range(base + 3 * k, base + 3 * k + 3))
                    clones.append(s)
            if len(idx) != x.shape[0]:
                x, P = x[idx], P[np.ix_(idx, idx)]
            # The clone of the pose at t_prev: an exact copy, fully correlated with it.
            n = x.shape[0]
            x2 = np.empty(n + 3)
            x2[:n] = x
            x2[n:] = x[POSE]
            P2 = np.empty((n + 3, n + 3))
            P2[:n, :n] = P
            P2[:n, n:] = P[:, POSE]
            P2[n:, :n] = P[POSE, :]
            P2[n:, n:] = P[POSE, POSE]
            self.clones = clones + [t_prev]
            self._set(x2, P2)
        n = self.dim
        dt = t_next - t_prev
        if base == INERTIAL_DIM:
            x, P = self.kf.x, self.kf.P
            x[VEL0] = x[VEL]
            P[VEL0, :] = P[VEL, :]
            P[:, VEL0] = P[:, VEL]
            Q = self._qi.get(n)
            if Q is None:
                Q = self._qi[n] = np.zeros((n, n))
            Q[4, 4] = Q[5, 5] = q_vel * dt
            Q[6, 6] = Q[7, 7] = accel_bias_var
        else:
            Q = self._q.get(n)
            if Q is None:
                Q = self._q[n] = np.zeros((n, n))
        Q[0, 0] = Q[1, 1] = q_xy * dt
        Q[2, 2] = q_yaw * dt
        Q[BIAS, BIAS] = bias_var
        kf = self.kf
        kf.Q = Q
        if motion is None:
            kf.predict()  # F = I: filterpy's linear prediction is exact
            return
        # filterpy's predict is x = F x; the composition is nonlinear, so it is written out.
        # x' = x + (R(yaw) u_xy, u_yaw); F = I except F[0, 2] = -d_y, F[1, 2] = d_x with
        # d = R(yaw) u_xy, so F P F^T is two row and two column operations.
        x, P = kf.x, kf.P
        c, s = math.cos(x[2]), math.sin(x[2])
        dx = c * motion[0] - s * motion[1]
        dy = s * motion[0] + c * motion[1]
        x[0] += dx
        x[1] += dy
        x[2] = se2.wrap_angle(float(x[2] + motion[2]))
        P[0, :] -= dy * P[2, :]
        P[1, :] += dx * P[2, :]
        P[:, 0] -= dy * P[:, 2]
        P[:, 1] += dx * P[:, 2]
        P += Q
        kf.x_prior, kf.P_prior = x.copy(), P.copy()

    # -- updates ----------------------------------------------------------------------------
    def _update(self, y: np.ndarray, H: np.ndarray, R: np.ndarray, threshold: float | None) -> Innovation:
        """Gate, then the EKF update on filterpy's state (Joseph form, as filterpy's own update).

        The innovation y = z - h(x) is given linearised by the caller; S = H P H^T + R,
        NIS = y^T S^-1 y. filterpy's update would recompute S for the same y; here it is
        computed once and left on the filter (kf.y, kf.S, kf.SI, kf.K) for inspection.
        """
        kf = self.kf
        P = kf.P
        PHT = P @ H.T
        S = H @ PHT + R
        SI = inv_small(S)
        nis = float(y @ SI @ y)
        accepted = threshold is None or nis <= threshold
        if accepted:
            K = PHT @ SI
            x = kf.x + K @ y
            I_KH = kf._I - K @ H
            kf.P = I_KH @ P @ I_KH.T + K @ R @ K.T
            x[2] = se2.wrap_angle(float(x[2]))
            base = self.base
            for k in range(len(self.clones)):
                j = base + 3 * k + 2
                x[j] = se2.wrap_angle(float(x[j]))
            kf.x = x
            kf.y, kf.S, kf.SI, kf.K = y, S, SI, K
            kf._log_likelihood = kf._likelihood = kf._mahalanobis = None
        self.last = Innovation(y, S, nis, accepted)
        return self.last

    def update_gyro(self, t_prev: float, z: float, dt: float, var: float,
                    threshold: float | None) -> Innovation:
        """Integrated gyro over [t_prev, now]: z = yaw_now - yaw_prev + b * dt + noise(var)."""
        c = self.clone_index(t_prev)
        x = self.kf.x
        H = np.zeros((1, self.dim))
        H[0, 2] = 1.0
        H[0, c + 2] = -1.0
        H[0, BIAS] = dt
        h = se2.wrap_angle(x[2] - x[c + 2]) + x[BIAS] * dt
        y = np.array([se2.wrap_angle(z - h)])
        return self._update(y, H, np.array([[var]]), threshold)

    def update_relative(self, t0: float, z: np.ndarray, R: np.ndarray, threshold: float | None) -> Innovation:
        """Increment z = between(pose(t0), pose(now)), linearised at pose(now) = pose(t0) * z."""
        c = self.clone_index(t0)
        x = self.kf.x
        clone = x[c:c + 3]
        p_lin = se2.compose(clone, z)
        ja, jp = se2.between_jacobians(clone, p_lin)
        d = x[POSE] - p_lin
        d[2] = se2.wrap_angle(d[2])
        y = -jp @ d
        y[2] = se2.wrap_angle(y[2])
        H = np.zeros((3, self.dim))
        H[:, POSE] = jp
        H[:, c:c + 3] = ja
        return self._update(y, H, R, threshold)

    def widen_pose(self, var_xy: float, var_yaw: float) -> None:
        """P += G diag(var_xy, var_xy, var_yaw) G^T, G the identity on the pose and on each clone:
        the whole window of poses may be off by one common shift (what a gate recovery assumes).
        Differences between poses, hence every relative measurement, are left as they were."""
        G = np.zeros((self.dim, 3))
        G[POSE] = np.eye(3)
        for k in range(len(self.clones)):
            G[self.base + 3 * k:self.base + 3 * k + 3] = np.eye(3)
        self.kf.P = self.kf.P + G @ np.diag([var_xy, var_xy, var_yaw]) @ G.T

    def update_position(self, z: np.ndarray, R: np.ndarray, threshold: float | None) -> Innovation:
        H = np.zeros((2, self.dim))
        H[0, 0] = H[1, 1] = 1.0
        return self._update(z - self.kf.x[0:2], H, R, threshold)

    def update_heading(self, z: float, var: float, threshold: float | None) -> Innovation:
        H = np.zeros((1, self.dim))
        H[0, 2] = 1.0
        return self._update(np.array([se2.wrap_angle(z - self.kf.x[2])]), H, np.array([[var]]), threshold)

    def update_range(self, anchor: np.ndarray, d: float, var: float, threshold: float | None) -> Innovation | None:
        v = self.kf.x[0:2] - anchor
        r = math.hypot(v[0], v[1])
        if r < 1e-6:
            return None  # the range Jacobian is undefined on the anchor
        H = np.zeros((1, self.dim))
        H[0, 0:2] = v / r
        return self._update(np.array([d - r]), H, np.array([[var]]), threshold)

    def update_velocity(self, z: np.ndarray, R: np.ndarray, threshold: float | None) -> Innovation:
        """World-frame velocity z (2,) with 2x2 covariance R (a zero-velocity update: z = 0)."""
        H = np.zeros((2, self.dim))
        H[0, 4] = H[1, 5] = 1.0
        return self._update(z - self.kf.x[VEL], H, R, threshold)

    def update_accel(self, t_prev: float, m: AccelInterval, threshold: float | None,
                     scale_ref: bool = True) -> Innovation:
        """Preintegrated accelerations over [t_prev, now]: z = [dp; dv] = h(x) + n (fusion.inertial)
        with h over the pose clone at t_prev, the velocity clone, the pose, velocity, bias and
        scale-factor error now. `scale_ref` False: the scale is taken as known (its Jacobian 0)."""
        c = self.clone_index(t_prev)
        x = self.kf.x
        p0, yaw0, v0 = x[c:c + 2], float(x[c + 2]), x[VEL0]
        p1, v1, ba, sc = x[0:2], x[VEL], x[ACCEL_BIAS], x[ACCEL_SCALE]
        y = m.z - inertial.predict(m, p0, yaw0, v0, p1, v1, ba, sc)
        # h is linear in p1 and v1, so y is exact; its Jacobian in yaw0 is not, and at the
        # predicted p1 (the random walk's: p1 = p0 when nothing covers the interval) it would be
        # zero and the update would never couple heading and position. As update_relative does,
        # it is linearised where the measurement puts p1 and v1.
        R0 = se2.rot2(yaw0)
        g = 1.0 + sc
        p1_lin = p0 + v0 * m.dt + R0 @ ((m.dp - m.Bp @ ba) / g)
        v1_lin = v0 + R0 @ ((m.dv - m.Bv @ ba) / g)
        J = inertial.jacobians(m, p0, yaw0, v0, p1_lin, v1_lin, sc)
        # Not so the scale's: linearised there its Jacobian would be the measured motion, noise
        # included, which the innovation also holds, and every update would grow the scale by
        # the squared noise (a robot that stood, its pose pinned, would still learn a scale).
        # At the state's motion (the odometry's, where odometry covers the interval) it is not.
        H = np.zeros((4, self.dim))
        if scale_ref:
            H[:, ACCEL_SCALE] = inertial.scale_jacobian(m, p0, yaw0, v0, p1, v1)
        H[:, c:c + 2] = J["p0"]
        H[:, c + 2:c + 3] = J["yaw0"]
        H[:, VEL0] = J["v0"]
        H[:, 0:2] = J["p1"]
        H[:, VEL] = J["v1"]
        H[:, ACCEL_BIAS] = J["ba"]
        return self._update(y, H, m.cov, threshold)

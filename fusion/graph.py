"""GTSAM pose-graph backends: `gtsam.ISAM2` over the whole history, or
`gtsam.IncrementalFixedLagSmoother` over a lag.

One pose X(k) (gtsam.Pose2) and one gyro bias B(k) (1-vector) per node. Per interval: a zero-mean
random-walk BetweenFactorPose2 (the motion model), a random-walk BetweenFactorVector on the bias,
and, when gyro samples cover it, a gyro factor on (X(k-1), X(k), B(k)). Measurements become
BetweenFactorPose2 (increments) or custom factors (position, heading, range).

Covariances at the API are over additive (x, y, yaw) perturbations; gtsam's are over the tangent
space (v_x, v_y, omega) of the pose on the right. They are converted with
Sigma_tangent = A Sigma_additive A^T, A = diag(R(-yaw), 1), yaw being that of the pose the error is
taken at (the measured increment for a between factor, the estimate for a marginal).
"""

from __future__ import annotations

import math
from functools import partial

import gtsam
import numpy as np

from . import se2
from .config import Backend, EstimatorConfig
from .measurements import Absolute, Kind, Relative

__all__ = ["GraphBackend"]


def _x(k: int) -> int:
    return gtsam.symbol("x", k)


def _b(k: int) -> int:
    return gtsam.symbol("b", k)


def _frame(yaw: float) -> np.ndarray:
    a = np.eye(3)
    a[0:2, 0:2] = se2.rot2(yaw)
    return a


def _gyro_error(z: float, dt: float, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
    """e = wrap(yaw_k - yaw_{k-1} + b_k dt - z)."""
    keys = this.keys()
    p0, p1 = values.atPose2(keys[0]), values.atPose2(keys[1])
    b = values.atVector(keys[2])[0]
    e = se2.wrap_angle(p1.theta() - p0.theta() + b * dt - z)
    if H is not None:
        H[0] = np.array([[0.0, 0.0, -1.0]])
        H[1] = np.array([[0.0, 0.0, 1.0]])
        H[2] = np.array([[dt]])
    return np.array([e])


def _position_error(z: np.ndarray, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
    """e = t - z, with d t / d tangent = [R(yaw), 0]."""
    p = values.atPose2(this.keys()[0])
    if H is not None:
        j = np.zeros((2, 3))
        j[:, 0:2] = se2.rot2(p.theta())
        H[0] = j
    return np.array([p.x() - z[0], p.y() - z[1]])


def _heading_error(z: float, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
    p = values.atPose2(this.keys()[0])
    if H is not None:
        H[0] = np.array([[0.0, 0.0, 1.0]])
    return np.array([se2.wrap_angle(p.theta() - z)])


def _range_error(anchor: np.ndarray, d: float, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
    p = values.atPose2(this.keys()[0])
    v = np.array([p.x() - anchor[0], p.y() - anchor[1]])
    r = max(math.hypot(v[0], v[1]), 1e-9)
    if H is not None:
        j = np.zeros((1, 3))
        j[0, 0:2] = (v / r) @ se2.rot2(p.theta())
        H[0] = j
    return np.array([r - d])


class GraphBackend:
    """Factor-graph smoother fed by the estimator with the accepted measurements of each node."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.config = config
        self.fixed_lag = config.backend == Backend.FIXED_LAG

    def _new_smoother(self):
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.config.relinearize_threshold)
        params.relinearizeSkip = self.config.relinearize_skip
        if self.fixed_lag:
            return gtsam.IncrementalFixedLagSmoother(self.config.smoother_lag, params)
        return gtsam.ISAM2(params)

    def reset(self, t: float, pose: np.ndarray, cov: np.ndarray, bias_var: float) -> None:
        self.smoother = self._new_smoother()
        self.keys: dict[float, int] = {t: 0}
        self.next_key = 1
        self.factors: dict[float, list[int]] = {}  # node stamp -> factor indices it owns
        self._pending: list[tuple[float, gtsam.NonlinearFactor]] = []  # (owner stamp, factor)
        self._values: dict[int, tuple[float, np.ndarray, float]] = {}  # key -> (stamp, pose, bias)
        self._remove: list[int] = []
        self._inserted = {_x(0)}
        graph = gtsam.NonlinearFactorGraph()
        a = _frame(-pose[2])
        graph.add(gtsam.PriorFactorPose2(_x(0), gtsam.Pose2(*pose), gtsam.noiseModel.Gaussian.Covariance(a @ cov @ a.T)))
        graph.add(gtsam.PriorFactorVector(_b(0), np.zeros(1), gtsam.noiseModel.Diagonal.Variances(np.array([bias_var]))))
        values = gtsam.Values()
        values.insert(_x(0), gtsam.Pose2(*pose))
        values.insert(_b(0), np.zeros(1))
        self._update(graph, values, {_x(0): t, _b(0): t}, [], tag=None)

    # -- building factors -----------------------------------------------------------------
    def _event_factor(self, ev) -> gtsam.NonlinearFactor:
        if isinstance(ev, Relative):
            a = _frame(-ev.z[2])
            noise = gtsam.noiseModel.Gaussian.Covariance(a @ ev.cov @ a.T)
            return gtsam.BetweenFactorPose2(_x(self.keys[ev.t0]), _x(self.keys[ev.t1]), gtsam.Pose2(*ev.z), noise)
        assert isinstance(ev, Absolute)
        key = [_x(self.keys[ev.t])]
        noise = gtsam.noiseModel.Gaussian.Covariance(ev.cov)
        if ev.kind == Kind.POSITION:
            return gtsam.CustomFactor(noise, key, partial(_position_error, ev.z.copy()))
        if ev.kind == Kind.HEADING:
            return gtsam.CustomFactor(noise, key, partial(_heading_error, float(ev.z[0])))
        return gtsam.CustomFactor(noise, key, partial(_range_error, ev.anchor.copy(), float(ev.z[0])))

    def _interval_factors(self, group: dict, graph: gtsam.NonlinearFactorGraph) -> None:
        c = self.config
        k0, k1 = self.keys[group["t_prev"]], self.keys[group["t"]]
        dt = group["t"] - group["t_prev"]
        q = np.array([c.motion_sigma_xy ** 2, c.motion_sigma_xy ** 2, c.motion_sigma_yaw ** 2]) * dt
        graph.add(gtsam.BetweenFactorPose2(_x(k0), _x(k1), gtsam.Pose2(), gtsam.noiseModel.Diagonal.Variances(q)))
        qb = np.array([max(c.gyro_bias_walk ** 2 * dt, 1e-18)])
        graph.add(gtsam.BetweenFactorVector(_b(k0), _b(k1), np.zeros(1), gtsam.noiseModel.Diagonal.Variances(qb)))
        if group["gyro"] is not None:
            z, gdt, var = group["gyro"]
            noise = gtsam.noiseModel.Diagonal.Variances(np.array([var]))
            graph.add(gtsam.CustomFactor(noise, [_x(k0), _x(k1), _b(k1)], partial(_gyro_error, z, gdt)))

    def replace_from(self, stamp: float, groups: list[dict], ekf=None) -> None:
        """Drop every factor owned by nodes at or after `stamp` and add `groups` in their place.

        Changes are queued and reach the smoother at the next query, so that the measurements of
        one step cost one smoother update."""
        for t in [t for t in self.factors if t >= stamp]:
            self._remove.extend(self.factors.pop(t))
        self._pending = [(t, f) for t, f in self._pending if t < stamp]
        for g in groups:
            t = g["t"]
            if t not in self.keys:
                self.keys[t] = self.next_key
                self.next_key += 1
            k = self.keys[t]
            if _x(k) not in self._inserted:
                self._values[k] = (t, g["pose"], g["bias"])
            graph = gtsam.NonlinearFactorGraph()
            if g["t_prev"] is not None:
                self._interval_factors(g, graph)
            for ev in g["events"]:
                graph.add(self._event_factor(ev))
            self._pending.extend((t, graph.at(i)) for i in range(graph.size()))

    def add_events(self, t: float, events: list) -> None:
        """Add accepted measurements at the (already present) node t."""
        self._pending.extend((t, self._event_factor(ev)) for ev in events)

    def _flush(self) -> None:
        if not self._pending and not self._remove:
            return
        graph = gtsam.NonlinearFactorGraph()
        for _, f in self._pending:
            graph.add(f)
        values = gtsam.Values()
        stamps = {}
        for k, (t, pose, bias) in self._values.items():
            values.insert(_x(k), gtsam.Pose2(*pose))
            values.insert(_b(k), np.array([bias]))
            stamps[_x(k)] = stamps[_b(k)] = t
            self._inserted.add(_x(k))
        self._update(graph, values, stamps, self._remove, tag=[t for t, _ in self._pending])
        self._pending, self._values, self._remove = [], {}, []
        # One update is one Gauss-Newton step from the old linearisation point; the extra ones
        # move the linearisation point, so the estimate converges to the graph's optimum.
        for _ in range(self.config.smoother_iterations):
            self._update(gtsam.NonlinearFactorGraph(), gtsam.Values(), {}, [], tag=None)

    def _update(self, graph, values, stamps, remove, tag) -> None:
        if self.fixed_lag:
            self.smoother.update(graph, values, stamps, remove)
            idx = list(self.smoother.getISAM2Result().getNewFactorsIndices())
        else:
            idx = list(self.smoother.update(graph, values, remove).getNewFactorsIndices())
        if tag is not None:
            for t, i in zip(tag, idx):
                self.factors.setdefault(t, []).append(i)

    def forget_before(self, stamp: float) -> None:
        """Stop tracking nodes older than `stamp`; their factors stay in the smoother."""
        for t in [t for t in self.keys if t < stamp]:
            del self.keys[t]
            self.factors.pop(t, None)

    # -- queries ----------------------------------------------------------------------------
    def estimate(self, stamp: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(pose, 3x3 world-frame additive covariance, bias, bias variance) at node `stamp`."""
        self._flush()
        k = self.keys[stamp]
        sm = self.smoother
        p = sm.calculateEstimatePose2(_x(k))
        pose = np.array([p.x(), p.y(), p.theta()])
        a = _frame(pose[2])
        cov = a @ sm.marginalCovariance(_x(k)) @ a.T
        b = float(sm.calculateEstimateVector(_b(k))[0])
        bv = float(sm.marginalCovariance(_b(k))[0, 0])
        return pose, 0.5 * (cov + cov.T), b, bv

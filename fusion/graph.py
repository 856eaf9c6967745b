"""GTSAM pose-graph backends: `gtsam.ISAM2` over the whole history, or
`gtsam.IncrementalFixedLagSmoother` over a lag.

Variables: one pose X(k) (gtsam.Pose2) per node, and one gyro bias B(s) (1-vector, rad/s) per
bias segment that holds a node (`EstimatorConfig.gyro_bias_segment`; a single B(0) for a constant
bias). Per node interval (t_prev, t]: a BetweenFactorPose2 motion prior whose mean is the
interpolated odometry over the interval (zero where none covers it) and whose covariance is the
random walk's, a BetweenFactorVector bias random walk when the interval crosses into a new bias
segment, and, when gyro samples cover it, a gyro factor on (X(k-1), X(k), B(s)). Measurements
become BetweenFactorPose2 (increments), PoseTranslationPrior2D (position), PoseRotationPrior2D
(heading) or a range factor to a known anchor.

Once the estimator carries velocity and accelerometer bias (`fusion.inertial`), each node also
has a velocity V(k) (2-vector, world frame, m/s), each bias segment an accelerometer bias
A(s) (2-vector, body frame, m/s^2), and the run one scale-factor error S(0) (2-vector): per
interval a BetweenFactorVector velocity random walk, a BetweenFactorVector bias random walk
across segments, and the preintegrated-acceleration factor on (X(k-1), X(k), V(k-1), V(k), A(s),
S(0)); a zero-velocity update is a PriorFactorVector on V(k).

Both smoothers factorise with QR rather than Cholesky: with odometry alone the global pose is
unobservable and its marginal grows without bound while each step stays tight, and Cholesky,
which squares the condition number, calls such a system indeterminate after a few hundred to a
few thousand steps (the CMU Plaza logs: about 820 and 1550 steps).

Covariances at the API are over additive (x, y, yaw) perturbations; gtsam's are over the tangent
space (v_x, v_y, omega) of the pose on the right. They are converted with
Sigma_tangent = A Sigma_additive A^T, A = diag(R(-yaw), 1), yaw being that of the pose the error is
taken at (the measured increment for a between factor, the estimate for a marginal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import gtsam
import numpy as np

from . import inertial, se2
from .config import Backend, EstimatorConfig
from .measurements import Absolute, GyroInterval, Kind, NodeGroup, Relative

__all__ = ["GraphBackend", "isam2_params"]


def _x(k: int) -> int:
    return gtsam.symbol("x", k)


def _b(segment: int) -> int:
    return gtsam.symbol("b", segment)


def _v(k: int) -> int:
    return gtsam.symbol("v", k)


def _a(segment: int) -> int:
    return gtsam.symbol("a", segment)


_S = gtsam.symbol("s", 0)  # the accelerometer's scale-factor error, one for the run


def _accel_error(m: inertial.AccelInterval, fixed_scale: np.ndarray | None, this: gtsam.CustomFactor,
                 values: gtsam.Values, H) -> np.ndarray:
    """e = h(x) - [dp; dv] (fusion.inertial) over X(k-1), X(k), V(k-1), V(k), A(s) and S(0), or with
    the scale-factor error `fixed_scale` instead of S(0) where no odometry calibrates it. A Pose2's
    tangent moves its translation by R(yaw) (v_x, v_y), so d e / d xi = [d e / d p R(yaw), d e / d yaw]."""
    k = this.keys()
    x0, x1 = values.atPose2(k[0]), values.atPose2(k[1])
    v0, v1, ba = values.atVector(k[2]), values.atVector(k[3]), values.atVector(k[4])
    sc = values.atVector(k[5]) if fixed_scale is None else fixed_scale
    p0, p1 = np.array([x0.x(), x0.y()]), np.array([x1.x(), x1.y()])
    e = inertial.predict(m, p0, x0.theta(), v0, p1, v1, ba, sc) - m.z
    if H is not None:
        J = inertial.jacobians(m, p0, x0.theta(), v0, p1, v1, sc)
        H[0] = np.hstack([J["p0"] @ se2.rot2(x0.theta()), J["yaw0"]])
        H[1] = np.hstack([J["p1"] @ se2.rot2(x1.theta()), np.zeros((4, 1))])
        H[2], H[3], H[4] = J["v0"], J["v1"], J["ba"]
        if fixed_scale is None:
            H[5] = inertial.scale_jacobian(m, p0, x0.theta(), v0, p1, v1)
    return e


def _frame(yaw: float) -> np.ndarray:
    """diag(R(yaw), 1)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_ZERO2 = np.zeros(2)
_GYRO_J0 = np.array([[0.0, 0.0, -1.0]])
_GYRO_J1 = np.array([[0.0, 0.0, 1.0]])


def _range_error(anchor: np.ndarray, d: float, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
    """e = |t - anchor| - d, with d e / d tangent = [u^T R(yaw), 0], u the unit vector from the anchor."""
    p = values.atPose2(this.keys()[0])
    v = np.array([p.x() - anchor[0], p.y() - anchor[1]])
    r = max(math.hypot(v[0], v[1]), 1e-9)
    if H is not None:
        j = np.zeros((1, 3))
        j[0, 0:2] = (v / r) @ se2.rot2(p.theta())
        H[0] = j
    return np.array([r - d])


def isam2_params(config: EstimatorConfig) -> gtsam.ISAM2Params:
    """The smoothers' settings: relinearisation and wildfire thresholds from `config`, QR
    factorisation (see the module docstring), and reused factor slots."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(config.relinearize_threshold)
    params.relinearizeSkip = config.relinearize_skip
    params.setFactorization("QR")
    # Replays and marginalisation remove factors all the time: reuse their slots, or the
    # smoother's factor list, and the cost of every update, grows with the run's length.
    params.findUnusedFactorSlots = True
    params.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(config.wildfire_threshold))
    return params


@dataclass
class _Node:
    """A node the backend tracks: its pose variable's index, its bias segment, and the indices
    (in the smoother) of the factors it owns."""

    key: int
    segment: int
    factors: list[int]
    accel_segment: int = 0


class GraphBackend:
    """Factor-graph smoother fed by the estimator with the accepted measurements of each node."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.config = config
        self.fixed_lag = config.backend == Backend.FIXED_LAG
        self._walk_noises: dict[int, gtsam.noiseModel.Base] = {}
        self._noises: dict[tuple, gtsam.noiseModel.Base] = {}

    def _new_smoother(self):
        params = isam2_params(self.config)
        if self.fixed_lag:
            return gtsam.IncrementalFixedLagSmoother(self.config.smoother_lag, params)
        return gtsam.ISAM2(params)

    def reset(self, t: float, pose: np.ndarray, cov: np.ndarray, bias_var: float, bias: float = 0.0,
              inertial: tuple[float, float, float, tuple[float, float]] | None = None) -> None:
        """Start over with the prior `pose` (x, y, yaw), `cov` (additive, world frame) and the
        bias prior N(bias, bias_var) at stamp t; `inertial` = (velocity variance, accelerometer
        bias variance, scale-factor variance, scale-factor mean (2,)) adds the priors N(0, .) on V
        and A of that node and N(mean, .) on S (None: no velocity)."""
        self.smoother = self._new_smoother()
        segment = self.config.bias_segment(t, t)
        self.nodes: dict[float, _Node] = {t: _Node(0, segment, [])}
        self.next_key = 1
        self._pending: list[tuple[float, gtsam.NonlinearFactor]] = []  # (owner stamp, factor)
        # Initial values of variables not yet in the smoother, from the newest filter estimate.
        self._new_poses: dict[int, np.ndarray] = {}
        self._new_biases: dict[int, float] = {}
        self._new_stamps: dict[int, float] = {}
        self._remove: list[int] = []
        self._biases = {segment}  # segments whose bias variable exists or is pending
        self.inertial = inertial is not None
        aseg = self.config.accel_segment(t, t)
        self.nodes[t].accel_segment = aseg
        self._new_vels: dict[int, np.ndarray] = {}
        self._new_abiases: dict[int, np.ndarray] = {}
        self._abiases = {aseg}
        self._newest_aseg = aseg
        self._newest, self._newest_segment = t, segment
        self._cache: tuple[float, tuple] | None = None
        graph = gtsam.NonlinearFactorGraph()
        a = _frame(-pose[2])
        graph.add(gtsam.PriorFactorPose2(_x(0), gtsam.Pose2(*pose),
                                         gtsam.noiseModel.Gaussian.Covariance(a @ cov @ a.T)))
        graph.add(gtsam.PriorFactorVector(_b(segment), np.full(1, bias),
                                          gtsam.noiseModel.Diagonal.Variances(np.array([bias_var]))))
        values = gtsam.Values()
        values.insert(_x(0), gtsam.Pose2(*pose))
        values.insert(_b(segment), np.full(1, bias))
        stamps = {_x(0): t, _b(segment): t}
        if inertial is not None:
            vv, av, sv, smean = inertial
            scale0 = np.array(smean, dtype=float)
            graph.add(gtsam.PriorFactorVector(_v(0), np.zeros(2), gtsam.noiseModel.Isotropic.Variance(2, vv)))
            graph.add(gtsam.PriorFactorVector(_a(aseg), np.zeros(2), gtsam.noiseModel.Isotropic.Variance(2, av)))
            graph.add(gtsam.PriorFactorVector(_S, scale0, gtsam.noiseModel.Isotropic.Variance(2, sv)))
            values.insert(_v(0), np.zeros(2))
            values.insert(_a(aseg), np.zeros(2))
            values.insert(_S, scale0)
            stamps[_v(0)] = stamps[_a(aseg)] = stamps[_S] = t
        self._update(graph, values, stamps, [], owners=None)

    # -- building factors -----------------------------------------------------------------
    def _event_factor(self, ev) -> gtsam.NonlinearFactor:
        if isinstance(ev, Relative):
            a = _frame(-ev.z[2])
            noise = gtsam.noiseModel.Gaussian.Covariance(a @ ev.cov @ a.T)
            return gtsam.BetweenFactorPose2(_x(self.nodes[ev.t0].key), _x(self.nodes[ev.t1].key),
                                            gtsam.Pose2(*ev.z), noise)
        assert isinstance(ev, Absolute)
        key = _x(self.nodes[ev.t].key)
        noise = gtsam.noiseModel.Gaussian.Covariance(ev.cov)
        if ev.kind == Kind.POSITION:
            return gtsam.PoseTranslationPrior2D(key, ev.z.copy(), noise)
        if ev.kind == Kind.HEADING:
            return gtsam.PoseRotationPrior2D(key, gtsam.Rot2(float(ev.z[0])), noise)
        if ev.kind == Kind.VELOCITY:
            return gtsam.PriorFactorVector(_v(self.nodes[ev.t].key), ev.z.copy(), noise)
        return gtsam.CustomFactor(noise, [key], partial(_range_error, ev.anchor.copy(), float(ev.z[0])))

    def _interval_factors(self, g: NodeGroup) -> list[gtsam.NonlinearFactor]:
        c = self.config
        k0, k1 = self.nodes[g.t_prev].key, self.nodes[g.t].key
        out = []
        if not any(isinstance(ev, Relative) and ev.t0 == g.t_prev for ev in g.events):
            dt = g.t - g.t_prev
            q = np.array([c.motion_sigma_xy ** 2, c.motion_sigma_xy ** 2, c.motion_sigma_yaw ** 2]) * dt
            out.append(gtsam.BetweenFactorPose2(_x(k0), _x(k1), gtsam.Pose2(*g.motion),
                                                gtsam.noiseModel.Diagonal.Variances(q)))
        if g.segment != g.prev_segment:
            out.append(gtsam.BetweenFactorVector(_b(g.prev_segment), _b(g.segment), np.zeros(1),
                                                 self._walk_noise(g.segment - g.prev_segment)))
        if g.gyro is not None:
            out.append(self._gyro_factor(_x(k0), _x(k1), _b(g.segment), g.gyro, float(g.pose[2]), g.bias))
        if g.velocity is not None:
            dt = g.t - g.t_prev
            out.append(gtsam.BetweenFactorVector(_v(k0), _v(k1), _ZERO2, self._noise(2, c.velocity_sigma ** 2 * dt)))
            if g.accel_segment != g.prev_accel_segment:
                var = c.accel_bias_walk ** 2 * c.gyro_bias_segment * (g.accel_segment - g.prev_accel_segment)
                out.append(gtsam.BetweenFactorVector(_a(g.prev_accel_segment), _a(g.accel_segment), _ZERO2,
                                                     self._noise(2, var)))
            if g.accel is not None:
                keys = [_x(k0), _x(k1), _v(k0), _v(k1), _a(g.accel_segment)]
                if g.fixed_scale is None:
                    keys.append(_S)
                noise = self._noises.get(("accel", g.accel.dt))
                if noise is None:
                    noise = self._noises[("accel", g.accel.dt)] = gtsam.noiseModel.Gaussian.Covariance(g.accel.cov)
                out.append(gtsam.CustomFactor(noise, keys, partial(_accel_error, g.accel, g.fixed_scale)))
        return out

    def _noise(self, dim: int, var: float) -> gtsam.noiseModel.Base:
        """An isotropic noise model, cached: node intervals mostly repeat the same few lengths."""
        noise = self._noises.get((dim, var))
        if noise is None:
            if len(self._noises) > 256:
                self._noises.clear()
            noise = self._noises[(dim, var)] = gtsam.noiseModel.Isotropic.Variance(dim, var)
        return noise

    def _walk_noise(self, segments: int) -> gtsam.noiseModel.Base:
        """Noise of the bias random walk across `segments` segments (cached: nearly always 1)."""
        noise = self._walk_noises.get(segments)
        if noise is None:
            var = self.config.gyro_bias_walk ** 2 * self.config.gyro_bias_segment * segments
            noise = self._walk_noises[segments] = gtsam.noiseModel.Diagonal.Variances(np.array([var]))
        return noise

    @staticmethod
    def _gyro_factor(x0: int, x1: int, b: int, gyro: GyroInterval, yaw1: float, bias: float) -> gtsam.NonlinearFactor:
        """e = wrap(yaw_1 - yaw_0 + b dt - z), kept as a linear factor.

        The error is linear in the variables' local coordinates (a Pose2's third tangent
        coordinate is exactly its yaw change, a vector's is its difference), so the Jacobian
        [[0, 0, -1], [0, 0, 1], [dt]] holds at every linearisation point and a
        gtsam.LinearContainerFactor represents the factor exactly, without a Python callback at
        each relinearisation. It is linearised at yaw_1 (the filter's estimate), bias, and
        yaw_0 = yaw_1 - (z - bias dt), where e = 0; any point within pi of the estimate would do.
        """
        yaw0 = yaw1 - (gyro.z - bias * gyro.dt)
        noise = gtsam.noiseModel.Diagonal.Variances(np.array([gyro.var]))
        linear = gtsam.JacobianFactor(x0, _GYRO_J0, x1, _GYRO_J1, b, np.array([[gyro.dt]]), np.zeros(1), noise)
        point = gtsam.Values()
        point.insert(x0, gtsam.Pose2(0.0, 0.0, yaw0))
        point.insert(x1, gtsam.Pose2(0.0, 0.0, yaw1))
        point.insert(b, np.array([bias]))
        return gtsam.LinearContainerFactor(linear, point)

    def replace_from(self, stamp: float, groups: list[NodeGroup]) -> None:
        """Drop every factor owned by nodes at or after `stamp` and add `groups` in their place.
        The estimator replays whole suffixes of its history, so `groups` are those nodes, from
        `stamp` on.

        Changes are queued and reach the smoother at the next query, so that the measurements of
        one step cost one smoother update."""
        for g in groups:
            node = self.nodes.get(g.t)
            if node is not None and node.factors:
                self._remove.extend(node.factors)
                node.factors = []
        if self._pending and self._pending[-1][0] >= stamp:
            self._pending = [(t, f) for t, f in self._pending if t < stamp]
        self._cache = None
        for g in groups:
            node = self.nodes.get(g.t)
            if node is None:
                node = self.nodes[g.t] = _Node(self.next_key, g.segment, [])
                self.next_key += 1
                self._new_poses[node.key] = g.pose
            elif node.key in self._new_poses:
                self._new_poses[node.key] = g.pose
            if g.segment not in self._biases:
                self._biases.add(g.segment)
                self._new_biases[g.segment] = g.bias
            elif g.segment in self._new_biases:
                self._new_biases[g.segment] = g.bias
            self._new_stamps[_x(node.key)] = g.t
            self._new_stamps[_b(g.segment)] = max(g.t, self._new_stamps.get(_b(g.segment), g.t))
            if g.velocity is not None:
                self._add_inertial_values(node, g)
            if g.t >= self._newest:
                self._newest, self._newest_segment = g.t, g.segment
                self._newest_aseg = g.accel_segment
            if g.t_prev is not None:
                self._pending.extend((g.t, f) for f in self._interval_factors(g))
            self._pending.extend((g.t, self._event_factor(ev)) for ev in g.events)

    def _add_inertial_values(self, node: _Node, g: NodeGroup) -> None:
        """Initial values (the filter's) and stamps of a node's velocity and its accelerometer bias."""
        node.accel_segment = g.accel_segment
        if node.key in self._new_poses:
            self._new_vels[node.key] = g.velocity
        if g.accel_segment not in self._abiases:
            self._abiases.add(g.accel_segment)
            self._new_abiases[g.accel_segment] = g.accel_bias
        elif g.accel_segment in self._new_abiases:
            self._new_abiases[g.accel_segment] = g.accel_bias
        self._new_stamps[_v(node.key)] = g.t
        self._new_stamps[_a(g.accel_segment)] = max(g.t, self._new_stamps.get(_a(g.accel_segment), g.t))

    def add_events(self, t: float, events: list) -> None:
        """Add accepted measurements at the (already present) node t."""
        self._pending.extend((t, self._event_factor(ev)) for ev in events)
        self._cache = None

    def _flush(self) -> None:
        if not self._pending and not self._remove:
            return
        graph = gtsam.NonlinearFactorGraph()
        for _, f in self._pending:
            graph.add(f)
        values = gtsam.Values()
        for k, pose in self._new_poses.items():
            values.insert(_x(k), gtsam.Pose2(*pose))
        for segment, bias in self._new_biases.items():
            values.insert(_b(segment), np.array([bias]))
        for k, v in self._new_vels.items():
            values.insert(_v(k), np.asarray(v, dtype=float))
        for segment, ba in self._new_abiases.items():
            values.insert(_a(segment), np.asarray(ba, dtype=float))
        stamps = self._new_stamps
        if self.fixed_lag:
            # A variable leaves the window a lag after the last factor that touched it arrived: a
            # node more than a lag after its predecessor must not find that predecessor being
            # marginalised in the update that links them. The newest bias stays in the window
            # however long ago its segment began.
            for _, f in self._pending:
                for key in f.keys():
                    stamps[key] = self._newest
            stamps[_b(self._newest_segment)] = self._newest
            if self.inertial:
                stamps[_a(self._newest_aseg)] = stamps[_S] = self._newest
        self._update(graph, values, stamps, self._remove, owners=[t for t, _ in self._pending])
        self._pending, self._new_poses, self._new_biases, self._new_stamps, self._remove = [], {}, {}, {}, []
        if self.inertial:
            self._new_vels, self._new_abiases = {}, {}
        # One update is one Gauss-Newton step from the old linearisation point; the extra ones
        # move the linearisation point, so the estimate converges to the graph's optimum.
        for _ in range(self.config.smoother_iterations):
            self._update(gtsam.NonlinearFactorGraph(), gtsam.Values(), {}, [], owners=None)

    def _update(self, graph, values, stamps, remove, owners) -> None:
        if self.fixed_lag:
            self.smoother.update(graph, values, stamps, remove)
            idx = self.smoother.getISAM2Result().getNewFactorsIndices()
        else:
            idx = self.smoother.update(graph, values, remove).getNewFactorsIndices()
        if owners is not None:
            for t, i in zip(owners, idx):
                node = self.nodes.get(t)
                if node is not None:  # else forgotten while its factors were queued: never replaced
                    node.factors.append(i)

    def forget_before(self, stamp: float) -> None:
        """Stop tracking nodes older than `stamp`; their factors stay in the smoother."""
        for t in [t for t in self.nodes if t < stamp]:
            del self.nodes[t]

    # -- queries ----------------------------------------------------------------------------
    def estimate(self, stamp: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(pose, 3x3 world-frame additive covariance, bias, bias variance) at node `stamp`."""
        self._flush()
        if self._cache is not None and self._cache[0] == stamp:
            pose, cov, b, bv = self._cache[1]
            return pose.copy(), cov.copy(), b, bv
        node = self.nodes[stamp]
        sm = self.smoother
        p = sm.calculateEstimatePose2(_x(node.key))
        pose = np.array([p.x(), p.y(), p.theta()])
        a = _frame(pose[2])
        cov = a @ sm.marginalCovariance(_x(node.key)) @ a.T
        b = float(sm.calculateEstimateVector(_b(node.segment))[0])
        bv = float(sm.marginalCovariance(_b(node.segment))[0, 0])
        cov = 0.5 * (cov + cov.T)
        self._cache = (stamp, (pose.copy(), cov.copy(), b, bv))
        return pose, cov, b, bv

    def inertial_estimate(self, stamp: float) -> tuple[np.ndarray, ...]:
        """(velocity (2,), its 2x2 covariance, accelerometer bias (2,), its 2x2 covariance, scale-factor
        error (2,), its 2x2 covariance) at node `stamp`."""
        self._flush()
        node = self.nodes[stamp]
        sm = self.smoother
        kv, ka = _v(node.key), _a(node.accel_segment)
        return (np.asarray(sm.calculateEstimateVector(kv), dtype=float), np.asarray(sm.marginalCovariance(kv)),
                np.asarray(sm.calculateEstimateVector(ka), dtype=float), np.asarray(sm.marginalCovariance(ka)),
                np.asarray(sm.calculateEstimateVector(_S), dtype=float), np.asarray(sm.marginalCovariance(_S)))

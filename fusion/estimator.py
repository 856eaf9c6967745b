"""`Estimator`: the one facade robot code talks to.

Measurements are kept in a history window and applied in time order at *nodes*: the stamps that
odometry intervals start or end at and that absolute fixes carry. Between consecutive nodes the
pose follows a random walk around the motion of the odometry that covers the interval
(interpolated at constant twist when the interval is part of a longer one), gyro samples are
preintegrated into one yaw increment, accelerometer samples into one position and velocity
change (`fusion.inertial`, whose docstring has the equations; the state then carries the
velocity and the accelerometer bias), and relative increments connect any two nodes. A
measurement that arrives late (inside the window) makes the estimator rewind to the last node it
does not affect and replay from there, so the estimate is the one in-order arrival would have
given.

The EKF engine runs for every backend: it is the filter for `Backend.EKF`, and it makes the
gating decisions (innovation, its covariance, NIS) for all backends, so that they fuse the same
measurements. The gtsam backends receive the accepted measurements as factors and smooth them.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right, insort
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache

import numpy as np
from scipy.stats import chi2

from . import se2
from .config import Backend, EstimatorConfig, LatePolicy
from .ekf import ACCEL_BIAS, ACCEL_SCALE, VEL, EkfEngine, Innovation
from .gyro import GyroBuffer
from .inertial_estimator import ACCEL_SOURCE, InertialMixin
from .inertial import AccelBuffer
from .measurements import (MOTION_KINDS, Absolute, DiscreteAction, GyroInterval, Kind, NodeGroup, Relative,
                           action_increment, wheel_increment)
from .results import GoalEstimate, Recovery, SourceCounts, SourceHealth, State
from .validation import check_covariance, check_interval, check_positive, check_samples, check_stamp, check_vector

__all__ = ["Estimator"]

IMU_SOURCE = "imu"
RECOVERY_KINDS = (Kind.POSITION, Kind.HEADING, Kind.RANGE)  # the fixes a gate recovery watches


@lru_cache(maxsize=64)
def _gate_threshold(quantile: float, dof: int) -> float:
    return float(chi2.ppf(quantile, dof))


class Estimator(InertialMixin):
    """Fuses SE(2) increments, wheel odometry, gyro, ranges and absolute fixes.

    Frames (REP-103): poses are (x, y, yaw) of the body in the world frame fixed at `reset`;
    increments are inverse(T_t0) T_t1. Stamps in seconds, distances in metres, angles in radians.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        if config is not None and not isinstance(config, EstimatorConfig):
            raise TypeError(f"config must be an EstimatorConfig, got {type(config).__name__}")
        self.config = config if config is not None else EstimatorConfig()
        self._ekf = EkfEngine()
        self._graph = None
        if self.config.backend != Backend.EKF:
            from .graph import GraphBackend

            self._graph = GraphBackend(self.config)
        self._ready = False
        self._batch_depth = 0  # nesting of batch() blocks; a reset inside one stays in it
        self.reset()

    # -- lifecycle ----------------------------------------------------------------------------
    def reset(self, t: float = 0.0, pose=(0.0, 0.0, 0.0), cov=None, goal=None) -> None:
        """Start over at stamp `t` with `pose` (x, y, yaw) and its 3x3 covariance (default from
        `config.prior_sigma`). `goal` (x, y) is the point-goal in the frame of `pose`."""
        src = "reset"
        t = check_stamp(src, "t", t)
        pose = check_vector(src, "pose", pose, 3)
        pose[2] = se2.wrap_angle(pose[2])
        if cov is None:
            cov = np.diag(np.square(self.config.prior_sigma))
        cov = check_covariance(src, "cov", cov, 3)
        goal_w = None
        if goal is not None:
            goal_w = se2.transform_point(pose, check_vector(src, "goal", goal, 2))
        self._t0 = t
        self._goal_w = goal_w
        self._nodes: list[float] = [t]
        self._snap: dict[float, tuple] = {}
        self._rel: list[Relative] = []  # sorted by t1
        self._rel_t1: list[float] = []
        self._at_node: dict[float, list] = defaultdict(list)  # events applied at each node
        self._gyro = GyroBuffer()
        self._gyro_result: dict[float, Innovation] = {}  # node stamp -> gyro update of its interval
        self._gyro_interval: dict[float, GyroInterval] = {}  # node stamp -> its interval's gyro
        self._prior_cover: dict[float, Relative | None] = {}  # node stamp -> what its motion prior followed
        self._accel = AccelBuffer()
        self._accel_result: dict[float, Innovation] = {}  # node stamp -> accelerometer update of its interval
        self._accel_interval: dict = {}  # node stamp -> its interval's preintegrated accelerations
        self._inertial = False  # velocity and accelerometer bias in the state (first accel or ZUPT)
        self._seq = 0
        self._newest = t
        self._archived: dict[str, SourceCounts] = defaultdict(SourceCounts)  # decisions of pruned nodes
        self._last_nis: dict[str, float] = {}
        self._last_stamp: dict[str, float] = {}
        self._prunable = 0
        self._widen: dict[float, tuple[float, float]] = {}  # node stamp -> pose variance added (gate recovery)
        self._recovered_at: dict[str, float] = {}  # source -> node of its last gate recovery
        self._recoveries: list[Recovery] = []
        self._pending: float | None = None  # inside batch(): the oldest node stamp still to process
        self._ekf.reset(pose, cov, self.config.gyro_bias_sigma ** 2)
        self._prior = self._ekf.snapshot()
        self._snap[t] = self._prior
        if self._graph is not None:
            self._graph.reset(t, pose, cov, self.config.gyro_bias_sigma ** 2)
        self._ready = True

    @contextmanager
    def batch(self) -> Iterator[Estimator]:
        """Add several measurements and process them once, when the block ends.

        ``with est.batch(): est.add_imu(...); est.add_odometry(...); est.add_stationary(...)``
        gives the estimate that adding them one at a time gives (the same canonical order at each
        node), but each affected node is processed once instead of once per measurement: a step's
        VO, wheel and zero-velocity update, say, cost one node update, not three. Inside the
        block the add_* calls check their input and return True for a measurement queued (False:
        too late); the gate decides at the end (`health()`). Position, heading and range fixes
        are processed at once when a gate recovery watches them (`EstimatorConfig.gate_recovery`
        acts on each refusal). Queries (`state`, `goal`, `health`, `last_innovation`) inside the
        block process what is queued first. Blocks nest; the outermost one processes. If the
        block raises, what was queued before is still processed."""
        self._require_ready()
        self._batch_depth += 1
        try:
            yield self
        finally:
            self._batch_depth -= 1
            if self._batch_depth == 0:
                self._flush()

    # -- measurements ---------------------------------------------------------------------------
    def add_odometry(self, t0: float, t1: float, delta, cov, source: str = "vo") -> bool:
        """An SE(2) increment `delta` = (dx, dy, dyaw) of the body at t1 in the body frame at t0,
        with its 3x3 covariance over additive (dx, dy, dyaw). Returns True if fused (False: gated
        or too late)."""
        source = self._check_source(source)
        t0, t1 = check_interval(source, t0, t1)
        z = check_vector(source, "delta", delta, 3)
        z[2] = se2.wrap_angle(z[2])
        cov = check_covariance(source, "cov", cov, 3)
        return self._add_relative(Relative(t0, t1, z, cov, source, Kind.ODOMETRY, self._next_seq()))

    def add_wheel(self, t0: float, t1: float, distance: float, dyaw: float, cov=None,
                  source: str = "wheel") -> bool:
        """Wheel odometry over [t0, t1]: arc length `distance` (m, negative when reversing) and
        heading change `dyaw` (rad), with a 2x2 covariance over (distance, dyaw); by default the
        slip-proportional one of the config."""
        source = self._check_source(source)
        t0, t1 = check_interval(source, t0, t1)
        s = float(check_vector(source, "distance", distance, 0))
        th = float(check_vector(source, "dyaw", dyaw, 0))
        c = self.config
        if cov is None:
            cov = c.wheel_covariance(s, th)
        cov = check_covariance(source, "cov", cov, 2)
        z, cov3 = wheel_increment(s, th, cov, c.wheel_lateral_var(s, th))
        return self._add_relative(Relative(t0, t1, z, cov3, source, Kind.WHEEL, self._next_seq()))

    def add_action(self, t0: float, t1: float, action: int, noise_multiplier: float = 0.5,
                   source: str = "action") -> bool:
        """Prior of a commanded discrete action (STOP=0, FORWARD=1, LEFT=2, RIGHT=3) over [t0, t1],
        from the LoCoBot actuation-noise model. It is gated like any source, so a blocked robot's
        command is refused when the other sensors disagree."""
        source = self._check_source(source)
        t0, t1 = check_interval(source, t0, t1)
        try:
            action = DiscreteAction(int(action))
        except (TypeError, ValueError):
            raise ValueError(f"source {source!r}: action must be 0..3 (STOP, FORWARD, LEFT, RIGHT), got {action!r}") from None
        noise_multiplier = check_positive(source, "noise_multiplier", noise_multiplier)
        z, cov = action_increment(action, noise_multiplier)
        return self._add_relative(Relative(t0, t1, z, cov, source, Kind.ACTION, self._next_seq()))

    def add_imu(self, t: float, gyro_z: float, accel_xy=None) -> bool:
        """One IMU sample: yaw rate `gyro_z` (rad/s, bias included) and, optionally, the
        accelerometer's `accel_xy` (m/s^2, body frame, bias included), each standing for the mean
        since the previous sample. The first acceleration adds velocity and accelerometer bias to
        the state (`fusion.inertial`); without any the estimator is the gyro-only one."""
        self._require_ready()
        if type(t) is not float or type(gyro_z) is not float:
            t = check_stamp(IMU_SOURCE, "t", t)
            gyro_z = float(check_vector(IMU_SOURCE, "gyro_z", gyro_z, 0))
        elif not (t - t == 0.0 and gyro_z - gyro_z == 0.0):  # fast finite check for floats
            check_stamp(IMU_SOURCE, "t", t)
            check_vector(IMU_SOURCE, "gyro_z", gyro_z, 0)
        if accel_xy is not None:
            if type(accel_xy) is tuple and len(accel_xy) == 2 and type(accel_xy[0]) is float \
                    and type(accel_xy[1]) is float and accel_xy[0] - accel_xy[0] == 0.0 \
                    and accel_xy[1] - accel_xy[1] == 0.0:
                pass  # fast check for a tuple of two finite floats
            else:
                accel_xy = tuple(check_vector(IMU_SOURCE, "accel_xy", accel_xy, 2).tolist())
        if t > self._newest:
            self._newest = t  # the newest stamp is never too old: skip the check
        elif self._too_old(t):
            return self._late(IMU_SOURCE, t)
        last = self._last_stamp.get(IMU_SOURCE)
        if last is None or t > last:
            self._last_stamp[IMU_SOURCE] = t
        gyro = self._gyro
        if not gyro.t or t > gyro.t[-1]:
            gyro.t.append(t)
            gyro.w.append(gyro_z)
            start = gyro.t[-2] if len(gyro.t) > 1 else t
        else:
            start = gyro.add(t, gyro_z)
        if accel_xy is not None:
            last = self._last_stamp.get(ACCEL_SOURCE)
            if last is None or t > last:
                self._last_stamp[ACCEL_SOURCE] = t
            acc = self._accel
            if acc.t and t > acc.t[-1]:  # the usual case, a newer sample: append (AccelBuffer.add's result)
                acc.t.append(t)
                acc.w.append(gyro_z)
                acc.a.append(accel_xy)
                acc.revision += 1
                start = min(start, acc.t[-2])
            else:
                start = min(start, acc.add(t, accel_xy, gyro_z))
            if not self._inertial and self._enable_inertial():
                return True  # the whole window was replayed
        if start < self._nodes[-1] - self.config.node_tolerance:
            # The sample changes the yaw increment of intervals already applied: replay them.
            i = max(1, bisect_right(self._nodes, start))
            self._replay_from(i)
        return True

    def add_imu_samples(self, t, gyro_z, accel_xy=None) -> int:
        """Several IMU samples at once: stamps `t` (N,) s, strictly increasing; yaw rates `gyro_z`
        (N,) rad/s; optionally accelerations `accel_xy` (N, 2) m/s^2 (body frame). The same as N
        calls of `add_imu`, in less time when the samples are newer than everything the estimator
        holds (an IMU driver's FIFO, read once per step). Returns how many were taken (late
        ones are refused as `add_imu` refuses them). Bad input raises before anything is added."""
        self._require_ready()
        src = IMU_SOURCE
        ts = check_samples(src, "t", t, 1)
        if ts.size and not np.all(np.diff(ts) > 0):
            raise ValueError(f"source {src!r}: t must be strictly increasing")
        ws = check_samples(src, "gyro_z", gyro_z, 1)
        if ws.shape != ts.shape:
            raise ValueError(f"source {src!r}: gyro_z must have shape {ts.shape} to match t, got {ws.shape}")
        acc = None
        if accel_xy is not None:
            acc = check_samples(src, "accel_xy", accel_xy, 2)
            if acc.shape != (ts.size, 2):
                raise ValueError(f"source {src!r}: accel_xy must have shape ({ts.size}, 2) to match t, "
                                 f"got {acc.shape}")
        n = int(ts.size)
        tl, wl = ts.tolist(), ws.tolist()
        al = None if acc is None else [tuple(r) for r in acc.tolist()]
        taken = k = 0
        # The first acceleration ever switches the inertial states on (with a replay), and a
        # sample not newer than everything may be late or land inside the history: add_imu.
        while k < n and (tl[k] <= self._newest or (al is not None and (not self._inertial or not self._accel.t))):
            taken += bool(self.add_imu(tl[k], wl[k], None if al is None else al[k]))
            k += 1
        first = k
        if first < n:
            gyro, tail = self._gyro, tl[first:]
            start = gyro.t[-1] if gyro.t else tail[0]
            gyro.t.extend(tail)
            gyro.w.extend(wl[first:])
            if al is not None:
                a = self._accel
                start = min(start, a.t[-1])
                a.t.extend(tail)
                a.w.extend(wl[first:])
                a.a.extend(al[first:])
                a.revision += n - first
                self._last_stamp[ACCEL_SOURCE] = tail[-1]
            self._last_stamp[src] = tail[-1]
            self._newest = tail[-1]
            if start < self._nodes[-1] - self.config.node_tolerance:
                self._replay_from(max(1, bisect_right(self._nodes, start)))
        return taken + n - first

    def add_position(self, t: float, xy, cov, source: str = "position") -> bool:
        """Absolute position fix (x, y) in the world frame with its 2x2 covariance."""
        source = self._check_source(source)
        t = check_stamp(source, "t", t)
        z = check_vector(source, "xy", xy, 2)
        cov = check_covariance(source, "cov", cov, 2)
        return self._add_absolute(Absolute(t, z, cov, source, Kind.POSITION, self._next_seq()))

    def add_heading(self, t: float, yaw: float, var: float, source: str = "heading") -> bool:
        """Absolute heading (rad, world frame) with variance `var` (rad^2)."""
        source = self._check_source(source)
        t = check_stamp(source, "t", t)
        z = check_vector(source, "yaw", yaw, 0).reshape(1)
        z[0] = se2.wrap_angle(z[0])
        var = check_positive(source, "var", var)
        return self._add_absolute(Absolute(t, z, np.array([[var]]), source, Kind.HEADING, self._next_seq()))

    def add_range(self, t: float, anchor_xy, distance: float, sigma: float, source: str = "range") -> bool:
        """Range (m) from the body origin to a known anchor at `anchor_xy` (world frame), with
        standard deviation `sigma` (m)."""
        source = self._check_source(source)
        t = check_stamp(source, "t", t)
        anchor = check_vector(source, "anchor_xy", anchor_xy, 2)
        d = check_positive(source, "distance", distance, allow_zero=True)
        sigma = check_positive(source, "sigma", sigma)
        ev = Absolute(t, np.array([d]), np.array([[sigma * sigma]]), source, Kind.RANGE, self._next_seq(),
                      anchor=anchor)
        return self._add_absolute(ev)

    # -- queries --------------------------------------------------------------------------------
    def state(self, t: float | None = None) -> State:
        """Estimate at the newest node, or at the latest node at or before `t` (`.t` says which)."""
        self._require_ready()
        self._flush()
        if t is None:
            stamp = self._nodes[-1]
        else:
            t = check_stamp("state", "t", t)
            i = bisect_right(self._nodes, t + self.config.node_tolerance) - 1
            if i < 0:
                raise ValueError(f"state: t={t} is before the oldest pose kept ({self._nodes[0]})")
            stamp = self._nodes[i]
        if self._graph is not None:
            pose, cov, b, bv = self._graph.estimate(stamp)
            if self._inertial:
                return State(stamp, pose, cov, b, bv, *self._graph.inertial_estimate(stamp))
        else:
            snap = self._snap[stamp] if stamp != self._nodes[-1] else self._ekf.snapshot()
            x, P, _ = snap
            pose, cov, b, bv = x[0:3].copy(), P[0:3, 0:3].copy(), float(x[3]), float(P[3, 3])
            if self._inertial:
                return State(stamp, pose, cov, b, bv, x[VEL].copy(), P[VEL, VEL].copy(), x[ACCEL_BIAS].copy(),
                             P[ACCEL_BIAS, ACCEL_BIAS].copy(), x[ACCEL_SCALE].copy(), P[ACCEL_SCALE, ACCEL_SCALE].copy())
        return State(stamp, pose, cov, b, bv)

    def goal(self) -> GoalEstimate:
        """The point-goal in the current body frame, with covariance from the pose's."""
        if self._goal_w is None:
            raise ValueError("goal: no goal was given; pass goal=(x, y) to reset()")
        s = self.state()
        b = se2.inverse_transform_point(s.pose, self._goal_w)
        c, sn = np.cos(s.pose[2]), np.sin(s.pose[2])
        # d b / d (x, y, yaw) for b = R(-yaw) (g - p).
        J = np.array([[-c, -sn, b[1]], [sn, -c, -b[0]]])
        cov = J @ s.cov @ J.T
        dist = float(np.hypot(b[0], b[1]))
        if dist > 1e-9:
            jd = b / dist
            jb = np.array([-b[1], b[0]]) / (dist * dist)
            dvar, bvar = float(jd @ cov @ jd), float(jb @ cov @ jb)
        else:
            dvar, bvar = float(np.trace(cov)), float("inf")
        return GoalEstimate(b, cov, dist, float(np.arctan2(b[1], b[0])), dvar, bvar)

    def health(self) -> dict[str, SourceHealth]:
        """Per source: accepted, rejected (of which late), last NIS, last stamp."""
        self._flush()
        counts: dict[str, SourceCounts] = defaultdict(SourceCounts)
        for src, archived in self._archived.items():
            counts[src] = archived.copy()
        for evs in self._at_node.values():
            for ev in evs:
                counts[ev.source].count(ev.accepted)
        for inn in self._gyro_result.values():
            counts[IMU_SOURCE].count(inn.accepted)
        for inn in self._accel_result.values():
            counts[ACCEL_SOURCE].count(inn.accepted)
        names = set(counts) | set(self._last_stamp)
        return {s: SourceHealth(counts[s].accepted, counts[s].rejected, counts[s].late, self._last_nis.get(s),
                                self._last_stamp.get(s)) for s in sorted(names)}

    @property
    def last_innovation(self) -> Innovation | None:
        """Innovation y, its covariance S, NIS and decision of the last update applied."""
        self._flush()
        return self._ekf.last

    @property
    def recoveries(self) -> list[Recovery]:
        """The gate recoveries since the reset, oldest first (`EstimatorConfig.gate_recovery`)."""
        return list(self._recoveries)

    @property
    def nodes(self) -> list[float]:
        """Stamps of the poses kept in the history window."""
        return list(self._nodes)

    # -- internals: bookkeeping -------------------------------------------------------------------
    def _require_ready(self) -> None:
        if not self._ready:
            raise RuntimeError("Estimator: call reset() first")

    def _check_source(self, source) -> str:
        self._require_ready()
        if not isinstance(source, str) or not source:
            raise TypeError(f"source must be a non-empty string, got {source!r}")
        if source in (IMU_SOURCE, ACCEL_SOURCE):
            raise ValueError(f"source {source!r} is reserved for add_imu")
        return source

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _horizon(self) -> float:
        return max(self._newest - self.config.history_window, self._t0)

    def _too_old(self, t: float) -> bool:
        """Whether a measurement stamped t falls outside what can still be replayed: older than the
        history window, or (fixed-lag smoother) needing a pose the smoother has marginalised."""
        tol = self.config.node_tolerance
        if t < self._horizon() - tol:
            return True
        if self.config.backend == Backend.FIXED_LAG:
            # A replay re-adds the interval that ends at or after t, so it touches the node before t.
            nodes = self._nodes
            prev = nodes[max(0, bisect_left(nodes, t - tol) - 1)]
            return prev < nodes[-1] - self.config.smoother_lag + tol
        return False

    def _late(self, source: str, stamp: float) -> bool:
        if self.config.late_policy == LatePolicy.RAISE:
            raise ValueError(f"source {source!r}: stamp {stamp} is older than the history window "
                             f"(oldest accepted {self._horizon()}, window {self.config.history_window} s)")
        self._archived[source].count_late()
        return False

    def _node_key(self, t: float) -> tuple[float, bool]:
        """The node stamp for t (an existing node within tolerance, else t) and whether it is new."""
        tol = self.config.node_tolerance
        nodes = self._nodes
        if t > nodes[-1] + tol:
            return t, True
        i = bisect_left(nodes, t - tol)
        if i < len(nodes) and abs(nodes[i] - t) <= tol:
            return nodes[i], False
        return t, True

    def _insert_node(self, t: float) -> None:
        if t > self._nodes[-1]:
            self._nodes.append(t)
        else:
            insort(self._nodes, t)

    @staticmethod
    def _order(ev) -> tuple:
        # Canonical order of the measurements applied at one node, independent of arrival order.
        t0 = ev.t0 if isinstance(ev, Relative) else ev.t
        return (int(ev.kind), ev.source, t0, tuple(ev.z.tolist()), ev.seq)

    # -- internals: adding ------------------------------------------------------------------------
    def _add_relative(self, ev: Relative) -> bool:
        if self._too_old(ev.t0):
            return self._late(ev.source, ev.t0)
        ev.t0, new0 = self._node_key(ev.t0)
        ev.t1, new1 = self._node_key(ev.t1)
        if ev.t1 <= ev.t0:
            raise ValueError(f"source {ev.source!r}: t1 must be after t0 by more than the node tolerance")
        self._newest = max(self._newest, ev.t1)
        self._last_stamp[ev.source] = max(ev.t1, self._last_stamp.get(ev.source, ev.t1))
        last = self._nodes[-1]
        if new0:
            self._insert_node(ev.t0)
        if new1:
            self._insert_node(ev.t1)
        k = bisect_right(self._rel_t1, ev.t1)
        self._rel_t1.insert(k, ev.t1)
        self._rel.insert(k, ev)
        self._at_node[ev.t1].append(ev)
        if self._batch_depth:
            # Every branch below comes down to processing the nodes after t0 (t0's too when new).
            self._defer(self._nodes[self._nodes.index(ev.t0) + (0 if new0 else 1)])
            return True
        if ev.t0 == last and new1 and ev.t1 == self._nodes[-1]:
            self._process_new_last()  # the common case: the next step of odometry
        elif (ev.t1 == last and not new0 and self._ekf.clone_index(ev.t0) is not None
              and self._is_last_in_order(ev) and self._prior_cover.get(last) is not None):
            self._apply_late_at_last(ev)  # another source for the newest interval
        else:
            self._replay_from(self._nodes.index(ev.t0) + (0 if new0 else 1))
        self._maybe_prune()
        return bool(ev.accepted)

    def _add_absolute(self, ev: Absolute) -> bool:
        if self._too_old(ev.t):
            return self._late(ev.source, ev.t)
        if self._batch_depth and self.config.gate_recovery is not None and ev.kind in RECOVERY_KINDS:
            # A gate recovery acts on each refusal as it happens: process this fix now.
            self._flush()
            depth, self._batch_depth = self._batch_depth, 0
            try:
                return self._add_absolute(ev)
            finally:
                self._batch_depth = depth
        ev.t, new = self._node_key(ev.t)
        self._newest = max(self._newest, ev.t)
        self._last_stamp[ev.source] = max(ev.t, self._last_stamp.get(ev.source, ev.t))
        last = self._nodes[-1]
        if new:
            self._insert_node(ev.t)
        self._at_node[ev.t].append(ev)
        if self._batch_depth:
            self._defer(ev.t)
            return True
        if new and ev.t == self._nodes[-1]:
            self._process_new_last()
        elif (ev.t == last and not new and self._is_last_in_order(ev)
              and not (ev.kind == Kind.VELOCITY and last in self._accel_result)):
            self._apply_late_at_last(ev)  # (a zero-velocity update goes before the accelerations: replay)
        else:
            self._replay_from(self._nodes.index(ev.t))
        if not ev.accepted and self.config.gate_recovery is not None and ev.kind in RECOVERY_KINDS:
            self._maybe_recover(ev.source)
        self._maybe_prune()
        return bool(ev.accepted)

    def _maybe_recover(self, source: str) -> None:
        """Gate recovery (see `EstimatorConfig`): when k of the last n fixes of `source` after its
        previous recovery are refused, widen the pose at the oldest refused one's node and replay
        from it."""
        k, n = self.config.gate_recovery
        after = self._recovered_at.get(source, -np.inf)
        fixes: list[Absolute] = []
        for t in reversed(self._nodes):
            if t <= after or len(fixes) >= n:
                break
            fixes.extend(e for e in reversed(self._at_node.get(t, ())) if e.source == source)
        fixes = fixes[:n]
        refused = [e for e in fixes if not e.accepted and e.residual2 is not None]
        if len(fixes) < n or len(refused) < k:
            return
        i = self._nodes.index(refused[-1].stamp)
        if i == 0:
            i = 1  # the oldest node (reset or pruned base) is never re-applied: widen the next one
            if len(self._nodes) < 2:
                return
        t = self._nodes[i]
        var = float(np.mean([e.residual2 for e in refused]))
        var_xy, var_yaw = (0.0, var) if refused[0].kind == Kind.HEADING else (var, 0.0)
        old_xy, old_yaw = self._widen.get(t, (0.0, 0.0))
        self._widen[t] = (old_xy + var_xy, old_yaw + var_yaw)
        self._recovered_at[source] = t
        self._recoveries.append(Recovery(t, source, len(refused), n, float(np.sqrt(var_xy)), float(np.sqrt(var_yaw))))
        self._replay_from(i)

    def _is_last_in_order(self, ev) -> bool:
        evs = self._at_node[ev.stamp]
        key = self._order(ev)
        return all(self._order(o) <= key for o in evs if o is not ev)

    # -- internals: processing --------------------------------------------------------------------
    def _threshold(self, source: str, dof: int) -> float | None:
        q = self.config.gate_for(source)
        return None if q is None else _gate_threshold(q, dof)

    def _apply(self, ev) -> None:
        ekf = self._ekf
        if isinstance(ev, Relative):
            inn = ekf.update_relative(ev.t0, ev.z, ev.cov, self._threshold(ev.source, 3))
        elif ev.kind == Kind.POSITION:
            inn = ekf.update_position(ev.z, ev.cov, self._threshold(ev.source, 2))
        elif ev.kind == Kind.HEADING:
            inn = ekf.update_heading(float(ev.z[0]), float(ev.cov[0, 0]), self._threshold(ev.source, 1))
        elif ev.kind == Kind.VELOCITY:
            inn = ekf.update_velocity(ev.z, ev.cov, self._threshold(ev.source, 2))
        else:
            inn = ekf.update_range(ev.anchor, float(ev.z[0]), float(ev.cov[0, 0]), self._threshold(ev.source, 1))
        ev.accepted = inn is not None and inn.accepted
        ev.nis = None if inn is None else inn.nis
        if isinstance(ev, Absolute):
            ev.residual2 = None if inn is None else float(inn.y @ inn.y) / len(inn.y)
        if inn is not None:
            self._last_nis[ev.source] = inn.nis

    def _motion(self, t_prev: float, t: float, refused: tuple = ()
                ) -> tuple[set[float], Relative | None, np.ndarray | None]:
        """The clones still needed after t_prev, the increment the motion prior follows over
        (t_prev, t], and the prior's mean.

        The increment is the first (in canonical order) odometry, wheel or action measurement
        whose interval covers (t_prev, t], other than those in `refused`; the mean is its motion at
        constant twist, exp(f log(z)) with f the covered fraction, or None (no motion) when
        nothing covers the interval. An interval measured by one source then ends exactly where
        that source says, instead of being pulled towards zero.
        """
        keep = set()
        cover = None
        for r in self._rel[bisect_right(self._rel_t1, t_prev):]:
            if r.t0 < t_prev:
                keep.add(r.t0)
            if (r.t0 <= t_prev and r.kind in MOTION_KINDS and not any(r is x for x in refused)
                    and (cover is None or self._order(r) < self._order(cover))):
                cover = r
        if cover is None:
            return keep, None, None
        if cover.t0 == t_prev and cover.t1 == t:
            return keep, cover, cover.z
        return keep, cover, se2.exp((t - t_prev) / (cover.t1 - cover.t0) * se2.log(cover.z))

    def _process_node(self, i: int) -> NodeGroup | None:
        """Apply node i (interval from node i-1), given the state after node i-1; returns what
        the node contributes to the factor graph (None without one).

        When the gate refuses the increment that the motion prior followed (one that ends here;
        one that spans later nodes is decided there), the node is predicted again without it, so
        that a refused measurement never moves the estimate."""
        c = self.config
        t_prev, t = self._nodes[i - 1], self._nodes[i]
        seg_prev, seg = c.bias_segment(t_prev, self._t0), c.bias_segment(t, self._t0)
        bias_var = c.gyro_bias_walk ** 2 * c.gyro_bias_segment * (seg - seg_prev)
        gyro = self._gyro.integrate(t_prev, t, c.node_tolerance)
        inertial = self._inertial
        if inertial:
            aseg_prev, aseg = c.accel_segment(t_prev, self._t0), c.accel_segment(t, self._t0)
            q_vel, accel_bias_var = c.velocity_sigma ** 2, c.accel_bias_walk ** 2 * c.gyro_bias_segment * (aseg - aseg_prev)
            accel = self._accel.preintegrated(t_prev, t, c.accel_noise_density, c.node_tolerance)
        else:
            q_vel = accel_bias_var = 0.0
        evs = self._at_node.get(t, ())
        if len(evs) > 1:
            evs.sort(key=self._order)
        refused: tuple = ()
        while True:
            keep, cover, motion = self._motion(t_prev, t, refused)
            self._ekf.begin_interval(t_prev, t, keep, motion, c.motion_sigma_xy ** 2, c.motion_sigma_yaw ** 2,
                                     bias_var, q_vel, accel_bias_var)
            widen = self._widen.get(t)
            if widen is not None:
                self._ekf.widen_pose(*widen)
            self._gyro_result.pop(t, None)
            if gyro is not None:
                z, dt = gyro
                interval = GyroInterval(z, dt, c.gyro_noise_density ** 2 * dt)
                inn = self._ekf.update_gyro(t_prev, z, dt, interval.var, self._threshold(IMU_SOURCE, 1))
                self._gyro_result[t] = inn
                self._gyro_interval[t] = interval
                self._last_nis[IMU_SOURCE] = inn.nis
            if inertial:
                # Zero-velocity updates first: the accelerations, which a knock on the chassis can
                # spoil, are then gated against what robot code knows (the base stood), not only
                # against the weak random walk.
                for ev in evs:
                    if ev.kind == Kind.VELOCITY:
                        self._apply(ev)
                self._accel_update(t_prev, t, accel, cover)
                for ev in evs:
                    if ev.kind != Kind.VELOCITY:
                        self._apply(ev)
            else:
                for ev in evs:
                    self._apply(ev)
            if cover is None or cover.t1 != t or cover.accepted:
                break
            refused += (cover,)
            self._ekf.restore(self._snap[t_prev])
        self._prior_cover[t] = cover
        self._snap[t] = self._ekf.snapshot()
        if self._graph is None:
            return None
        group = self._group(t, t_prev, motion, evs, seg, seg_prev)
        return self._inertial_group(group, aseg, aseg_prev) if inertial else group

    def _process_new_last(self) -> None:
        group = self._process_node(len(self._nodes) - 1)
        if group is not None:
            self._graph.replace_from(group.t, [group])

    def _apply_late_at_last(self, ev) -> None:
        self._apply(ev)
        t = self._nodes[-1]
        self._snap[t] = self._ekf.snapshot()
        if self._graph is not None and ev.accepted:
            self._graph.add_events(t, [ev])

    def _defer(self, stamp: float) -> None:
        """Inside batch(): remember that the nodes from `stamp` on are to be processed."""
        self._pending = stamp if self._pending is None else min(self._pending, stamp)

    def _flush(self) -> None:
        """Process what batch() queued: replay from its oldest node, then prune as usual."""
        if self._pending is None:
            return
        stamp, self._pending = self._pending, None
        self._replay_now(bisect_left(self._nodes, stamp))
        self._maybe_prune()

    def _replay_from(self, i: int) -> None:
        """Restore the state after node i-1 and apply nodes i.. again (node 0: the reset prior);
        inside batch(), only remember to."""
        if self._batch_depth:
            self._defer(self._nodes[i])
        else:
            self._replay_now(i)

    def _replay_now(self, i: int) -> None:
        groups = []
        if i == 0 and self._nodes[0] != self._t0:
            i = 1  # the oldest node kept is a pruned history's base: it is never re-applied
        if i == 0:
            self._ekf.restore(self._prior)
            t = self._nodes[0]
            evs = self._at_node.get(t, [])
            evs.sort(key=self._order)
            for ev in evs:
                self._apply(ev)
            self._snap[t] = self._ekf.snapshot()
            if self._graph is not None:
                group = self._group(t, None, None, evs, self.config.bias_segment(t, self._t0), None)
                if self._inertial:
                    group = self._inertial_group(group, self.config.accel_segment(t, self._t0), None)
                groups.append(group)
            i = 1
        else:
            self._ekf.restore(self._snap[self._nodes[i - 1]])
        for j in range(i, len(self._nodes)):
            group = self._process_node(j)
            if group is not None:
                groups.append(group)
        if self._graph is not None and groups:
            self._graph.replace_from(groups[0].t, groups)

    def _group(self, t: float, t_prev: float | None, motion: np.ndarray | None, evs, segment: int,
               prev_segment: int | None) -> NodeGroup:
        """What node t contributes to a factor graph: its interval, the filter's estimate after it
        (initial values) and the accepted measurements."""
        gyro = None
        if t_prev is not None:
            inn = self._gyro_result.get(t)
            if inn is not None and inn.accepted:
                gyro = self._gyro_interval[t]
        x = self._ekf.kf.x
        return NodeGroup(t=t, t_prev=t_prev, pose=x[0:3].copy(), bias=float(x[3]),
                         motion=np.zeros(3) if motion is None else np.asarray(motion, dtype=float),
                         segment=segment, prev_segment=prev_segment,
                         gyro=gyro, events=[e for e in evs if e.accepted])

    def _maybe_prune(self) -> None:
        """Forget nodes and measurements older than the window, keeping the newest such node."""
        self._prunable += 1
        if self._prunable < 64 or self._pending is not None:
            return  # (inside batch(), once the queued nodes are processed)
        self._prunable = 0
        horizon = self._horizon()
        k = bisect_right(self._nodes, horizon) - 1
        if k <= 0:
            return
        base = self._nodes[k]
        # The base node's decisions are archived too: it is still reported but never replayed.
        for t in self._nodes[:k + 1]:
            if t != base:
                self._snap.pop(t, None)
                self._gyro_interval.pop(t, None)
                self._prior_cover.pop(t, None)
            inn = self._gyro_result.pop(t, None)
            if inn is not None:
                self._archived[IMU_SOURCE].count(inn.accepted)
            inn = self._accel_result.pop(t, None)
            if inn is not None:
                self._archived[ACCEL_SOURCE].count(inn.accepted)
            if t != base:
                self._accel_interval.pop(t, None)
            for ev in self._at_node.pop(t, []):
                self._archived[ev.source].count(ev.accepted)
        self._at_node[base] = []
        for t in [t for t in self._widen if t <= base]:
            del self._widen[t]
        del self._nodes[:k]
        j = bisect_right(self._rel_t1, base)
        del self._rel[:j]
        del self._rel_t1[:j]
        self._gyro.prune(base)
        self._accel.prune(base)
        if self._graph is not None:
            self._graph.forget_before(base)

"""The accelerometer's part of `fusion.Estimator`: zero-velocity updates, turning the velocity
and accelerometer-bias states on, and the per-interval update of the preintegrated accelerations
(`fusion.inertial` has the model and its equations). A mixin, so that estimator.py stays the
facade and its bookkeeping; it uses the estimator's history, EKF engine and graph backend."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .ekf import ACCEL_BIAS, ACCEL_SCALE, VEL, EkfEngine
from .measurements import Absolute, Kind, NodeGroup, Relative
from .validation import check_stamp

__all__ = ["ACCEL_SOURCE", "InertialMixin"]

ACCEL_SOURCE = "accel"  # health() name of the preintegrated accelerations


def _calibrates_scale(cover) -> bool:
    """Whether an interval whose motion prior follows `cover` calibrates the accelerometer's
    scale-factor error: only odometry does (see `InertialMixin._accel_update`)."""
    return cover is not None and cover.kind == Kind.ODOMETRY


class InertialMixin:
    """Zero-velocity updates and the accelerometer for `fusion.Estimator`."""

    def add_stationary(self, t0: float, t1: float | None = None, source: str = "stationary") -> bool:
        """A zero-velocity update: the base stands still over [t0, t1] (t1 None or equal to t0: at
        the instant t0), as robot code knows when it commands the base to stand (a discrete-action
        robot between actions). The velocity is zero at t0 and t1 (`zero_velocity_sigma`) and the
        pose does not change between them (`stationary_sigma`). Returns True if all were fused."""
        source = self._check_source(source)
        t0 = check_stamp(source, "t0", t0)
        t1 = t0 if t1 is None else check_stamp(source, "t1", t1)
        if t1 < t0:
            raise ValueError(f"source {source!r}: t1 must not be before t0, got t0={t0} and t1={t1}")
        if self._too_old(t0):
            return self._late(source, t0)
        self._enable_inertial()
        c = self.config
        zv = np.diag([c.zero_velocity_sigma ** 2] * 2)
        ok = self._add_absolute(Absolute(t0, np.zeros(2), zv, source, Kind.VELOCITY, self._next_seq()))
        if t1 - t0 > c.node_tolerance:
            ok &= self._add_absolute(Absolute(t1, np.zeros(2), zv.copy(), source, Kind.VELOCITY, self._next_seq()))
            cov = np.diag([c.stationary_sigma ** 2] * 3)
            ok &= self._add_relative(Relative(t0, t1, np.zeros(3), cov, source, Kind.STATIONARY, self._next_seq()))
        return bool(ok)

    def _enable_inertial(self) -> bool:
        """Add velocity and accelerometer bias to the state, once: the snapshot the history starts
        from gains their priors and the whole window is replayed (so a late first acceleration
        counts as if it had come first). Returns whether this call did it."""
        if self._inertial:
            return False
        self._inertial = True
        c = self.config
        vv, bv, sv = c.velocity_prior_sigma ** 2, c.accel_bias_sigma ** 2, c.accel_scale_sigma ** 2
        sm = c.accel_scale_prior
        base = self._nodes[0]
        if base == self._t0:
            self._prior = EkfEngine.with_inertial(self._prior, vv, bv, sv, sm)
            start = self._prior
        else:  # a pruned history: it starts from the oldest node's estimate
            start = self._snap[base] = EkfEngine.with_inertial(self._snap[base], vv, bv, sv, sm)
        if self._graph is not None:
            x, P, _ = start
            self._graph.reset(base, x[0:3].copy(), P[0:3, 0:3].copy(), float(P[3, 3]), bias=float(x[3]),
                              inertial=(vv, bv, sv, sm))
        self._replay_from(0)
        return True

    def _accel_update(self, t_prev: float, t: float, accel, cover) -> None:
        """Fuse the interval's preintegrated accelerations (None: the samples do not cover it).
        `cover` is what the interval's motion prior follows: only odometry (not wheels, whose
        tyre radius, slip and spin against an obstacle are scale errors of their own, nor the
        action prior) calibrates the accelerometer's scale-factor error."""
        self._accel_result.pop(t, None)
        self._accel_interval.pop(t, None)
        if accel is None:
            return
        inn = self._ekf.update_accel(t_prev, accel, self._threshold(ACCEL_SOURCE, 4), _calibrates_scale(cover))
        self._accel_result[t] = inn
        self._accel_interval[t] = accel
        self._last_nis[ACCEL_SOURCE] = inn.nis

    def _inertial_group(self, group: NodeGroup, aseg: int, aseg_prev: int | None) -> NodeGroup:
        """`group` with the node's velocity, accelerometer bias and accepted accelerations."""
        x = self._ekf.kf.x
        inn = self._accel_result.get(group.t) if group.t_prev is not None else None
        accel = self._accel_interval[group.t] if inn is not None and inn.accepted else None
        fixed = None if _calibrates_scale(self._prior_cover.get(group.t)) else x[ACCEL_SCALE].copy()
        return replace(group, velocity=x[VEL].copy(), accel_bias=x[ACCEL_BIAS].copy(), accel_segment=aseg,
                       prev_accel_segment=aseg_prev, accel=accel, fixed_scale=fixed)

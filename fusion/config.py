"""Configuration of `fusion.Estimator`: the backend and every noise and gating parameter."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Mapping

import numpy as np

__all__ = ["Backend", "LatePolicy", "EstimatorConfig"]


class Backend(str, Enum):
    """Which engine fuses the measurements."""

    EKF = "ekf"  # filterpy ExtendedKalmanFilter with stochastic cloning
    ISAM2 = "isam2"  # gtsam.ISAM2 over the whole history
    FIXED_LAG = "fixed_lag"  # gtsam.IncrementalFixedLagSmoother


class LatePolicy(str, Enum):
    """What happens to a measurement whose stamp is older than the history window."""

    RAISE = "raise"  # ValueError naming the source and the stamp
    REJECT = "reject"  # not fused; counted in health() as rejected and late


# Smallest bias change per segment, as a fraction of the bias prior's variance, that a smoother
# can hold as a separate variable: below it the link's information exceeds the prior's by more
# than double precision can carry through an elimination.
_MIN_RELATIVE_BIAS_STEP = 1e-10


def _parse_enum(enum_type, value, name: str):
    if isinstance(value, enum_type):
        return value
    try:
        return enum_type(value)
    except ValueError:
        choices = ", ".join(repr(m.value) for m in enum_type)
        raise ValueError(f"EstimatorConfig: unknown {name} {value!r}; choose one of {choices}") from None


@dataclass
class EstimatorConfig:
    """Parameters of the estimator. Units: metres, radians, seconds.

    Between two consecutive nodes the pose follows a random walk (`motion_sigma_xy` m/sqrt(s),
    `motion_sigma_yaw` rad/sqrt(s)) around the motion that odometry covering the interval implies
    (constant twist over the odometry's interval; zero where none covers it). The defaults are
    deliberately uninformative, so that the pose between stamps comes from the measurements.

    The gyro bias is constant within each `gyro_bias_segment` seconds counted from the reset stamp
    and random-walks (`gyro_bias_walk` rad/s/sqrt(s)) from one segment to the next, so that stamps
    microseconds apart never make a bias link of near-infinite information; with
    `gyro_bias_walk=0` the bias is one constant.

    Accelerometer (`fusion.inertial`; used only once accelerations or zero-velocity updates
    arrive): the velocity random-walks (`velocity_sigma` m/s/sqrt(s)) between nodes, from a prior
    N(0, `velocity_prior_sigma`^2) at the reset; the accelerometer bias (prior
    `accel_bias_sigma`, m/s^2) is constant within the gyro's bias segments and random-walks
    (`accel_bias_walk`, m/s^2/sqrt(s)) between them; its per-axis scale-factor error (prior
    `accel_scale_sigma`, dimensionless, about the mean `accel_scale_prior`: a calibration of the
    base, e.g. the scale an earlier run learned, `State.accel_scale`) is one constant (on a base
    that pitches when it accelerates, gravity adds a few per cent of the forward acceleration). `accel_noise_density` is the white noise
    the preintegration assumes: on a wheeled base the vibration of the rolling wheels, far above
    a MEMS sensor's own noise (a Bosch BMI088: about 1.7e-3 m/s^2/sqrt(Hz)). A zero-velocity
    update pins the velocity to within `zero_velocity_sigma` (m/s) and, over a standing
    interval, the pose to within `stationary_sigma` (m and rad).

    Gate recovery (`gate_recovery=(k, n)`; None = off): a gate refuses what disagrees with the
    state, so once a wrong fix has been accepted (an NLOS range while the pose was uncertain) the
    state is wrong and the gate goes on refusing the good fixes that would correct it. When k of the
    last n fixes of one absolute source (position, heading or range) still in the history window
    are refused, the estimator takes its state, not the source, to be wrong: at the node of the
    oldest refused one it widens the covariance of the pose and of every pose clone by one common
    shift, of the mean squared innovation of the refused fixes (position and ranges: x and y,
    m^2; headings: yaw, rad^2), and applies the nodes from there again, so that the fixes are
    gated afresh; relative measurements are unaffected by a common shift. A source that stays
    wrong (a GPS with a constant offset) is then followed, as it would be by a filter that resets
    to it. The smoothers get the re-gated fixes as factors and weigh them against their whole
    history. Each recovery is listed in `Estimator.recoveries`; a source's next one needs n fixes
    after it.
    """

    backend: Backend | str = Backend.EKF
    history_window: float = 5.0  # s: late measurements up to this age are fused exactly
    late_policy: LatePolicy | str = LatePolicy.REJECT
    gate_quantile: float | None = 0.9999  # chi-square quantile of the Mahalanobis gate; None = off
    gate_quantiles: Mapping[str, float | None] = field(default_factory=dict)  # per-source override
    prior_sigma: tuple[float, float, float] = (1e-3, 1e-3, 1e-3)  # reset pose sigma when cov=None
    motion_sigma_xy: float = 2.0  # m/sqrt(s)
    motion_sigma_yaw: float = 2.0  # rad/sqrt(s)
    gyro_noise_density: float = 0.005  # rad/s/sqrt(Hz): white noise of the integrated rate
    gyro_bias_sigma: float = 0.02  # rad/s: initial gyro bias uncertainty
    gyro_bias_walk: float = 1e-4  # rad/s/sqrt(s): bias random walk; 0 = constant bias
    gyro_bias_segment: float = 1.0  # s: the bias is constant within a segment this long
    wheel_distance_slip: float = 0.05  # sigma of arc length per metre travelled
    wheel_yaw_slip: float = 0.05  # rad of heading error per metre travelled
    wheel_yaw_scale: float = 0.05  # sigma of heading change per radian turned
    wheel_lateral_sigma: float = 0.01  # m of side slip per metre travelled (plus floor)
    wheel_turn_slip: float = 0.0  # m of translation (along and across) per radian turned
    wheel_sigma_floor: float = 1e-3  # m or rad, so that a standing robot is not infinitely sure
    fixed_lag: float | None = None  # s; None = history window + 1 s
    smoother_iterations: int = 0  # extra relinearisation steps of the gtsam smoothers per query
    relinearize_threshold: float = 0.1  # tangent-space delta above which gtsam relinearises a variable
    relinearize_skip: int = 10  # gtsam checks for relinearisation every this many updates
    # gtsam's wildfire threshold: a query back-substitutes into a variable only when the change
    # above it exceeds this (tangent units, m or rad). The newest pose is always exact; older ones
    # may lag by up to this much. gtsam's 0.001 makes each query redo most of the history once
    # the gyro bias couples it (about 0.25 ms at 300 s of 1 s steps).
    wildfire_threshold: float = 0.01
    node_tolerance: float = 1e-6  # s: stamps closer than this are the same node
    accel_noise_density: float = 0.03  # m/s^2/sqrt(Hz): vibration + sensor white noise
    accel_bias_sigma: float = 0.1  # m/s^2: initial accelerometer bias uncertainty
    accel_bias_walk: float = 1e-3  # m/s^2/sqrt(s); 0 = constant bias
    accel_scale_sigma: float = 0.05  # scale-factor error per axis, prior std (0.05 = 5 %)
    accel_scale_prior: tuple[float, float] = (0.0, 0.0)  # its prior mean per body axis (x, y): a calibration
    velocity_sigma: float = 2.0  # m/s/sqrt(s): velocity random walk between nodes
    velocity_prior_sigma: float = 0.5  # m/s: velocity uncertainty at the reset
    zero_velocity_sigma: float = 1e-3  # m/s: a zero-velocity update's velocity
    stationary_sigma: float = 1e-3  # m, rad: pose change over a standing interval
    gate_recovery: tuple[int, int] | None = (6, 10)  # (k, n): k of the last n fixes refused -> widen and re-gate

    def __post_init__(self) -> None:
        self.backend = _parse_enum(Backend, self.backend, "backend")
        self.late_policy = _parse_enum(LatePolicy, self.late_policy, "late_policy")
        positive = ["relinearize_threshold", "history_window", "motion_sigma_xy", "motion_sigma_yaw", "gyro_noise_density",
                    "gyro_bias_sigma", "gyro_bias_segment", "node_tolerance", "wheel_sigma_floor",
                    "accel_noise_density", "accel_bias_sigma", "accel_scale_sigma", "velocity_sigma", "velocity_prior_sigma",
                    "zero_velocity_sigma", "stationary_sigma"]
        non_negative = ["gyro_bias_walk", "wheel_distance_slip", "wheel_yaw_slip", "wheel_yaw_scale",
                        "wheel_lateral_sigma", "wheel_turn_slip", "wildfire_threshold", "accel_bias_walk"]
        for name in positive + non_negative:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ValueError(f"EstimatorConfig: {name} must be a finite number, got {v!r}")
            if v < 0 or (v == 0 and name in positive):
                raise ValueError(f"EstimatorConfig: {name} must be {'> 0' if name in positive else '>= 0'}, got {v!r}")
        sp = self.accel_scale_prior
        if (not isinstance(sp, (tuple, list)) or len(sp) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and abs(v) < 0.5
                           for v in sp)):
            raise ValueError("EstimatorConfig: accel_scale_prior must be two finite scale-factor errors in (-0.5, 0.5) "
                             f"(x, y; 0.05 = 5 %), got {sp!r}")
        self.accel_scale_prior = (float(sp[0]), float(sp[1]))
        if len(self.prior_sigma) != 3 or not all(np.isfinite(s) and s > 0 for s in self.prior_sigma):
            raise ValueError(f"EstimatorConfig: prior_sigma must be three positive numbers, got {self.prior_sigma!r}")
        for name, q in [("gate_quantile", self.gate_quantile), *self.gate_quantiles.items()]:
            if q is not None and not (0.0 < q < 1.0):
                raise ValueError(f"EstimatorConfig: gate quantile for {name!r} must be in (0, 1) or None, got {q!r}")
        if self.gate_recovery is not None:
            rec = tuple(self.gate_recovery) if isinstance(self.gate_recovery, (tuple, list)) else ()
            if (len(rec) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in rec)
                    or not 1 <= rec[0] <= rec[1]):
                raise ValueError("EstimatorConfig: gate_recovery must be None or two ints (k, n) with "
                                 f"1 <= k <= n (k of the last n fixes refused), got {self.gate_recovery!r}")
            self.gate_recovery = rec
        if not isinstance(self.relinearize_skip, int) or self.relinearize_skip < 1:
            raise ValueError(f"EstimatorConfig: relinearize_skip must be an int >= 1, got {self.relinearize_skip!r}")
        if not isinstance(self.smoother_iterations, int) or self.smoother_iterations < 0:
            raise ValueError(f"EstimatorConfig: smoother_iterations must be an int >= 0, got {self.smoother_iterations!r}")
        if self.fixed_lag is not None and not (np.isfinite(self.fixed_lag) and self.fixed_lag >= self.history_window):
            raise ValueError("EstimatorConfig: fixed_lag must be >= history_window (late measurements must find "
                             f"their poses still in the smoother), got {self.fixed_lag!r}")
        step_var = self.gyro_bias_walk ** 2 * self.gyro_bias_segment
        if 0.0 < step_var < _MIN_RELATIVE_BIAS_STEP * self.gyro_bias_sigma ** 2:
            raise ValueError(f"EstimatorConfig: gyro_bias_walk={self.gyro_bias_walk!r} changes the bias by "
                             f"{np.sqrt(step_var):.3g} rad/s a segment, too little to tell from a constant bias of "
                             f"prior sigma {self.gyro_bias_sigma} (the link would be numerically singular); "
                             "use gyro_bias_walk=0 for a constant bias")
        step_var = self.accel_bias_walk ** 2 * self.gyro_bias_segment
        if 0.0 < step_var < _MIN_RELATIVE_BIAS_STEP * self.accel_bias_sigma ** 2:
            raise ValueError(f"EstimatorConfig: accel_bias_walk={self.accel_bias_walk!r} is too small to tell from a "
                             f"constant bias of prior sigma {self.accel_bias_sigma} (the link would be numerically "
                             "singular); use accel_bias_walk=0 for a constant bias")

    @property
    def smoother_lag(self) -> float:
        """Lag of the fixed-lag smoother in seconds."""
        return self.fixed_lag if self.fixed_lag is not None else self.history_window + 1.0

    def bias_segment(self, t: float, t_reset: float) -> int:
        """Index of the gyro-bias segment that stamp `t` lies in (0 for a constant bias)."""
        if self.gyro_bias_walk == 0.0:
            return 0
        return math.floor((t - t_reset) / self.gyro_bias_segment)

    def wheel_lateral_var(self, distance: float, dyaw: float) -> float:
        """Variance (m^2) of a wheel reading's side slip, which the wheels cannot see: proportional
        to the distance travelled and the angle turned, plus the floor."""
        return (self.wheel_lateral_sigma * abs(distance) + self.wheel_turn_slip * abs(dyaw) + self.wheel_sigma_floor) ** 2

    def wheel_covariance(self, distance: float, dyaw: float) -> np.ndarray:
        """Default 2x2 covariance over (arc length, heading change) of a wheel reading: slip
        proportional to the distance travelled and the angle turned, plus a floor."""
        sd = self.wheel_distance_slip * abs(distance) + self.wheel_turn_slip * abs(dyaw) + self.wheel_sigma_floor
        sy = self.wheel_yaw_slip * abs(distance) + self.wheel_yaw_scale * abs(dyaw) + self.wheel_sigma_floor
        return np.diag([sd * sd, sy * sy])

    def accel_segment(self, t: float, t_reset: float) -> int:
        """Index of the accelerometer-bias segment of stamp `t` (the gyro's segments; 0 for a
        constant bias)."""
        if self.accel_bias_walk == 0.0:
            return 0
        return math.floor((t - t_reset) / self.gyro_bias_segment)

    def gate_for(self, source: str) -> float | None:
        """Chi-square quantile of the gate for `source` (None: never gated)."""
        return self.gate_quantiles.get(source, self.gate_quantile)

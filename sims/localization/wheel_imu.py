"""Wheel odometry and the rate gyro fused by `fusion.Estimator` (the WHEEL_IMU mode), and the
estimator configuration that matches the simulator's sensor models. Frames as in
`sims.localization.base`."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from fusion import Estimator, EstimatorConfig
from sims.localization.base import Localizer, as_point, as_pose
from sims.world.config import SimConfig
from sims.world.types import Action, Observation, StepResult

__all__ = ["TYPICAL_FORWARD_STEPS", "estimator_config_for", "WheelImuLocalizer"]

TYPICAL_FORWARD_STEPS = 40  # forward steps of a typical val episode (about 10 m)


class AccelCalibration(NamedTuple):
    """The accelerometer's scale-factor error of this base as a prior: `scale` (x, y) per body
    axis and its 1-sigma spread `sigma` from one unit to the next (dimensionless; 0.05 = 5 %)."""

    scale: tuple[float, float]
    sigma: float


# The base's accelerometer scale, learned by the estimator itself on RGB-D episodes (where the
# refined VO calibrates it) and carried over as the prior of every later episode, as a robot keeps
# its IMU calibration: `python -m sims.experiments.accel_calibration --split train --episodes 40
# --seed 1 --workers 2` (results/accel_calibration/train.json). Both axes' values are mostly the
# base's pitch and roll under acceleration (gravity leaking in, g * 0.005 per m/s^2 in the
# simulator); `sigma` is the forward axis' spread from one unit to the next (the lateral fit's
# is smaller).
ACCEL_CALIBRATION = AccelCalibration(scale=(0.0475, 0.0470), sigma=0.0103)


def estimator_config_for(sim_config: SimConfig | None = None, backend: str = "ekf",
                         turn_slip: bool = False,
                         accel_calibration: AccelCalibration | None = ACCEL_CALIBRATION) -> EstimatorConfig:
    """An `EstimatorConfig` whose gyro and wheel noise match the simulator's sensor model
    (`sims.world.config.SimConfig`; default: its defaults). `turn_slip`: also give the wheels
    the translation a turn in place makes (`wheel_turn_slip`, from the actuation noise of a turn;
    off by default, so that the experiment table's rows keep their wheel model).
    `accel_calibration`: the accelerometer's scale-factor prior (default: this base's,
    `ACCEL_CALIBRATION`, fitted with the default IMU model, so a changed `SimConfig.imu` wants a
    new fit; None: the estimator's uncalibrated 0 +- 5 %). An IMU without noise reads the exact
    acceleration and gets none."""
    sim = sim_config if sim_config is not None else SimConfig()
    imu, wheel, act = sim.imu, sim.wheel, sim.actuation
    # The per-episode calibration error and the mean slip are systematic: over N steps they add
    # up N-fold, where the white per-step noise the filter assumes adds up sqrt(N)-fold. Inflating
    # them by sqrt(N) at a typical episode length keeps the filter from over-trusting the wheels
    # over an episode (README, "VO in the navigation loop", for the measured effect).
    # Heading is different: left and right turns cancel most of a heading scale error, and the
    # wheels' heading is what makes the gyro bias observable, so it keeps the plain per-step sum.
    inflate = math.sqrt(TYPICAL_FORWARD_STEPS)
    rel = math.hypot(wheel.slip_std, wheel.calibration_std * inflate) + wheel.slip_bias * inflate
    rel_yaw = math.hypot(wheel.slip_std, wheel.calibration_std)
    # Wheels report the arc they rolled and cannot see the actuators' side slip: its spread and
    # mean (per metre of a forward step) are the lateral uncertainty of a wheel increment.
    # A turn in place moves the base too (the actuators' translation noise of a turn), along and
    # across: its larger spread per radian of the turn.
    lateral = slip_per_rad = 0.0
    if act.enabled:
        f = act.forward
        side = math.hypot(f.translation_mean[1], math.sqrt(f.translation_var[1]))
        lateral = act.multiplier * side / sim.robot.forward_step
        tn = act.turn
        moved = max(math.hypot(m, math.sqrt(v)) for m, v in zip(tn.translation_mean, tn.translation_var))
        slip_per_rad = act.multiplier * moved / sim.robot.turn_step if turn_slip else 0.0
    # The accelerometer (used only by localizers built with accel=True): the wheels' vibration,
    # white per sample, dominates the white noise; the floor's tilt is a bias in the body frame
    # that turns with the heading (a turn of dyaw changes it by 2 g tilt sin(dyaw / 2)), which
    # the bias random walk must follow from one step to the next.
    rate = imu.rate_hz
    accel_density = math.hypot(imu.vibration_rms / math.sqrt(rate), imu.accel_noise_density)
    tilt = imu.gravity * imu.floor_tilt_std
    turn_change = 2.0 * tilt * math.sin(sim.robot.turn_step / 2.0)
    accel_walk = math.hypot(imu.accel_bias_walk, turn_change / math.sqrt(sim.robot.step_duration))
    scale = {}
    if accel_calibration is not None and imu.noise_enabled:
        scale = {"accel_scale_prior": tuple(accel_calibration.scale), "accel_scale_sigma": accel_calibration.sigma}
    return EstimatorConfig(backend=backend, **scale,
                           accel_noise_density=max(accel_density, 1e-6),
                           accel_bias_sigma=max(math.hypot(imu.accel_bias_init_std, math.sqrt(2.0) * tilt), 1e-6),
                           accel_bias_walk=accel_walk,
                           gyro_noise_density=max(imu.gyro_noise_density, 1e-6),
                           gyro_bias_sigma=max(imu.gyro_bias_init_std, 1e-6),
                           gyro_bias_walk=imu.gyro_bias_walk,
                           wheel_distance_slip=rel,
                           wheel_yaw_scale=rel_yaw,
                           wheel_yaw_slip=max(wheel.yaw_slip_per_metre, 1e-3),
                           wheel_lateral_sigma=lateral, wheel_turn_slip=slip_per_rad)


class WheelImuLocalizer(Localizer):
    """Wheel odometry and the rate gyro fused by `fusion.Estimator`.

    Each step feeds every finite IMU sample (`add_imu(t, gyro_z)`) and then the wheel reading
    (`add_wheel(t0, t1, distance, dyaw)`); pose and goal come from the estimator's `state()` and
    `goal()`. A missing or non-finite reading is skipped (counted in `skipped`) so that a failed
    sensor degrades the estimate instead of ending the episode.

    With `accel`, the accelerometer samples go in too (`add_imu(t, gyro_z, accel_xy)`) and the
    base is declared standing at every action boundary (`add_stationary(t1)`; over the whole step
    for STOP, and at the reset): a discrete-action robot is at rest between actions, and those
    zero-velocity updates are what bound the accelerometer's drift.

    The step's collision flag is a bump sensor: blocked wheels keep turning, so after a bump the
    body moved somewhere between nothing and what the wheels report. The wheel distance is then
    fused as that uniform range (mean d/2, variance d^2/12) on top of its usual noise.
    """

    name = "wheel_imu"

    def __init__(self, estimator_config: EstimatorConfig | None = None, accel: bool = False) -> None:
        self._config = estimator_config_for() if estimator_config is None else estimator_config
        self._est = Estimator(self._config)
        self.accel = bool(accel)
        self.skipped = 0

    def reset(self, goal_xy: ArrayLike, start_pose: ArrayLike = (0.0, 0.0, 0.0), t: float = 0.0) -> None:
        goal = as_point("goal_xy", goal_xy)
        self._est.reset(t=float(t), pose=tuple(as_pose("start_pose", start_pose)), cov=None,
                        goal=(float(goal[0]), float(goal[1])))
        if self.accel:
            self._est.add_stationary(float(t))  # episodes start at rest
        self.skipped = 0

    def update(self, step: StepResult, prev_obs: Observation) -> None:
        with self._est.batch():  # the step's readings processed once
            self._add_imu(step)
            self._add_wheel(step)
            self._add_stationary(step)

    def _add_stationary(self, step: StepResult) -> None:
        """With `accel`: the base stands at the end of every action (over all of a STOP)."""
        if not self.accel or not (math.isfinite(step.t0) and math.isfinite(step.t1) and step.t1 > step.t0):
            return
        if step.action == Action.STOP:
            self._est.add_stationary(float(step.t0), float(step.t1))
        else:
            self._est.add_stationary(float(step.t1))

    def _add_imu(self, step: StepResult) -> None:
        imu = step.imu
        if imu is None:
            return
        ts, gzs = np.asarray(imu.t, dtype=float).ravel(), np.asarray(imu.gyro_z, dtype=float).ravel()
        acc = None
        if self.accel:
            acc = np.asarray(imu.accel_xy, dtype=float).reshape(-1, 2) if imu.accel_xy is not None else None
            if acc is None or len(acc) != len(ts):
                acc = np.full((len(ts), 2), np.nan)
        good = np.isfinite(ts) & np.isfinite(gzs)
        self.skipped += int(np.count_nonzero(~good))
        ts, gzs = ts[good], gzs[good]
        if acc is not None:
            acc = acc[good]
        if len(ts) and np.all(np.diff(ts) > 0) and (acc is None or np.all(np.isfinite(acc))):
            self._est.add_imu_samples(ts, gzs, acc)  # the usual case: one call for the step
            return
        for i, (t, gz) in enumerate(zip(ts.tolist(), gzs.tolist())):
            a = None if acc is None else acc[i]
            ok = a is not None and math.isfinite(a[0]) and math.isfinite(a[1])
            self._est.add_imu(t, gz, (float(a[0]), float(a[1])) if ok else None)

    def _add_wheel(self, step: StepResult) -> None:
        wheel = step.wheel
        if wheel is None:
            return
        values = (wheel.t0, wheel.t1, wheel.distance, wheel.dyaw)
        if not (all(math.isfinite(v) for v in values) and wheel.t1 > wheel.t0):
            self.skipped += 1
            return
        d, th = float(wheel.distance), float(wheel.dyaw)
        cov = None
        if step.collided:
            cov = self._config.wheel_covariance(d, th) + np.diag([d * d / 12.0, 0.0])
            d = 0.5 * d
        self._est.add_wheel(float(wheel.t0), float(wheel.t1), d, th, cov)

    def pose(self) -> np.ndarray:
        return np.asarray(self._est.state().pose, dtype=float).reshape(3).copy()

    def goal(self) -> np.ndarray:
        return np.asarray(self._est.goal().xy, dtype=float).reshape(2).copy()

    def covariance(self) -> np.ndarray:
        return np.asarray(self._est.state().cov, dtype=float).reshape(3, 3).copy()

    def accel_scale(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The accelerometer's scale-factor error (x, y) the estimator has learned, and its 2x2
        covariance; None without the accelerometer."""
        st = self._est.state()
        if st.accel_scale is None:
            return None
        return np.asarray(st.accel_scale, float).copy(), np.asarray(st.accel_scale_cov, float).copy()

    def health(self) -> dict[str, dict]:
        return {src: {"accepted": h.accepted, "rejected": h.rejected, "late": h.late}
                for src, h in self._est.health().items()}

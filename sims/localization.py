"""The localization seam between the simulator and the navigation policy.

A `Localizer` turns what one `PointNavEnv.step` reports into an estimated pose and an estimated
point-goal. Frames (REP-103; metres, radians):
- the estimate's world frame is the episode start frame: the body frame at reset, so the start
  pose is (0, 0, 0) unless `reset` is given another one;
- `pose()` is the body pose (x, y, yaw) in that frame;
- `goal()` is the goal in the current estimated body frame; it updates as
  g_t1 = inverse(increment) * g_t0, i.e. g_body = inverse(pose) * g_world.

Only `OracleLocalizer` may read the true pose (or `StepResult.true_delta`); every other localizer
sees only the action, the collision flag, the observations and the IMU and wheel readings.
"""

from __future__ import annotations

import abc
import math
from enum import Enum
from typing import Any, Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike

from fusion import se2
from sims.types import Action, Observation, StepResult

FORWARD_STEP_M = 0.25
TURN_STEP_RAD = math.radians(30.0)

NOMINAL_MOTION: dict[Action, tuple[float, float, float]] = {
    Action.STOP: (0.0, 0.0, 0.0),
    Action.FORWARD: (FORWARD_STEP_M, 0.0, 0.0),
    Action.LEFT: (0.0, 0.0, TURN_STEP_RAD),
    Action.RIGHT: (0.0, 0.0, -TURN_STEP_RAD),
}
"""Commanded SE(2) increment (dx, dy, dyaw) of each action in the body frame at t0."""


class LocalizationMode(Enum):
    """Which source drives the pose and goal estimate (FUSED: VO + IMU + wheels)."""

    ORACLE = "oracle"
    BLIND = "blind"
    WHEEL_IMU = "wheel_imu"
    VO = "vo"
    FUSED = "fused"


class Localizer(abc.ABC):
    """Estimated pose and point-goal of one episode (frames in the module docstring)."""

    name: str = "localizer"

    @abc.abstractmethod
    def reset(self, goal_xy: ArrayLike, start_pose: ArrayLike = (0.0, 0.0, 0.0), t: float = 0.0) -> None:
        """Start an episode at time `t` (s), at `start_pose` in the estimate's world frame, with the
        goal `goal_xy` (m) in the start body frame (the PointGoal sensor's reading at reset)."""

    @abc.abstractmethod
    def update(self, step: StepResult, prev_obs: Observation) -> None:
        """Consume one step: `step` is what `PointNavEnv.step` returned, `prev_obs` the observation
        before the action (for frame-to-frame odometry)."""

    @abc.abstractmethod
    def pose(self) -> np.ndarray:
        """Estimated body pose (x, y, yaw), shape (3,), in the estimate's world frame."""

    @abc.abstractmethod
    def goal(self) -> np.ndarray:
        """Estimated goal (x, y), shape (2,), in the current estimated body frame, metres."""

    def covariance(self) -> np.ndarray | None:
        """3x3 covariance of `pose()` over (x, y, yaw) in the estimate's world frame, or None for
        localizers that keep no uncertainty."""
        return None

    def health(self) -> dict[str, dict] | None:
        """Per measurement source of a fusing localizer: {"accepted", "rejected", "late"} counts
        (`fusion.Estimator.health`); None for the others."""
        return None

    def vo_prediction(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The VO increment (dx, dy, dyaw) and its 3x3 covariance of the last update, as the VO
        front end gave them (before any inflation), or None when the last update used no VO."""
        return None


class _IntegratingLocalizer(Localizer):
    """Shared state of localizers that keep a pose and a fixed world-frame goal."""

    def __init__(self) -> None:
        self._pose = np.zeros(3)
        self._goal_world = np.zeros(2)

    def reset(self, goal_xy: ArrayLike, start_pose: ArrayLike = (0.0, 0.0, 0.0), t: float = 0.0) -> None:
        start = _as_pose("start_pose", start_pose)
        self._pose = start
        self._goal_world = se2.transform_point(start, _as_point("goal_xy", goal_xy))

    def pose(self) -> np.ndarray:
        return self._pose.copy()

    def goal(self) -> np.ndarray:
        return se2.transform_point(se2.inverse(self._pose), self._goal_world)


class OracleLocalizer(_IntegratingLocalizer):
    """The true pose relative to the episode start (the "oracle" row of the results).

    With `true_pose` (a callable returning the true world pose (x, y, yaw) in the map frame, e.g.
    `lambda: env.true_pose`) the estimate is inverse(T_start) * T_now, exact and drift-free. Without
    it, the localizer composes `StepResult.true_delta`, which is equally exact up to rounding.
    """

    name = "oracle"

    def __init__(self, true_pose: Callable[[], ArrayLike] | None = None) -> None:
        super().__init__()
        self._true_pose = true_pose
        self._start = np.zeros(3)
        self._true_start = np.zeros(3)

    def reset(self, goal_xy: ArrayLike, start_pose: ArrayLike = (0.0, 0.0, 0.0), t: float = 0.0) -> None:
        super().reset(goal_xy, start_pose, t)
        self._start = self._pose.copy()
        if self._true_pose is not None:
            self._true_start = _as_pose("true_pose()", self._true_pose())

    def update(self, step: StepResult, prev_obs: Observation) -> None:
        if self._true_pose is not None:
            rel = se2.compose(se2.inverse(self._true_start), _as_pose("true_pose()", self._true_pose()))
            self._pose = se2.compose(self._start, rel)
        else:
            self._pose = se2.compose(self._pose, _as_pose("step.true_delta", step.true_delta))


class BlindLocalizer(_IntegratingLocalizer):
    """Dead reckoning on the action prior: composes a fixed increment per action.

    `motion_prior` maps each action to its increment (dx, dy, dyaw) in the body frame at t0; the
    default is the commanded motion (`NOMINAL_MOTION`: 0.25 m forward, +-30 deg turns), which ignores
    the actuation noise's mean. Pass the noise model's mean motion per action to use that instead
    (`{a: fusion.action_increment(a)[0] for a in Action}` for the LoCoBot model at multiplier 0.5).
    With `no_motion_on_collision`, a step whose collision flag is set is taken to have not moved
    (the bump sensor is then the only other input); by default the flag is ignored.
    """

    name = "blind"

    def __init__(self, motion_prior: Mapping[Action, ArrayLike] | None = None,
                 no_motion_on_collision: bool = False) -> None:
        super().__init__()
        prior = NOMINAL_MOTION if motion_prior is None else motion_prior
        missing = [a.name for a in Action if a not in prior]
        if missing:
            raise ValueError(f"motion_prior lacks actions {missing}")
        self._prior = {a: _as_pose(f"motion_prior[{a.name}]", prior[a]) for a in Action}
        self._no_motion_on_collision = no_motion_on_collision

    def update(self, step: StepResult, prev_obs: Observation) -> None:
        if self._no_motion_on_collision and step.collided:
            return
        self._pose = se2.compose(self._pose, self._prior[Action(step.action)])


TYPICAL_FORWARD_STEPS = 40  # forward steps of a typical val episode (about 10 m)


def estimator_config_for(sim_config: Any | None = None, backend: str = "ekf") -> Any:
    """An `EstimatorConfig` whose gyro and wheel noise match the simulator's sensor model
    (`sims.config.SimConfig`; default: its defaults)."""
    from fusion import EstimatorConfig
    from sims.config import SimConfig

    sim = sim_config if sim_config is not None else SimConfig()
    imu, wheel, act = sim.imu, sim.wheel, sim.actuation
    # The per-episode calibration error and the mean slip are systematic: over N steps they add
    # up N-fold, where the white per-step noise the filter assumes adds up sqrt(N)-fold. Inflating
    # them by sqrt(N) at a typical episode length keeps the filter from over-trusting the wheels
    # over an episode. Measured open loop on 12-16 train episodes, together with the lateral term
    # below: fused end-point error 0.52 m with the plain sum and a 1 cm/m lateral term, 0.33 m
    # with both.
    # Heading is different: left and right turns cancel most of a heading scale error, and the
    # wheels' heading is what makes the gyro bias observable, so it keeps the plain per-step sum.
    inflate = math.sqrt(TYPICAL_FORWARD_STEPS)
    rel = math.hypot(wheel.slip_std, wheel.calibration_std * inflate) + wheel.slip_bias * inflate
    rel_yaw = math.hypot(wheel.slip_std, wheel.calibration_std)
    # Wheels report the arc they rolled and cannot see the actuators' side slip: its spread and
    # mean (per metre of a forward step) are the lateral uncertainty of a wheel increment.
    lateral = 0.0
    if act.enabled:
        f = act.forward
        side = math.hypot(f.translation_mean[1], math.sqrt(f.translation_var[1]))
        lateral = act.multiplier * side / sim.robot.forward_step
    return EstimatorConfig(backend=backend,
                           gyro_noise_density=max(imu.gyro_noise_density, 1e-6),
                           gyro_bias_sigma=max(imu.gyro_bias_init_std, 1e-6),
                           gyro_bias_walk=imu.gyro_bias_walk,
                           wheel_distance_slip=rel,
                           wheel_yaw_scale=rel_yaw,
                           wheel_yaw_slip=max(wheel.yaw_slip_per_metre, 1e-3),
                           wheel_lateral_sigma=lateral)


class WheelImuLocalizer(Localizer):
    """Wheel odometry and the rate gyro fused by `fusion.Estimator`.

    Each step feeds every finite IMU sample (`add_imu(t, gyro_z)`) and then the wheel reading
    (`add_wheel(t0, t1, distance, dyaw)`); pose and goal come from the estimator's `state()` and
    `goal()`. A missing or non-finite reading is skipped (counted in `skipped`) so that a failed
    sensor degrades the estimate instead of ending the episode.

    The step's collision flag is a bump sensor: blocked wheels keep turning, so after a bump the
    body moved somewhere between nothing and what the wheels report. The wheel distance is then
    fused as that uniform range (mean d/2, variance d^2/12) on top of its usual noise.
    """

    name = "wheel_imu"

    def __init__(self, estimator_config: Any | None = None) -> None:
        from fusion import Estimator  # fusion is optional for the other localizers

        self._config = estimator_config_for() if estimator_config is None else estimator_config
        self._est = Estimator(self._config)
        self.skipped = 0

    def reset(self, goal_xy: ArrayLike, start_pose: ArrayLike = (0.0, 0.0, 0.0), t: float = 0.0) -> None:
        goal = _as_point("goal_xy", goal_xy)
        self._est.reset(t=float(t), pose=tuple(_as_pose("start_pose", start_pose)), cov=None,
                        goal=(float(goal[0]), float(goal[1])))
        self.skipped = 0

    def update(self, step: StepResult, prev_obs: Observation) -> None:
        self._add_imu(step)
        self._add_wheel(step)

    def _add_imu(self, step: StepResult) -> None:
        imu = step.imu
        if imu is None:
            return
        for t, gz in zip(np.asarray(imu.t, dtype=float).ravel(), np.asarray(imu.gyro_z, dtype=float).ravel()):
            if math.isfinite(t) and math.isfinite(gz):
                self._est.add_imu(float(t), float(gz))
            else:
                self.skipped += 1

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

    def health(self) -> dict[str, dict]:
        return {src: {"accepted": h.accepted, "rejected": h.rejected, "late": h.late}
                for src, h in self._est.health().items()}


def make_localizer(mode: LocalizationMode, *, true_pose: Callable[[], ArrayLike] | None = None,
                   motion_prior: Mapping[Action, ArrayLike] | None = None,
                   estimator_config: Any | None = None, front_end: Any | None = None) -> Localizer:
    """A localizer for `mode`. `true_pose` is used by ORACLE only, `motion_prior` by BLIND only,
    `estimator_config` (a `fusion.EstimatorConfig`) by WHEEL_IMU and FUSED, `front_end` (a
    `sims.vo_localizer.VoFrontEnd`; None loads the shipped VOT) by VO and FUSED."""
    if not isinstance(mode, LocalizationMode):
        raise ValueError(f"mode must be a LocalizationMode, got {mode!r}")
    if mode is LocalizationMode.ORACLE:
        return OracleLocalizer(true_pose)
    if mode is LocalizationMode.BLIND:
        return BlindLocalizer(motion_prior)
    if mode is LocalizationMode.WHEEL_IMU:
        return WheelImuLocalizer(estimator_config)
    from sims.vo_localizer import FusedLocalizer, VoLocalizer  # torch only when VO is asked for

    if mode is LocalizationMode.VO:
        return VoLocalizer(front_end=front_end)
    return FusedLocalizer(estimator_config=estimator_config, front_end=front_end)


def _as_pose(name: str, value: ArrayLike) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite (x, y, yaw), got {value!r}")
    return arr.copy()


def _as_point(name: str, value: ArrayLike) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite (x, y), got {value!r}")
    return arr.copy()

"""The one place that knows every localizer: `make_localizer` builds one from its parts,
`LocalizerSpec` names one in a picklable, hashable value (what a pool or Ray task carries), and
`build_localizer` turns a spec into a localizer for an environment.

VO modes load the VOT front end once per process (`cached_front_end`), shared by every episode
that process runs; torch is imported only when a front end is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from numpy.typing import ArrayLike

from fusion import EstimatorConfig
from sims.localization.base import LocalizationMode, Localizer
from sims.localization.compass import CompassUse
from sims.localization.reference import BlindLocalizer, OracleLocalizer
from sims.localization.refined import RefineFloors, StepRefiner, check_cov_scale
from sims.localization.vo import FusedLocalizer, VoFrontEnd, VoLocalizer
from sims.localization.wheel_imu import ACCEL_CALIBRATION, WheelImuLocalizer, estimator_config_for
from sims.world.config import WheelConfig
from sims.world.types import Action

if TYPE_CHECKING:  # for the annotations only: neither is needed to build a localizer
    from sims.localization.background import BackgroundRefiner
    from vo_model.manhattan import ManhattanCompass

__all__ = ["VO_MODES", "FUSION_BACKENDS", "LocalizerSpec", "make_localizer", "build_localizer",
           "cached_front_end"]

VO_MODES = (LocalizationMode.VO, LocalizationMode.FUSED)
FUSION_BACKENDS = ("ekf", "isam2", "fixed_lag")


@dataclass(frozen=True)
class LocalizerSpec:
    """Which localizer an episode runs: the `mode`, the fusion `backend` of WHEEL_IMU and FUSED,
    the VOT `checkpoint` of VO and FUSED (None: the shipped one), and whether FUSED `refine`s each
    VOT increment by dense RGB-D alignment (`sims.localization.refined`; False: the paper's VOT
    rows), which floors the refinement's covariance carries in the loop (`refine_floors`, a
    `sims.localization.refined.RefineFloors` or a bool: True is GLOBAL, `LOOP_COV_FLOORS` on
    every step; DEPTH_FIT chooses them per step; opt-in: NONE/False is the pair-level
    calibration alone, which `sims.experiments.refine_floors` fits them against), and whether WHEEL_IMU and FUSED also
    fuse the accelerometer with zero-velocity updates at the action boundaries (`accel`; False:
    gyro and wheels only, as the paper's rows), with this base's calibrated scale-factor prior
    (`accel_calibrated`, `sims.localization.wheel_imu.ACCEL_CALIBRATION`; False: the estimator's
    uncalibrated prior, what `sims.experiments.accel_calibration` learns it from), and whether
    the refinement also aligns frame pairs without depth (`refine_rgb_only`; False: the RGB-only
    VOT is fused as it is, `sims.localization.refined.StepRefiner.applies` says why), and whether
    the VOT that starts an RGB-D alignment sees depth alone (`refine_depth_start`, opt-in; False:
    both modalities, see `sims.localization.vo.FusedLocalizer`), and when FUSED also fuses the
    Manhattan-world compass's heading of an RGB frame (`compass`, a
    `sims.localization.compass.CompassUse` or a bool: NO_DEPTH, the default, on the steps without
    depth, and only with the refinement, so that the paper's rows have none; ALWAYS or True on
    every step with RGB; OFF or False never; `vo_model.manhattan`), and whether the refinement
    runs in the background (`refine_background`: in a child process while the robot acts, each
    step's alignment fused at the next update, one step late; `sims.localization.background`;
    the newest step then rests on the wheels and the IMU, so their model includes the translation
    of a turn in place, `estimator_config_for(turn_slip=True)`: without it the wheels claim that
    translation to a millimetre, and the estimate the policy acts on was overconfident, 30 val
    episodes: averaged NEES in its band on 75 % of steps against 94 % with it), and whether the
    alignment of a FORWARD step without a collision gets the length of the translation the wheels
    measured (`refine_travel`; `sims.localization.refined.wheel_travel`, `vo_model.refine`'s
    travel check), and the variance factor on the refinement's pair-level calibration in the loop
    (`refine_cov_scale`, a number > 0 for every alignment mode; None: `sims.localization.refined.LOOP_COV_SCALE`, a factor per mode, what
    `sims.experiments.refine_cov_scale` fits)."""

    mode: LocalizationMode
    backend: str = "ekf"
    checkpoint: str | None = None
    refine: bool = True
    accel: bool = False
    refine_floors: RefineFloors | bool = RefineFloors.NONE
    accel_calibrated: bool = True
    refine_rgb_only: bool = False
    refine_depth_start: bool = False
    compass: CompassUse | bool = CompassUse.NO_DEPTH
    refine_background: bool = False
    refine_travel: bool = False
    refine_cov_scale: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.mode, LocalizationMode):
            object.__setattr__(self, "mode", LocalizationMode(self.mode))
        if self.backend not in FUSION_BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(FUSION_BACKENDS)}, got {self.backend!r}")
        if self.checkpoint is not None:
            object.__setattr__(self, "checkpoint", str(self.checkpoint))
        for name in ("accel", "accel_calibrated", "refine_rgb_only", "refine_depth_start", "refine_background",
                     "refine_travel"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if not isinstance(self.refine_floors, (bool, str)):
            raise TypeError(f"refine_floors must be a RefineFloors or a bool, got {self.refine_floors!r}")
        object.__setattr__(self, "refine_floors", RefineFloors.of(self.refine_floors))
        if self.accel and self.mode not in (LocalizationMode.WHEEL_IMU, LocalizationMode.FUSED):
            raise ValueError(f"accel applies to wheel_imu and fused only, not {self.mode.value}")
        if not isinstance(self.compass, (bool, str)):
            raise TypeError(f"compass must be a CompassUse or a bool, got {self.compass!r}")
        object.__setattr__(self, "compass", CompassUse.of(self.compass))
        object.__setattr__(self, "refine_cov_scale", check_cov_scale(self.refine_cov_scale, "refine_cov_scale"))
        for name in ("refine_background", "refine_travel"):
            if getattr(self, name) and not self.refines:
                raise ValueError(f"{name} needs the refinement (mode fused with refine=True)")
        if self.compass is CompassUse.ALWAYS and self.mode is not LocalizationMode.FUSED:
            raise ValueError(f"compass applies to fused only, not {self.mode.value}")

    @property
    def uses_vo(self) -> bool:
        return self.mode in VO_MODES

    @property
    def uses_compass(self) -> bool:
        """Whether this localizer reads the compass at all (FUSED; NO_DEPTH only with `refine`)."""
        if self.mode is not LocalizationMode.FUSED or self.compass is CompassUse.OFF:
            return False
        return self.compass is CompassUse.ALWAYS or self.refine

    @property
    def refines(self) -> bool:
        """Whether this localizer runs the geometric refinement (FUSED with `refine`)."""
        return self.refine and self.mode is LocalizationMode.FUSED


_FRONT_ENDS: dict[str | None, Any] = {}


def cached_front_end(checkpoint: str | Path | None = None) -> Any:
    """The `VoFrontEnd` of `checkpoint` (None: the shipped VOT), loaded once per process and
    shared by every episode this process runs (a worker, a Ray task's process)."""
    key = None if checkpoint is None else str(checkpoint)
    if key not in _FRONT_ENDS:
        _FRONT_ENDS[key] = VoFrontEnd(checkpoint)
    return _FRONT_ENDS[key]


def make_localizer(mode: LocalizationMode, *, true_pose: Callable[[], ArrayLike] | None = None,
                   motion_prior: Mapping[Action, ArrayLike] | None = None,
                   estimator_config: EstimatorConfig | None = None, front_end: VoFrontEnd | None = None,
                   refiner: StepRefiner | BackgroundRefiner | None = None, accel: bool = False,
                   depth_start: bool = False, compass: ManhattanCompass | None = None,
                   compass_use: CompassUse | str = CompassUse.ALWAYS, refine_travel: bool = False,
                   wheel_config: WheelConfig | None = None) -> Localizer:
    """A localizer for `mode`. `true_pose` is used by ORACLE only, `motion_prior` by BLIND only,
    `estimator_config` by WHEEL_IMU and FUSED, `front_end` (a `sims.localization.vo.VoFrontEnd`;
    None loads the shipped VOT) by VO and FUSED, `refiner` by FUSED (a `StepRefiner` or a
    `sims.localization.background.BackgroundRefiner`; None: no refinement), `accel`
    (fuse the accelerometer and zero-velocity updates) by WHEEL_IMU and FUSED, `depth_start` by
    FUSED with a refiner, `compass` (a `vo_model.manhattan.ManhattanCompass`; None: no compass)
    and `compass_use` (on which steps it is read), `refine_travel` (the wheels' travel for the
    alignment) and `wheel_config` (the wheels' noise that travel's std comes from, a
    `sims.world.config.WheelConfig`; None: its defaults) by FUSED (`sims.localization.vo.FusedLocalizer`)."""
    if not isinstance(mode, LocalizationMode):
        raise ValueError(f"mode must be a LocalizationMode, got {mode!r}")
    if mode is LocalizationMode.ORACLE:
        return OracleLocalizer(true_pose)
    if mode is LocalizationMode.BLIND:
        return BlindLocalizer(motion_prior)
    if mode is LocalizationMode.WHEEL_IMU:
        return WheelImuLocalizer(estimator_config, accel=accel)
    if mode is LocalizationMode.VO:
        return VoLocalizer(front_end=front_end)
    return FusedLocalizer(estimator_config=estimator_config, front_end=front_end, refiner=refiner, accel=accel,
                          depth_start=depth_start, compass=compass, compass_use=compass_use,
                          refine_travel=refine_travel, wheel_config=wheel_config)


def build_localizer(spec: LocalizerSpec, env: Any) -> Localizer:
    """The localizer `spec` names, for `env` (a `sims.world.PointNavEnv`): ORACLE reads its true
    pose, the fusing modes get an estimator configured for its sensors."""
    return make_localizer(spec.mode, true_pose=lambda: env.true_pose,
                          estimator_config=estimator_config_for(
                              env.config, spec.backend, turn_slip=spec.refine_background,
                              accel_calibration=ACCEL_CALIBRATION if spec.accel_calibrated else None),
                          front_end=cached_front_end(spec.checkpoint) if spec.uses_vo else None,
                          refiner=_refiner(spec, env.camera) if spec.refines else None, accel=spec.accel, depth_start=spec.refine_depth_start,
                          compass=_compass(env.camera) if spec.uses_compass else None, compass_use=spec.compass,
                          refine_travel=spec.refine_travel, wheel_config=env.config.wheel)


def _refiner(spec: LocalizerSpec, camera: Any) -> Any:
    if spec.refine_background:
        from sims.localization.background import cached_background_refiner

        return cached_background_refiner(camera, floors=spec.refine_floors, rgb_only=spec.refine_rgb_only,
                                         cov_scale=spec.refine_cov_scale)
    return StepRefiner(camera, floors=spec.refine_floors, rgb_only=spec.refine_rgb_only,
                       cov_scale=spec.refine_cov_scale)


def _compass(camera: Any) -> Any:
    from vo_model.manhattan import ManhattanCompass

    return ManhattanCompass(camera)

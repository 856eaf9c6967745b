"""Localization: what turns a step's sensor readings into an estimated pose and point-goal.

`base` holds the `Localizer` seam and its frames; `reference` the oracle and blind localizers;
`wheel_imu` the wheel + gyro fusion; `vo` the VOT front end and the VO / fused localizers;
`compass` the headings of the Manhattan-world compass; `factory` the one place that builds any of
them. Imports `sims.world` only (never `sims.nav`).
"""

from sims.localization.base import NOMINAL_MOTION, IntegratingLocalizer, LocalizationMode, Localizer
from sims.localization.compass import CompassHeading, CompassUse
from sims.localization.factory import (FUSION_BACKENDS, VO_MODES, LocalizerSpec, build_localizer,
                                       cached_front_end, make_localizer)
from sims.localization.reference import BlindLocalizer, OracleLocalizer
from sims.localization.vo import FusedLocalizer, VoFrontEnd, VoLocalizer
from sims.localization.wheel_imu import (ACCEL_CALIBRATION, TYPICAL_FORWARD_STEPS, AccelCalibration, WheelImuLocalizer,
                                         estimator_config_for)

__all__ = ["CompassHeading", "CompassUse", "NOMINAL_MOTION", "TYPICAL_FORWARD_STEPS", "FUSION_BACKENDS", "VO_MODES", "BlindLocalizer", "FusedLocalizer", "VoFrontEnd", "VoLocalizer",
           "IntegratingLocalizer", "LocalizationMode", "Localizer", "LocalizerSpec", "OracleLocalizer",
           "ACCEL_CALIBRATION", "AccelCalibration", "WheelImuLocalizer", "build_localizer", "cached_front_end", "estimator_config_for",
           "make_localizer"]

"""The geometric refinement of a VO step: a dense RGB-D alignment (`vo_model.refine`) started at
the VOT's translation and the gyro's integrated yaw (the VOT's yaw without a gyro), on the frames
the VOT itself used. What `FusedLocalizer` fuses by default whenever a frame pair has depth (RGB-D
or depth alone); pairs with RGB alone are fused as the VOT gives them unless `rgb_only` is asked
for (`StepRefiner.applies` says why).

Frames: increments are the body at t1 in the body frame at t0 (REP-103; metres, radians).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from sims.world.config import WheelConfig
from sims.world.types import Action, CameraIntrinsics, Observation, StepResult

__all__ = ["LOOP_COV_FLOORS", "LOOP_COV_SCALE", "DEPTH_FIT_FLOORS", "LOOP_SIZE", "RefineFloors", "RefinedStep", "StepRefiner",
           "depth_at_floor", "integrated_gyro_yaw", "loop_params", "refiner_params", "refines_pair", "step_floors",
           "wheel_travel"]

# Alignment size in the navigation loop: half the camera's 341x192. It costs a quarter of the
# native size's time for a little accuracy (vo_model/weights/MODEL_CARD.md, the refinement rows).
LOOP_SIZE = (170, 96)

# Standard deviations (m, m, rad; x, y in the body frame at t0, yaw) added in quadrature to the
# refinement's covariance in the loop, per alignment mode. The pair-level calibration of
# vo_model.refine holds on collected pairs, but in the loop a few accepted alignments stay at a
# wrong start (errors of 3-15 cm under a claimed sigma below 1 cm), and a filter that believes
# the sigma keeps that error: without floors the loop's NEES averaged 14.7. Fitted by
# `python -m sims.experiments.refine_floors --split train --episodes 40 --seed 1 --workers 2`
# (with `--drop rgb` for depth, `--drop depth` for rgb): results/refine_floors/. Opt-in
# (`LocalizerSpec(refine_floors=True)`): the floors make the covariance more honest but let the
# wheels, overconfident about the translation of a turn, pull the estimate (README, "Is the fused
# covariance honest in the loop?").
LOOP_COV_FLOORS: dict[str, tuple[float, float, float]] = {
    "rgbd": (0.00415, 0.00989, 0.000122),
    "depth": (0.00564, 0.01324, 0.000311),
    "rgb": (0.0, 0.01958, 0.008708),
}


# Variance factor (dimensionless, every axis) per alignment mode on the pair-level calibration of
# vo_model.refine in the loop. That calibration puts 95 % of a collected pair's errors within
# 2 sigma, but the errors are heavy-tailed (in the loop the median squared error of a refined
# step is 3-7 % of its claimed variance), so over an episode, where the variances add, the fused
# covariance was too large: 30 val episodes of the default localizer, averaged NEES 1.50, inside
# its 95 % band on 57 % of steps (43 % below). The factor is the one whose episodes keep the
# averaged NEES inside its band on the most steps: 40 train episodes (seed 1), 84 % at 0.3
# against 3 % at 1.0, by `python -m sims.experiments.refine_cov_scale` (results/refine_cov_scale/).
# Checked on 30 val episodes: 87 % in the band, NEES 2.37; 30 test episodes (seed 1): 83 %, 2.52.
# LOOP_COV_FLOORS (opt-in) were fitted before it, at a factor of 1. "depth" (RGB dropped: every
# alignment is depth alone; at 0.3 the averaged NEES was above its band on 15 % of val steps) is
# fitted the same way with `--drop rgb` on the same 40 train episodes, with the release of
# results/sitting_s5: 95 % in the band at 0.5, against 72 / 70 / 69 % at 0.3 / 0.4 / 0.6
# (results/refine_cov_scale/train_drop_rgb.json; the share is not smooth in the factor: the
# covariance changes the episodes). "rgb" (photometric, opt-in: `refines_pair`) keeps the RGB-D
# factor, unfitted.
LOOP_COV_SCALE: dict[str, float] = {"rgbd": 0.3, "depth": 0.5, "rgb": 0.3}


# The same fit split by `depth_at_floor`: per depth-using mode, (floors of the results whose depth
# residual reached its floor, floors of the others), in m, m, rad. On the 40 train episodes 15 % of
# the RGB-D alignments are at the floor, and far-off results are several times more common among
# them, so the others keep a covariance closer to the pair-level one. Fitted by
# `python -m sims.experiments.refine_floors --split train --episodes 40 --seed 1 --workers 2`
# (its "depth at floor" lines; results/refine_floors/rgbd_depth_fit.json). RGB-D only so far:
# depth alignments use LOOP_COV_FLOORS["depth"] for both, RGB-only ones LOOP_COV_FLOORS["rgb"].
DEPTH_FIT_FLOORS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "rgbd": ((0.00771, 0.01993, 0.0), (0.00314, 0.00845, 0.0)),
}


class RefineFloors(str, Enum):
    """Which extra covariance the refinement carries in the loop (opt-in; the pair-level
    calibration alone is NONE).

    NONE: the pair-level calibration of `vo_model.refine`. GLOBAL: `LOOP_COV_FLOORS` on every
    refined step. DEPTH_FIT: `DEPTH_FIT_FLOORS`, chosen per step by whether the depth residual
    reached its floor (`depth_at_floor`), so that only the kind of result that is often far off
    is widened much."""

    NONE = "none"
    GLOBAL = "global"
    DEPTH_FIT = "depth_fit"

    @classmethod
    def of(cls, value: Any) -> RefineFloors:
        """A RefineFloors from itself, its value, or a bool (False: NONE, True: GLOBAL)."""
        if isinstance(value, bool):
            return cls.GLOBAL if value else cls.NONE
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"refine_floors must be one of {', '.join(m.value for m in cls)} or a bool, "
                             f"got {value!r}") from None


def depth_at_floor(mode: str, diagnostics: dict[str, float]) -> bool:
    """Whether an alignment in `mode` ('rgbd', 'depth'; never 'rgb') reported its depth residual
    spread at `vo_model.refine.DEPTH_SIGMA_FLOOR` (depth fitted to better than a millimetre)."""
    from vo_model.refine import DEPTH_SIGMA_FLOOR

    return mode in ("rgbd", "depth") and 0.0 < diagnostics.get("sigma_depth", 0.0) <= DEPTH_SIGMA_FLOOR * (1.0 + 1e-9)


def step_floors(mode: str, diagnostics: dict[str, float]) -> tuple[float, float, float]:
    """The `RefineFloors.DEPTH_FIT` floors (m, m, rad) of one refined step."""
    fit = DEPTH_FIT_FLOORS.get(mode)
    if fit is None:
        return LOOP_COV_FLOORS.get(mode, (0.0, 0.0, 0.0))
    return fit[0] if depth_at_floor(mode, diagnostics) else fit[1]


def check_cov_scale(cov_scale: Any, name: str = "cov_scale") -> float | None:
    """`cov_scale` as a float, or None; a ValueError naming `name` unless it is a finite number > 0."""
    if cov_scale is None:
        return None
    if isinstance(cov_scale, bool) or not isinstance(cov_scale, (int, float)) or not math.isfinite(cov_scale) \
            or cov_scale <= 0:
        raise ValueError(f"{name} must be a finite number > 0 or None, got {cov_scale!r}")
    return float(cov_scale)


def loop_params(size: tuple[int, int] | None = LOOP_SIZE, floors: bool | RefineFloors = False,
                iterations: tuple[int, ...] | None = None, cov_scale: float | None = None) -> Any:
    """The `vo_model.refine.RefineParams` of the loop: alignment at `size` with OpenCV's
    `iterations` per pyramid level (finest first; None: the pair-level default 20/10/5), and the
    pair-level covariance calibration with its variance factors multiplied by `cov_scale` (one
    factor for every mode; None: `LOOP_COV_SCALE`, a factor per mode; 1.0: the pair-level
    calibration as it is), with `LOOP_COV_FLOORS` added to
    its floors when `floors` is GLOBAL (or True). DEPTH_FIT floors depend on each result and are
    added by `StepRefiner`.

    About half the iterations (10, 6, 4) take about 4 ms a pair off and change no pair-level
    figure by more than noise, but in the loop they cost: 100 val episodes, fused+refine+accel S
    1.00 -> 0.99, fused+refine 0.95 -> 0.92, +accel+depthfit 0.99 -> 0.98, RGB dropped 0.98 -> 0.97
    (README, "Fused with the geometric refinement"); hence the default."""
    from vo_model.refine import DEFAULT_COV_CALIBRATION, RefineParams

    factor = check_cov_scale(cov_scale)
    calibration = {}
    glob = RefineFloors.of(floors) is RefineFloors.GLOBAL
    for mode, (scale, floor) in DEFAULT_COV_CALIBRATION.items():
        factor = LOOP_COV_SCALE[mode] if cov_scale is None else factor
        extra = LOOP_COV_FLOORS.get(mode, (0.0, 0.0, 0.0)) if glob else (0.0, 0.0, 0.0)
        calibration[mode] = (tuple(factor * float(c) for c in scale),
                             tuple(float(np.hypot(a, b)) for a, b in zip(floor, extra)))
    extra = {} if iterations is None else {"iterations": tuple(iterations)}
    return RefineParams(size=size, cov_calibration=calibration, **extra)


def refiner_params(params: Any | None, floors: RefineFloors | bool, cov_scale: float | None) -> Any:
    """The `RefineParams` a refiner built with these arguments uses: `params` as given, else
    `loop_params(floors=floors, cov_scale=cov_scale)`. A ValueError when both `params` and
    `cov_scale` are given (the factor would be silently ignored)."""
    cov_scale = check_cov_scale(cov_scale)
    if params is not None:
        if cov_scale is not None:
            raise ValueError("params and cov_scale: give one of them (params carries its own calibration)")
        return params
    return loop_params(floors=floors, cov_scale=cov_scale)


def refines_pair(modalities: tuple[str, ...], rgb_only: bool = False) -> bool:
    """Whether a frame pair with these image `modalities` is aligned: with depth (RGB-D or
    depth alone) always, with RGB alone only when `rgb_only`. Without depth the alignment
    rests on the floor-plane prior and barely improves on the RGB-only VOT (FORWARD MAE 3.8 /
    5.5 cm against 4.0 / 5.5 on the 600 val pairs) while its yaw (0.8 deg) is worse than the
    gyro's start (0.1 deg); in the loop it cost: 100 val episodes with depth dropped, S 0.82
    without it, 0.79 with it; 40 train episodes (seed 1) 0.85 against 0.70 (README)."""
    return "depth" in modalities or (rgb_only and "rgb" in modalities)


def integrated_gyro_yaw(step: StepResult, bias: float = 0.0) -> float | None:
    """The yaw change (rad) over the step from its rate-gyro samples (trapezoid over their stamps)
    minus `bias` (rad/s) times the step's duration; None without at least two finite samples."""
    imu = step.imu
    if imu is None:
        return None
    t = np.asarray(imu.t, dtype=float).ravel()
    gz = np.asarray(imu.gyro_z, dtype=float).ravel()
    ok = np.isfinite(t) & np.isfinite(gz)
    if ok.sum() < 2:
        return None
    t, gz = t[ok], gz[ok]
    return float(np.sum(0.5 * (gz[1:] + gz[:-1]) * np.diff(t)) - bias * (t[-1] - t[0]))


def wheel_travel(step: StepResult, wheel: WheelConfig | None = None) -> tuple[float, float] | None:
    """The length (m) of the step's translation and its std (m) as its wheel reading measured
    it (`vo_model.refine.travel_from_wheels`, with the mean over-report and the spread of slip
    and calibration of `wheel`, default `WheelConfig()`), for a FORWARD step without a
    collision; None for any other step (a turn in place rolls the wheels against each other
    while the body slips sideways; blocked wheels keep turning) or without a finite reading."""
    from vo_model.refine import travel_from_wheels

    reading = step.wheel
    if step.action is not Action.FORWARD or step.collided or reading is None:
        return None
    d = float(reading.distance)
    if not (np.isfinite(d) and d >= 0.0):
        return None
    w = wheel if wheel is not None else WheelConfig()
    spread = float(np.hypot(w.slip_std, w.calibration_std)) if w.noise_enabled else 0.0
    return travel_from_wheels(d, bias=w.slip_bias if w.noise_enabled else 0.0, rel_std=spread)


@dataclass
class RefinedStep:
    """One step's refinement: `increment` and `cov` when `ok` (else the VOT's are to be used),
    `reason` why not, `mode` ('rgbd', 'rgb', 'depth') and the alignment's diagnostics."""

    increment: np.ndarray
    cov: np.ndarray
    ok: bool
    reason: str = ""
    mode: str = ""
    diagnostics: dict[str, float] = field(default_factory=dict)


class StepRefiner:
    """Refines the VOT's increment of one step by dense alignment of the step's frame pair.

    `camera`: the intrinsics the frames were rendered with; `floors`: which loop floors the
    covariance carries (`RefineFloors` or a bool; GLOBAL goes into the calibration of
    `loop_params`, DEPTH_FIT adds each result's `step_floors` in quadrature); `rgb_only`: also
    align pairs without depth (photometric alignment on the floor-plane prior; off by default,
    see `applies`); `cov_scale`: the loop's variance factor on every mode (`loop_params`; None:
    `LOOP_COV_SCALE`'s factor per mode); `params`: a `vo_model.refine.RefineParams` to use instead
    of `loop_params(floors=floors, cov_scale=cov_scale)`. Needs OpenCV (in the `sim` and `refine`
    extras)."""

    def __init__(self, camera: CameraIntrinsics, params: Any | None = None,
                 floors: RefineFloors | bool = RefineFloors.NONE, rgb_only: bool = False,
                 cov_scale: float | None = None) -> None:
        from vo_model.refine import RGBDRefiner, require_cv2

        if not isinstance(rgb_only, bool):
            raise TypeError(f"rgb_only must be a bool, got {rgb_only!r}")
        require_cv2().setNumThreads(1)  # one episode per process; workers scale across cores
        self.floors = RefineFloors.of(floors)
        self.rgb_only = rgb_only
        self._refiner = RGBDRefiner(camera, refiner_params(params, self.floors, cov_scale))
        self.attempts = 0
        self.accepted = 0

    def applies(self, modalities: tuple[str, ...]) -> bool:
        """Whether a frame pair with these image `modalities` is aligned (`refines_pair`)."""
        return refines_pair(modalities, self.rgb_only)

    def refine(self, step: StepResult, prev_obs: Observation, modalities: tuple[str, ...],
               vo_mean: np.ndarray, vo_cov: np.ndarray, gyro_yaw: float | None,
               travel: tuple[float, float] | None = None) -> RefinedStep:
        """Align frame t (`prev_obs`) to frame t+1 (`step.obs`) using the image `modalities` the
        VOT saw, from the VOT's translation and `gyro_yaw` (rad; None: the VOT's yaw), with the
        wheels' `travel` (`wheel_travel`; None: none). Aligns whatever pair it is given;
        `FusedLocalizer` asks `applies` first."""
        return self.refine_frames(prev_obs, step.obs, modalities, vo_mean, vo_cov, gyro_yaw, travel)

    def refine_frames(self, frame_t: Any, frame_t1: Any, modalities: tuple[str, ...],
                      vo_mean: np.ndarray, vo_cov: np.ndarray, gyro_yaw: float | None,
                      travel: tuple[float, float] | None = None) -> RefinedStep:
        """`refine` on two frames with `.rgb` and `.depth` (an `Observation`, a
        `vo_model.refine.RGBDFrame`), of which the `modalities` are used."""
        from vo_model.refine import RGBDFrame, start_guess

        guess, guess_cov = start_guess(np.asarray(vo_mean, float), np.asarray(vo_cov, float), gyro_yaw)
        frames = [RGBDFrame(rgb=o.rgb if "rgb" in modalities else None,
                            depth=o.depth if "depth" in modalities else None) for o in (frame_t, frame_t1)]
        self.attempts += 1
        r = self._refiner.refine(frames[0], frames[1], guess, guess_cov, travel)
        ok = bool(r.ok) and bool(np.all(np.isfinite(r.increment))) and bool(np.all(np.isfinite(r.cov)))
        self.accepted += int(ok)
        cov = np.asarray(r.cov, float)
        if self.floors is RefineFloors.DEPTH_FIT and ok:
            cov = cov + np.diag(np.square(step_floors(r.mode, r.diagnostics)))
        return RefinedStep(np.asarray(r.increment, float), cov, ok, r.reason, r.mode, dict(r.diagnostics))

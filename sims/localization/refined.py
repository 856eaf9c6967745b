"""The geometric refinement of a VO step: a dense RGB-D alignment (`vo_model.refine`) started at
the VOT's translation and the gyro's integrated yaw (the VOT's yaw without a gyro), on the frames
the VOT itself used. What `FusedLocalizer` fuses by default whenever a frame pair allows it.

Frames: increments are the body at t1 in the body frame at t0 (REP-103; metres, radians).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sims.world.types import CameraIntrinsics, Observation, StepResult

__all__ = ["LOOP_COV_FLOORS", "LOOP_SIZE", "RefinedStep", "StepRefiner", "integrated_gyro_yaw", "loop_params"]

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


def loop_params(size: tuple[int, int] | None = LOOP_SIZE, floors: bool = False) -> Any:
    """The `vo_model.refine.RefineParams` of the loop: alignment at `size`, and the pair-level
    covariance calibration, with `LOOP_COV_FLOORS` added to its floors when `floors`."""
    from vo_model.refine import DEFAULT_COV_CALIBRATION, RefineParams

    calibration = {}
    for mode, (scale, floor) in DEFAULT_COV_CALIBRATION.items():
        extra = LOOP_COV_FLOORS.get(mode, (0.0, 0.0, 0.0)) if floors else (0.0, 0.0, 0.0)
        calibration[mode] = (scale, tuple(float(np.hypot(a, b)) for a, b in zip(floor, extra)))
    return RefineParams(size=size, cov_calibration=calibration)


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

    `camera`: the intrinsics the frames were rendered with; `params`: a `vo_model.refine
    .RefineParams` (None: `loop_params()`, without the floors). Needs OpenCV (in the `sim` and `refine` extras)."""

    def __init__(self, camera: CameraIntrinsics, params: Any | None = None) -> None:
        from vo_model.refine import RGBDRefiner, require_cv2

        require_cv2().setNumThreads(1)  # one episode per process; workers scale across cores
        self._refiner = RGBDRefiner(camera, params if params is not None else loop_params())
        self.attempts = 0
        self.accepted = 0

    def refine(self, step: StepResult, prev_obs: Observation, modalities: tuple[str, ...],
               vo_mean: np.ndarray, vo_cov: np.ndarray, gyro_yaw: float | None) -> RefinedStep:
        """Align frame t (`prev_obs`) to frame t+1 (`step.obs`) using the image `modalities` the
        VOT saw, from the VOT's translation and `gyro_yaw` (rad; None: the VOT's yaw)."""
        from vo_model.refine import RGBDFrame, start_guess

        guess, guess_cov = start_guess(np.asarray(vo_mean, float), np.asarray(vo_cov, float), gyro_yaw)
        frames = [RGBDFrame(rgb=o.rgb if "rgb" in modalities else None,
                            depth=o.depth if "depth" in modalities else None) for o in (prev_obs, step.obs)]
        self.attempts += 1
        r = self._refiner.refine(frames[0], frames[1], guess, guess_cov)
        ok = bool(r.ok) and bool(np.all(np.isfinite(r.increment))) and bool(np.all(np.isfinite(r.cov)))
        self.accepted += int(ok)
        return RefinedStep(np.asarray(r.increment, float), np.asarray(r.cov, float), ok, r.reason, r.mode,
                           dict(r.diagnostics))

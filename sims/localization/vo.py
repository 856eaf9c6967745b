"""Localizers driven by the Visual Odometry Transformer (vo_model.VOT).

`VoLocalizer` integrates the VOT's increments (the paper's "VOT" rows). `FusedLocalizer` feeds
them, with their learned covariance, to `fusion.Estimator` together with the wheel encoders and
the gyro, so an unsure VO (a large covariance) is weighed down.

Missing modalities: the VOT gets only the image pairs that are present in both frames of a step
(an empty array means the modality is gone). With no image at all, `VoLocalizer` falls back to
the action token alone and `FusedLocalizer` keeps wheel + IMU and skips the VO.

Frames as in sims.localization.base: the estimate's world frame is the episode start frame.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from fusion import EstimatorConfig, se2
from sims.localization.base import IntegratingLocalizer, as_pose
from sims.localization.compass import CompassHeading, CompassUse
from sims.localization.refined import RefinedStep, StepRefiner, integrated_gyro_yaw, wheel_travel
from sims.localization.wheel_imu import WheelImuLocalizer
from sims.world.config import WheelConfig
from sims.world.types import Observation, StepResult
from vo_model.manhattan import CompassReading, ManhattanCompass
from vo_model.memo import FrameMemo

__all__ = ["VoFrontEnd", "VoLocalizer", "FusedLocalizer", "default_checkpoint"]

_TRAVEL_COUNTS = ("given", "overruled", "switched", "refused")

def default_checkpoint() -> Path:
    """The VOT checkpoint shipped with vo_model."""
    from vo_model import shipped_checkpoint

    return shipped_checkpoint()


class VoFrontEnd:
    """Runs the VOT on one step: (prev_obs, step) -> (increment (3,), covariance 3x3) or None."""

    def __init__(self, checkpoint: str | Path | None = None, model: Any | None = None,
                 reject_stale: bool = True) -> None:
        """`reject_stale`: a modality whose two frames are bit-identical is treated as absent for
        that step. A live sensor never repeats a frame exactly (noise alone changes it), so an
        exact repeat is a stuck driver, and the VOT would read it as "no image motion"."""
        self.reject_stale = reject_stale
        self.stale_steps = 0
        if model is None:
            import torch

            from vo_model import load_checkpoint

            torch.set_num_threads(1)  # one episode per process; workers scale across cores
            model, _ = load_checkpoint(checkpoint if checkpoint is not None else default_checkpoint())
        self.model = model
        self.last_modalities: tuple[str, ...] = ()
        # Frame t+1 of a step is frame t of the next: each frame is cropped and resized once,
        # as VOT.predict would (vo_model.imageops.model_input).
        self._frames = FrameMemo(4)
        self._convert = {m: (lambda x, m=m: self._model_input(m, x)) for m in ("rgb", "depth")}

    def _present(self, a: np.ndarray, b: np.ndarray) -> bool:
        if a is None or b is None or a.size == 0 or b.size == 0:
            return False
        if self.reject_stale and a.shape == b.shape and np.array_equal(a, b):
            self.stale_steps += 1
            return False
        return True

    def _model_input(self, modality: str, frame: np.ndarray) -> Any:
        from vo_model.imageops import crop_to_aspect, model_input

        cfg = self.model.config
        frame = crop_to_aspect(frame, cfg.frame_width, cfg.frame_height)
        return model_input(modality, frame, (cfg.frame_height, cfg.frame_width))

    def present_modalities(self, step: StepResult, prev_obs: Observation) -> tuple[str, ...]:
        """The image modalities whose frames are present at both ends of the step ("rgb",
        "depth", in that order)."""
        mods = []
        if self._present(prev_obs.rgb, step.obs.rgb):
            mods.append("rgb")
        if self._present(prev_obs.depth, step.obs.depth):
            mods.append("depth")
        return tuple(mods)

    def predict(self, step: StepResult, prev_obs: Observation, action_only: bool,
                only: tuple[str, ...] | None = None, present: tuple[str, ...] | None = None
                ) -> tuple[np.ndarray, np.ndarray] | None:
        """The increment over the step from whichever image pairs are present (of those in
        `only`, when given); with none, the action-token prediction when `action_only`, else
        None. `present`: the step's `present_modalities`, when the caller has them already.
        `last_modalities` holds the modalities present, whatever `only` says."""
        if present is None:
            present = self.present_modalities(step, prev_obs)
        self.last_modalities = present
        mods = [m for m in present if only is None or m in only]
        kw: dict[str, Any] = {}
        for m in mods:
            kw[f"{m}_t"] = self._frames.get(m, getattr(prev_obs, m), self._convert[m])
            kw[f"{m}_t1"] = self._frames.get(m, getattr(step.obs, m), self._convert[m])
        if not mods and not action_only:
            return None
        mean, cov = self.model.predict(int(step.action), resize=False, **kw)
        return np.asarray(mean, dtype=float), 0.5 * (cov + cov.T)


class VoLocalizer(IntegratingLocalizer):
    """Raw VO: composes the VOT's mean increment each step."""

    name = "vo"

    def __init__(self, checkpoint: str | Path | None = None, front_end: VoFrontEnd | None = None) -> None:
        super().__init__()
        self.front_end = front_end if front_end is not None else VoFrontEnd(checkpoint)
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def update(self, step: StepResult, prev_obs: Observation) -> None:
        self._last = self.front_end.predict(step, prev_obs, action_only=True)
        self._pose = se2.compose(self._pose, self._last[0])

    def reset(self, goal_xy, start_pose=(0.0, 0.0, 0.0), t: float = 0.0) -> None:
        super().reset(goal_xy, start_pose, t)
        self._last = None

    def vo_prediction(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self._last


class FusedLocalizer(WheelImuLocalizer):
    """VOT increments + wheel encoders + gyro in `fusion.Estimator` (backend from the config).

    With a `refiner` (`sims.localization.refined.StepRefiner`), each step's VOT increment is the
    start of a dense RGB-D alignment of the same frame pair (from the VOT's translation and the
    bias-corrected gyro yaw) whenever the refiner `applies` to the pair's modalities (by default
    pairs with depth); the aligned increment and its covariance are fused in its place when the
    alignment's own failure check passes, the VOT's otherwise. With a
    `sims.localization.background.BackgroundRefiner` the alignment of each step runs in a child
    process while the robot acts, and its result is fused at the next update with the stamps of
    its own step (the estimator replays it in order); `flush` fuses the last one."""

    name = "fused"

    def __init__(self, checkpoint: str | Path | None = None, estimator_config: EstimatorConfig | None = None,
                 front_end: VoFrontEnd | None = None,
                 vo_inflation: tuple[float, float, float] | None = None,
                 refiner: StepRefiner | None = None, accel: bool = False, depth_start: bool = False,
                 compass: ManhattanCompass | None = None, compass_use: CompassUse | str = CompassUse.ALWAYS,
                 refine_travel: bool = False, wheel_config: WheelConfig | None = None) -> None:
        """`accel`: fuse the accelerometer and zero-velocity updates (see WheelImuLocalizer).
        `depth_start` (opt-in): on an RGB-D step the refiner aligns, the VOT that starts the
        alignment sees depth alone (RGB goes into the alignment), on 51 tokens against 101 (about
        3 ms a step less); where the alignment fails its check the VOT runs again on both
        modalities and that is fused. Its start is about as good at the pair level, but the loop's
        covariance is less honest with it (30 val episodes: averaged NEES in its band on 57 % of
        steps against 82 %, README "Fused with the geometric refinement"), so the default starts
        from the VOT on both modalities.
        `vo_inflation`: variance factors (x, y, yaw) on the VOT's covariance before fusion, for
        a VO whose errors repeat from step to step (a filter that takes them as white over-trusts
        it); None fuses the covariance as the VOT gives it.
        `compass`: a `vo_model.manhattan.ManhattanCompass` (None: none); the RGB frame of each
        step `compass_use` says (`CompassUse`; ALWAYS: every step with a fresh RGB frame;
        NO_DEPTH: those without depth) is read by it and, once `CompassHeading` has learnt the
        scene's axes in the start frame, fused as an absolute heading (source "compass"), after
        the step's other readings.
        `refine_travel`: give the alignment of each FORWARD step without a collision the length
        of the translation the wheels measured (`sims.localization.refined.wheel_travel`), which
        accepts a result the VOT's start is too far from and picks among a striped wall's sideways
        aliases (`vo_model.refine.RefineParams`, travel_chi2). `wheel_config`: the wheels'
        noise the travel's std comes from (the episode's `SimConfig.wheel`; None: `WheelConfig()`).
        With the travel, `health()["refine"]["travel"]` counts the episode's alignments that got
        one, and of those the ones it let pass the correction check (overruled), moved to a rival
        (switched) and refused ("travel disagrees")."""
        if wheel_config is not None and not isinstance(wheel_config, WheelConfig):
            raise TypeError(f"wheel_config must be a WheelConfig or None, got {wheel_config!r}")
        for name, flag in (("depth_start", depth_start), ("refine_travel", refine_travel)):
            if not isinstance(flag, bool):
                raise TypeError(f"{name} must be a bool, got {flag!r}")
        inflation = np.ones(3) if vo_inflation is None else np.asarray(vo_inflation, dtype=float)
        if inflation.shape != (3,) or not np.all(np.isfinite(inflation)) or np.any(inflation <= 0.0):
            raise ValueError(f"vo_inflation must be three positive variance factors (x, y, yaw), got {vo_inflation!r}")
        self._vo_scale = np.sqrt(inflation)
        super().__init__(estimator_config, accel=accel)
        self.front_end = front_end if front_end is not None else VoFrontEnd(checkpoint)  # loads the VOT
        self.refiner = refiner
        self.depth_start = depth_start
        self.refine_travel = refine_travel
        self.wheel_config = wheel_config
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self.last_refined: RefinedStep | None = None
        self.last_refined_lag = 0  # steps back the step of last_refined lies (background: 1)
        self.last_refined_step: StepResult | None = None  # the step last_refined aligned
        self._pending: tuple | None = None
        self._refine_counts = [0, 0]
        self._travel_counts = dict.fromkeys(_TRAVEL_COUNTS, 0)
        self.compass = compass
        self.compass_use = CompassUse.of(compass_use)
        self._heading = CompassHeading()
        self.last_compass: CompassReading | None = None

    def reset(self, goal_xy, start_pose=(0.0, 0.0, 0.0), t: float = 0.0) -> None:
        super().reset(goal_xy, start_pose, t)
        self._last = None
        if self._pending is not None:
            self.refiner.discard()
            self._pending = None
        self.last_refined, self.last_refined_lag, self.last_refined_step = None, 0, None
        self._refine_counts = [0, 0]  # accepted, rejected (failure check) in this episode
        self._travel_counts = dict.fromkeys(_TRAVEL_COUNTS, 0)
        self._heading.reset()
        self.last_compass = None
        # The start frame is read at the first update (reset has no frame): its heading is the
        # start pose's, known exactly.
        self._compass_start: float | None = float(as_pose("start_pose", start_pose)[2])

    def vo_prediction(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self._last

    def health(self) -> dict[str, dict]:
        out = super().health()
        if self.refiner is not None:
            out["refine"] = {"accepted": self._refine_counts[0], "rejected": self._refine_counts[1], "late": 0}
            if self.refine_travel:
                out["refine"]["travel"] = dict(self._travel_counts)
        return out

    def _refine(self, step: StepResult, prev_obs: Observation, vo: tuple[np.ndarray, np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray] | None:
        """The aligned increment and covariance of this step, or None when the alignment is not
        possible or its failure check fires."""
        if self.refiner is None or not self.refiner.applies(self.front_end.last_modalities):
            return None
        gyro_yaw = integrated_gyro_yaw(step, self._est.state().gyro_bias)
        travel = self.alignment_travel(step)
        r = self.refiner.refine(step, prev_obs, self.front_end.last_modalities, vo[0], vo[1], gyro_yaw, travel)
        return self._took(r, step, lag=0, travel=travel)

    def alignment_travel(self, step: StepResult) -> tuple[float, float] | None:
        """The wheels' travel the alignment of `step` is given: (length m, std m) with
        `refine_travel` (`sims.localization.refined.wheel_travel`, None where the step has none),
        None without."""
        return wheel_travel(step, self.wheel_config) if self.refine_travel else None

    def _took(self, r: RefinedStep, step: StepResult, lag: int,
              travel: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray] | None:
        """Record the alignment `r` of `step` (`lag` steps back; `travel`: the wheels' travel it
        was given, None if none) and return its increment and covariance if it passed its check."""
        self.last_refined, self.last_refined_lag, self.last_refined_step = r, lag, step
        self._refine_counts[0 if r.ok else 1] += 1
        if travel is not None:
            c = self._travel_counts
            c["given"] += 1
            c["overruled"] += int(r.diagnostics.get("travel_overruled", 0.0) > 0.0)
            c["switched"] += int(r.diagnostics.get("travel_switched", 0.0) > 0.0)
            c["refused"] += int(r.reason == "travel disagrees")
        return (r.increment, r.cov) if r.ok else None

    @property
    def background(self) -> bool:
        """Whether the refinement runs in the background (a `BackgroundRefiner`): each step's
        alignment is fused at the next update, one step late."""
        return bool(getattr(self.refiner, "background", False))

    def _submit(self, step: StepResult, prev_obs: Observation, vo: tuple[np.ndarray, np.ndarray],
                depth_only: bool) -> None:
        mods = self.front_end.last_modalities
        gyro_yaw = integrated_gyro_yaw(step, self._est.state().gyro_bias)
        travel = self.alignment_travel(step)
        self.refiner.submit(step, prev_obs, mods, vo[0], vo[1], gyro_yaw, travel)
        self._pending = (step, prev_obs, vo, depth_only, mods, travel)

    def _fuse_pending(self) -> None:
        """The background alignment of the step before, fused with that step's stamps (a late
        measurement: the estimator replays from there)."""
        if self._pending is None:
            return
        step, prev_obs, vo, depth_only, mods, travel = self._pending
        self._pending = None
        refined = self._took(self.refiner.result(), step, lag=1, travel=travel)
        self._fuse_vo(step, prev_obs, vo, depth_only, refined, mods)

    def flush(self) -> None:
        """Fuse the background alignment still in flight, if any (at the end of an episode: the
        last step's alignment would otherwise wait for an update that never comes)."""
        self.last_refined, self.last_refined_lag, self.last_refined_step = None, 0, None
        if self._pending is not None:
            with self._est.batch():
                self._fuse_pending()

    def update(self, step: StepResult, prev_obs: Observation) -> None:
        with self._est.batch():  # the step's readings processed once
            self._update(step, prev_obs)
        if self.compass is not None and self.compass_use is not CompassUse.OFF:
            self._add_compass(step, prev_obs)

    def _add_compass(self, step: StepResult, prev_obs: Observation) -> None:
        """The compass's heading of this step's frame, against the estimate the step's other
        readings left (which settles the offset and picks the quarter turn); on the first step
        the start frame's reading counts towards the offset first."""
        self.last_compass = None
        mods = self.front_end.last_modalities
        start, self._compass_start = self._compass_start, None
        if "rgb" not in mods or (self.compass_use is CompassUse.NO_DEPTH and "depth" in mods):
            return  # RGB absent or the same frame again; or depth there and not asked for
        if start is not None and prev_obs.rgb.size:
            self._heading.heading(self.compass.read(prev_obs.rgb), start, 0.0)
        self.last_compass = reading = self.compass.read(step.obs.rgb)
        st = self._est.state()
        h = self._heading.heading(reading, float(st.pose[2]), float(st.cov[2, 2]))
        if h is not None:
            self._est.add_heading(float(step.t1), h[0], h[1], source="compass")

    def _vo(self, step: StepResult, prev_obs: Observation) -> tuple[tuple[np.ndarray, np.ndarray] | None, bool]:
        """The VOT's increment of the step, the start of its alignment, and whether it saw depth
        alone: it does when `depth_start` and the refiner will align an RGB-D pair; otherwise it
        sees every modality present."""
        fe = self.front_end
        if self.depth_start and self.refiner is not None:
            mods = fe.present_modalities(step, prev_obs)
            if "rgb" in mods and "depth" in mods and self.refiner.applies(mods):
                return fe.predict(step, prev_obs, action_only=False, only=("depth",), present=mods), True
            return fe.predict(step, prev_obs, action_only=False, present=mods), False
        return fe.predict(step, prev_obs, action_only=False), False

    def _update(self, step: StepResult, prev_obs: Observation) -> None:
        self.last_refined, self.last_refined_lag, self.last_refined_step = None, 0, None
        self._add_imu(step)
        self._fuse_pending()
        vo, depth_only = self._vo(step, prev_obs)
        self._last = vo
        if vo is not None and step.t1 > step.t0 and all(math.isfinite(v) for v in vo[0]):
            if self.background and self.refiner.applies(self.front_end.last_modalities):
                self._submit(step, prev_obs, vo, depth_only)
            else:
                self._fuse_vo(step, prev_obs, vo, depth_only, self._refine(step, prev_obs, vo),
                              self.front_end.last_modalities)
        self._add_wheel(step)
        self._add_stationary(step)

    def _fuse_vo(self, step: StepResult, prev_obs: Observation, vo: tuple[np.ndarray, np.ndarray],
                 depth_only: bool, refined: tuple[np.ndarray, np.ndarray] | None, mods: tuple[str, ...]) -> None:
        """The step's aligned increment, or where there is none the VOT's (inflated)."""
        if refined is not None:
            self._est.add_odometry(float(step.t0), float(step.t1), refined[0], refined[1], source="vo")
            return
        if depth_only:
            # The alignment was started from the depth-only VOT and failed its check: what is
            # fused instead is the VOT on every modality, as without depth_start.
            vo = self._last = self.front_end.predict(step, prev_obs, action_only=False, present=mods)
        cov = vo[1] * np.outer(self._vo_scale, self._vo_scale)
        self._est.add_odometry(float(step.t0), float(step.t1), vo[0], cov, source="vo")

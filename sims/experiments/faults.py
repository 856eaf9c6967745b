"""Sensor faults as localization sees them: a modality can be dropped (absent), go dark (blank
frames keep arriving) or freeze (the last frame keeps arriving), for a whole episode or from a step
on. The policy's own depth map never sees a fault; only the localizer's inputs change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum
from typing import Iterable

import numpy as np

from sims.world.types import Observation, StepResult

__all__ = ["Modality", "parse_drop", "drop_inputs", "drop_inputs_obs", "darken_inputs", "dark_frame",
           "freeze_inputs", "Faults", "NO_FAULTS", "DARK_READ_NOISE"]


class Modality(str, Enum):
    """Inputs a fault can take from localization (never from the policy's mapping)."""

    RGB = "rgb"
    DEPTH = "depth"
    IMU = "imu"
    WHEEL = "wheel"


def parse_drop(text: str | Iterable[str] | None) -> frozenset[Modality]:
    """'rgb,depth' -> {RGB, DEPTH}; raises ValueError naming the unknown modality."""
    if text is None or text == "" or text == "none":
        return frozenset()
    items = text.split(",") if isinstance(text, str) else list(text)
    out = set()
    for item in items:
        item = str(item).strip().lower()
        if not item:
            continue
        try:
            out.add(Modality(item))
        except ValueError:
            choices = ", ".join(m.value for m in Modality)
            raise ValueError(f"drop: unknown modality {item!r}; choose from {choices}") from None
    return frozenset(out)


def drop_inputs_obs(obs: Observation, drop: frozenset[Modality]) -> Observation:
    """`obs` with the dropped image modalities replaced by empty (0 x 0) arrays."""
    if Modality.RGB not in drop and Modality.DEPTH not in drop:
        return obs
    rgb = obs.rgb[:0, :0] if Modality.RGB in drop else obs.rgb
    depth = obs.depth[:0, :0] if Modality.DEPTH in drop else obs.depth
    return Observation(t=obs.t, rgb=rgb, depth=depth)


def drop_inputs(step: StepResult, drop: frozenset[Modality]) -> StepResult:
    """A copy of `step` as localization sees it with the `drop`ped modalities gone: images become
    empty (0 x 0) arrays, IMU samples empty, the wheel reading NaN (which localizers skip)."""
    if not drop:
        return step
    obs = drop_inputs_obs(step.obs, drop)
    imu = step.imu
    if Modality.IMU in drop:
        imu = type(imu)(t=imu.t[:0], gyro_z=imu.gyro_z[:0], accel_xy=imu.accel_xy[:0])
    wheel = step.wheel
    if Modality.WHEEL in drop:
        wheel = type(wheel)(t0=wheel.t0, t1=wheel.t1, distance=math.nan, dyaw=math.nan)
    return replace(step, obs=obs, imu=imu, wheel=wheel)


DARK_READ_NOISE = 0.02  # std of a dark frame's read noise, in units of full scale (about 5 of 255)


def dark_frame(shape: tuple[int, ...], t: float) -> np.ndarray:
    """A black RGB frame as a camera with a covered lens delivers it: read noise about 0, clipped
    at 0, drawn from a generator seeded by the stamp `t` (s), so the same frame always looks the
    same and two frames never do."""
    rng = np.random.default_rng(int(round(float(t) * 1e6)) & 0xFFFFFFFF)
    noise = rng.normal(0.0, DARK_READ_NOISE * 255.0, size=shape)
    return np.clip(np.rint(noise), 0, 255).astype(np.uint8)


def _darken_obs(obs: Observation, dark: frozenset[Modality]) -> Observation:
    rgb = dark_frame(obs.rgb.shape, obs.t) if Modality.RGB in dark and obs.rgb.size else obs.rgb
    depth = np.zeros_like(obs.depth) if Modality.DEPTH in dark else obs.depth
    return Observation(t=obs.t, rgb=rgb, depth=depth)


def darken_inputs(step: StepResult, dark: frozenset[Modality]) -> StepResult:
    """A copy of `step` with the `dark` image modalities still delivered but blank: RGB black up to
    the read noise (`dark_frame`: a covered lens), depth all 0 (no return: a dead emitter).
    Unlike `drop_inputs` the frames arrive, so a consumer cannot tell from their shape that the
    sensor has failed. IMU and wheel are not image modalities and are left as they are."""
    if Modality.RGB not in dark and Modality.DEPTH not in dark:
        return step
    return replace(step, obs=_darken_obs(step.obs, dark))


def _freeze_obs(obs: Observation, frozen: Observation, freeze: frozenset[Modality]) -> Observation:
    rgb = frozen.rgb if Modality.RGB in freeze else obs.rgb
    depth = frozen.depth if Modality.DEPTH in freeze else obs.depth
    return Observation(t=obs.t, rgb=rgb, depth=depth)


def freeze_inputs(step: StepResult, frozen: Observation, freeze: frozenset[Modality]) -> StepResult:
    """A copy of `step` whose `freeze` image modalities repeat the frames of `frozen` (a camera
    whose driver keeps publishing its last image): fresh stamps, stale pixels."""
    if Modality.RGB not in freeze and Modality.DEPTH not in freeze:
        return step
    return replace(step, obs=_freeze_obs(step.obs, frozen, freeze))


@dataclass(frozen=True)
class Faults:
    """Which modalities fail how, and from which step (0: the whole episode).

    Applied in the order freeze, dark, drop: a frozen frame that is also dropped is absent."""

    drop: frozenset[Modality] = frozenset()
    drop_at: int = 0
    dark: frozenset[Modality] = frozenset()
    dark_at: int = 0
    freeze: frozenset[Modality] = frozenset()
    freeze_at: int = 0

    def __post_init__(self) -> None:
        for name in ("drop_at", "dark_at", "freeze_at"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        images = {Modality.RGB, Modality.DEPTH}
        for name in ("dark", "freeze"):
            if set(getattr(self, name)) - images:
                raise ValueError(f"{name}: only image modalities (rgb, depth) can be {name}, "
                                 f"got {sorted(m.value for m in getattr(self, name))}")

    def view(self, k: int, step: StepResult, prev_obs: Observation, frozen: Observation | None
             ) -> tuple[StepResult, Observation, Observation | None]:
        """What localization sees of step `k` (0-based) and of the frame before it. `frozen`
        carries the stuck frame from call to call (pass None first, then what this returns). The
        frame before the step follows the step's schedule, so the first faulty step pairs two
        faulty frames, as a drop does."""
        if self.freeze and k >= self.freeze_at:
            if frozen is None:
                frozen = prev_obs  # the last frame the camera delivered before it stuck
            step, prev_obs = freeze_inputs(step, frozen, self.freeze), _freeze_obs(prev_obs, frozen, self.freeze)
        if self.dark and k >= self.dark_at:
            step, prev_obs = darken_inputs(step, self.dark), _darken_obs(prev_obs, self.dark)
        if self.drop and k >= self.drop_at:
            step, prev_obs = drop_inputs(step, self.drop), drop_inputs_obs(prev_obs, self.drop)
        return step, prev_obs, frozen


NO_FAULTS = Faults()

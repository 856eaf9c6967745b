"""The reference localizers of the results: the true pose (ORACLE, the paper's GPS+compass row)
and dead reckoning on the action prior (BLIND). Frames as in `sims.localization.base`."""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike

from fusion import se2
from sims.localization.base import NOMINAL_MOTION, IntegratingLocalizer, as_pose
from sims.world.types import Action, Observation, StepResult

__all__ = ["OracleLocalizer", "BlindLocalizer"]


class OracleLocalizer(IntegratingLocalizer):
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
            self._true_start = as_pose("true_pose()", self._true_pose())

    def update(self, step: StepResult, prev_obs: Observation) -> None:
        if self._true_pose is not None:
            rel = se2.compose(se2.inverse(self._true_start), as_pose("true_pose()", self._true_pose()))
            self._pose = se2.compose(self._start, rel)
        else:
            self._pose = se2.compose(self._pose, as_pose("step.true_delta", step.true_delta))


class BlindLocalizer(IntegratingLocalizer):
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
        self._prior = {a: as_pose(f"motion_prior[{a.name}]", prior[a]) for a in Action}
        self._no_motion_on_collision = no_motion_on_collision

    def update(self, step: StepResult, prev_obs: Observation) -> None:
        if self._no_motion_on_collision and step.collided:
            return
        self._pose = se2.compose(self._pose, self._prior[Action(step.action)])

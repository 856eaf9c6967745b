"""A LoCoBot-like disc robot executing discrete PointNav actions kinematically.

Each action becomes a planned body-frame increment (dx, dy, dyaw) = nominal motion + actuation
noise (PyRobot LoCoBot, Habitat challenge), sampled once per action. The body follows it along a
smooth profile: the translation is a straight line in the start frame, the heading turns linearly
with the same progress s(tau) = tau - sin(2 pi tau) / (2 pi), tau in [0, 1], which starts and ends at
rest. Collisions are checked at `substeps` points of that path against the exact scene geometry;
a blocked motion stops at the last free pose (refined by bisection inside the blocked sub-step),
with no sliding along the obstacle. A turning cylinder cannot hit anything, so a blocked LEFT / RIGHT
still completes its rotation and only its small translation noise is cut short.

Poses are (x, y, yaw) in the map frame (REP-103), metres and radians. The SE(2) operations are
fusion.se2's (re-exported here as compose, relative, wrap_angle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from fusion.se2 import between as relative
from fusion.se2 import compose, wrap_angle
from sims.world.config import ActuationNoiseConfig, MotionNoise, RobotConfig
from sims.world.types import Action


def progress(tau: np.ndarray) -> np.ndarray:
    """Fraction s(tau) of an action's motion done at normalised time tau in [0, 1] (rest at both ends)."""
    tau = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return tau - np.sin(2.0 * np.pi * tau) / (2.0 * np.pi)


def nominal_delta(action: Action, config: RobotConfig) -> np.ndarray:
    """Noise-free body-frame increment (dx, dy, dyaw) of `action`."""
    action = Action(action)
    if action is Action.FORWARD:
        return np.array([config.forward_step, 0.0, 0.0])
    if action is Action.LEFT:
        return np.array([0.0, 0.0, config.turn_step])
    if action is Action.RIGHT:
        return np.array([0.0, 0.0, -config.turn_step])
    return np.zeros(3)


class ActuationNoise:
    """The PyRobot LoCoBot actuation noise as in habitat-sim's `pyrobot_noisy_controls`.

    A sample is multiplier * (truncated normal per component, mean and *variance* from the config,
    truncated at +-truncation_sigma standard deviations), times the sign of the command (zero counts
    as positive). Habitat's extra lower bound at -0.95 x the commanded amount is never active for
    these step sizes (it lies beyond 3 sigma) and is left out.
    """

    def __init__(self, config: ActuationNoiseConfig) -> None:
        self.config = config

    def _model(self, action: Action) -> MotionNoise:
        return self.config.forward if action is Action.FORWARD else self.config.turn

    def _truncated_normal(self, mean: np.ndarray, var: np.ndarray, size: int,
                          rng: np.random.Generator) -> np.ndarray:
        std = np.sqrt(var)
        k = self.config.truncation_sigma
        z = rng.standard_normal((size, len(mean)))
        bad = np.abs(z) > k
        # rejection keeps the draw exact; at 3 sigma only 0.27% of draws are redrawn
        while bad.any():
            z[bad] = rng.standard_normal(int(bad.sum()))
            bad = np.abs(z) > k
        return mean + std * z

    def sample(self, action: Action, rng: np.random.Generator, size: int | None = None) -> np.ndarray:
        """Body-frame noise (dx, dy, dyaw) added to the nominal motion of `action`, REP-103.

        Returns shape (3,) or (size, 3). STOP, and every action with the noise disabled, gives zeros.
        Habitat's lateral axis points right, so its lateral sample enters as -dy.
        """
        action = Action(action)
        n = 1 if size is None else int(size)
        out = np.zeros((n, 3))
        if self.config.enabled and action is not Action.STOP:
            m = self._model(action)
            trans = self._truncated_normal(np.array(m.translation_mean), np.array(m.translation_var), n, rng)
            yaw = self._truncated_normal(np.array([m.yaw_mean]), np.array([m.yaw_var]), n, rng)[:, 0]
            yaw_sign = -1.0 if action is Action.RIGHT else 1.0
            mult = self.config.multiplier
            out[:, 0] = mult * trans[:, 0]
            out[:, 1] = -mult * trans[:, 1]
            out[:, 2] = mult * yaw * yaw_sign
        return out[0] if size is None else out


@dataclass
class Motion:
    """One executed action. `planned` is the increment the actuators aimed at (noise included),
    `true_delta` the one achieved; `tau_stop` the normalised time at which the translation stopped
    (1.0 when not blocked); `yaw_follows_stop` says whether the rotation stopped with it."""

    action: Action
    start: np.ndarray
    planned: np.ndarray
    tau_stop: float
    yaw_follows_stop: bool
    collided: bool

    def poses_at(self, tau: np.ndarray) -> np.ndarray:
        """World poses (N, 3) at normalised times `tau` (N,) in [0, 1] through the action."""
        tau = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
        s_xy = progress(np.minimum(tau, self.tau_stop))
        s_yaw = progress(np.minimum(tau, self.tau_stop)) if self.yaw_follows_stop else progress(tau)
        local = np.stack([s_xy * self.planned[0], s_xy * self.planned[1], s_yaw * self.planned[2]], axis=-1)
        return compose(np.broadcast_to(self.start, local.shape), local)

    @property
    def end(self) -> np.ndarray:
        return self.poses_at(np.array([1.0]))[0]

    @property
    def true_delta(self) -> np.ndarray:
        return relative(self.start, self.end)


class Robot:
    """Kinematic disc robot: holds its true pose and moves it through collision-checked sub-steps."""

    def __init__(self, config: RobotConfig, actuation: ActuationNoiseConfig) -> None:
        self.config = config
        self.noise = ActuationNoise(actuation)
        self.pose = np.zeros(3)

    def reset(self, pose: tuple[float, float, float] | np.ndarray) -> None:
        """Place the robot at `pose` (x, y, yaw) without any motion."""
        p = np.asarray(pose, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pose must be three finite numbers (x, y, yaw), got {pose!r}")
        self.pose = np.array([p[0], p[1], wrap_angle(p[2])])

    def step(self, action: Action, rng: np.random.Generator,
             is_free: Callable[[np.ndarray], np.ndarray]) -> Motion:
        """Execute `action` with noise drawn from `rng`; `is_free(xy (N, 2)) -> (N,) bool` tells
        which robot centre positions do not collide. Updates `self.pose` and returns the motion."""
        action = Action(action)
        planned = nominal_delta(action, self.config) + self.noise.sample(action, rng)
        motion = Motion(action, self.pose.copy(), planned, 1.0,
                        yaw_follows_stop=action is Action.FORWARD, collided=False)
        if action is not Action.STOP and np.hypot(planned[0], planned[1]) > 0.0:
            k = self.config.substeps
            taus = np.arange(1, k + 1) / k
            free = is_free(motion.poses_at(taus)[:, :2])
            if not free.all():
                first = int(np.argmin(free))
                lo = taus[first - 1] if first > 0 else 0.0
                hi = taus[first]
                if lo == 0.0 and not is_free(self.pose[None, :2])[0]:
                    hi = 0.0  # starting in contact: nothing along this path is free
                for _ in range(self.config.collision_refine_iters if hi > 0.0 else 0):
                    mid = 0.5 * (lo + hi)
                    if is_free(motion.poses_at(np.array([mid]))[:, :2])[0]:
                        lo = mid
                    else:
                        hi = mid
                motion.tau_stop = float(lo)
                motion.collided = True
        self.pose = motion.end
        return motion

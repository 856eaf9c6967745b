"""A Gymnasium environment over `PointNavEnv`, for training navigation policies.

    import gymnasium as gym
    import sims.gym_env  # registers "sims/PointNav-v0"
    env = gym.make("sims/PointNav-v0", split="train", localization="fused")

Actions: `Discrete(4)`, Habitat's numbering (0 STOP, 1 FORWARD 0.25 m, 2 LEFT +30 deg, 3 RIGHT
-30 deg). Observations: a `Dict` of
- "rgb": (H, W, 3) uint8;
- "depth": (H, W, 1) float32 metres, 0 where the sensor has no return;
- "pointgoal": (2,) float32, the goal (x forward, y left; metres) in the robot's body frame, as the
  chosen localization estimates it: `oracle` gives the true goal (Habitat's PointGoal with GPS and
  compass), any other mode the estimate it keeps from the robot's own sensors.
Episodes are drawn from the split's scenes (Habitat's episode distribution, `sims.nav.episodes`)
with the generator that `reset(seed=...)` seeds. The reward is Habitat's PointNav reward: the
decrease of the geodesic distance to the goal, minus 0.01 a step, plus 2.5 on success. An episode
terminates on STOP and is truncated after `max_steps`. `info` holds the Habitat measures at the end
(success, spl, soft_spl, distance_to_goal) and the true distance each step.

Needs the `gym` extra: pip install '.[gym]'.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError("sims.gym_env needs Gymnasium: pip install '.[gym]' (or: pip install gymnasium)") from err

from fusion import se2
from sims.localization import LocalizationMode, LocalizerSpec, build_localizer
from sims.nav.episodes import sample_episode
from sims.nav.geodesic import GeodesicField
from sims.nav.measures import MAX_EPISODE_STEPS, SUCCESS_DISTANCE, TrajectoryRecorder, episode_metrics
from sims.world.config import SimConfig
from sims.world.env import PointNavEnv
from sims.world.scene import scene_geometry, scene_seeds
from sims.world.types import Action, Episode, Split

__all__ = ["PointNavGymEnv", "ENV_ID", "SLACK_REWARD", "SUCCESS_REWARD"]

ENV_ID = "sims/PointNav-v0"
SLACK_REWARD = -0.01  # per step (Habitat's PointNav default)
SUCCESS_REWARD = 2.5
GOAL_BOUND = 1000.0  # m; far beyond any scene, so the box never clips a real goal


class PointNavGymEnv(gymnasium.Env):
    """PointGoal navigation in the PyBullet world (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, split: Split | str = Split.TRAIN,
                 localization: LocalizationMode | str = LocalizationMode.ORACLE,
                 sim_config: SimConfig | None = None, max_steps: int = MAX_EPISODE_STEPS,
                 backend: str = "ekf", checkpoint: str | None = None,
                 render_mode: str | None = None) -> None:
        try:
            self.split = Split(split)
        except ValueError:
            raise ValueError(f"split must be one of {[s.value for s in Split]}, got {split!r}") from None
        try:
            self.localizer_spec = LocalizerSpec(LocalizationMode(localization), backend, checkpoint)
        except ValueError as err:
            raise ValueError(f"localization/backend: {err}") from None
        if not 1 <= int(max_steps) <= MAX_EPISODE_STEPS:
            raise ValueError(f"max_steps must be in 1..{MAX_EPISODE_STEPS}, got {max_steps}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self.sim = PointNavEnv(sim_config)
        cam = self.sim.camera
        h, w = cam.height, cam.width
        self.action_space = spaces.Discrete(len(Action))
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": spaces.Box(0.0, float(cam.far), (h, w, 1), np.float32),
            "pointgoal": spaces.Box(-GOAL_BOUND, GOAL_BOUND, (2,), np.float32),
        })
        self._seeds = scene_seeds(self.split)
        self._localizer = None
        self._episode: Episode | None = None
        self._obs = None
        self._field: GeodesicField | None = None
        self._recorder: TrajectoryRecorder | None = None
        self._distance = 0.0
        self._steps = 0
        self._episodes = 0

    def _sample_episode(self) -> Episode:
        cfg = self.sim.config
        while True:
            scene_seed = int(self._seeds[int(self.np_random.integers(len(self._seeds)))])
            inflated = scene_geometry(scene_seed, cfg)[2]
            try:
                return sample_episode(inflated, self.np_random, episode_id=self._episodes,
                                      split=self.split, scene_seed=scene_seed)
            except ValueError:
                continue  # a scene without a valid start/goal pair: draw another

    def _observation(self) -> dict[str, np.ndarray]:
        obs = self._obs
        # fresh arrays every call: a user may keep and modify what an earlier call returned
        return {"rgb": np.array(obs.rgb, dtype=np.uint8, copy=True),
                "depth": np.array(obs.depth, dtype=np.float32, copy=True)[..., None],
                "pointgoal": np.array(self._localizer.goal(), dtype=np.float32, copy=True)}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start a new episode: `options={"episode": Episode}` replays a given one."""
        super().reset(seed=seed)
        episode = (options or {}).get("episode")
        if episode is None:
            episode = self._sample_episode()
        elif not isinstance(episode, Episode):
            raise ValueError(f"options['episode'] must be a sims Episode, got {type(episode).__name__}")
        self._episodes += 1
        self._episode = episode
        self._obs = self.sim.reset(episode, seed=int(self.np_random.integers(2**62)))
        start = np.asarray(episode.start, dtype=float)
        self._localizer = build_localizer(self.localizer_spec, self.sim)
        self._localizer.reset(se2.inverse_transform_point(start, episode.goal))
        self._field = GeodesicField(self.sim.scene.inflated, episode.goal)
        self._distance = self._field(start[:2])
        self._recorder = TrajectoryRecorder(start[:2], self._distance, shortest_path_length=episode.geodesic_distance)
        self._steps = 0
        return self._observation(), {"episode_id": episode.episode_id, "scene_seed": episode.scene_seed,
                                     "distance_to_goal": self._distance}

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..{len(Action) - 1}, got {action!r}")
        act = Action(int(action))
        prev = self._obs
        result = self.sim.step(act)
        self._steps += 1
        pose = self.sim.true_pose
        distance = self._field(pose[:2])
        stop = act is Action.STOP
        self._recorder.add_step(pose[:2], distance, result.collided, stop)
        if not stop:
            self._localizer.update(result, prev)
            self._obs = result.obs
        reward = (self._distance - distance) + SLACK_REWARD
        self._distance = distance
        success = stop and distance < SUCCESS_DISTANCE
        if success:
            reward += SUCCESS_REWARD
        terminated = stop
        truncated = not terminated and self._steps >= self.max_steps
        info: dict[str, Any] = {"distance_to_goal": distance, "collided": bool(result.collided)}
        if terminated or truncated:
            m = episode_metrics(self._recorder.record(), max_steps=self.max_steps)
            info.update(success=m.success, spl=m.spl, soft_spl=m.soft_spl, path_length=m.path_length)
            self._episode = None
        return self._observation(), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The current RGB frame (render_mode 'rgb_array'), else None."""
        if self.render_mode != "rgb_array" or self._obs is None:
            return None
        return np.array(self._obs.rgb, dtype=np.uint8, copy=True)

    def close(self) -> None:
        self.sim.close()


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point=PointNavGymEnv, max_episode_steps=None)

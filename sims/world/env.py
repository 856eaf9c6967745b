"""`PointNavEnv`: one robot in one procedural scene, stepping discrete actions and reading sensors.

Each environment owns one pybullet DIRECT client. The scene is rebuilt only when an episode asks for
another scene seed. Time starts at 0.0 on reset and advances by `robot.step_duration` seconds per
step (STOP included). All poses are (x, y, yaw) in the scene's map frame, REP-103.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from sims.world.config import SimConfig
from sims.world.robot import Motion, Robot, relative
from sims.world.scene import Scene
from sims.world.sensors import DepthNoise, Imu, RgbdCamera, RgbNoise, WheelEncoders
from sims.world.types import Action, CameraIntrinsics, Episode, Observation, Split, StepResult


class _Stream(IntEnum):
    """Independent random streams of one episode (one per noise source)."""

    ACTUATION = 0
    RGB = 1
    DEPTH = 2
    IMU = 3
    WHEEL = 4



# pybullet never frees loaded textures and user meshes (about 1 MB a scene), so the client is
# replaced by a fresh one after this many scene builds.
_SCENES_PER_CLIENT = 16


def episode_seed(episode: Episode) -> int:
    """Default noise seed of an episode, a function of its split, scene and id only."""
    seq = np.random.SeedSequence([Split(episode.split).code, episode.scene_seed, episode.episode_id])
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


class PointNavEnv:
    """PointGoal navigation world: `reset(episode)` then `step(action)` until done.

    Not thread-safe; one environment per process or thread. It holds one pybullet DIRECT client at a
    time (replaced by a fresh one every few scene builds, see _SCENES_PER_CLIENT). Use it as a
    context manager or call `close()` to release the client.
    """

    def __init__(self, config: SimConfig | None = None) -> None:
        self._config = config or SimConfig()
        self._client = None
        self._connect()
        self._rgb_noise = RgbNoise(self._config.rgb_noise)
        self._depth_noise = DepthNoise(self._config.depth_noise, self._config.camera.near,
                                       self._config.camera.far)
        self._imu = Imu(self._config.imu)
        self._wheels = WheelEncoders(self._config.wheel)
        self._robot = Robot(self._config.robot, self._config.actuation)
        self._scene: Scene | None = None
        self._body: int | None = None
        self._episode: Episode | None = None
        self._rngs: list[np.random.Generator] = []
        self._t = 0.0
        n = self._config.imu_samples_per_step
        self._imu_taus = np.arange(n + 1) / n

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> SimConfig:
        return self._config

    @property
    def camera(self) -> CameraIntrinsics:
        return self._camera.intrinsics

    @property
    def scene(self) -> Scene:
        if self._scene is None:
            raise RuntimeError("no scene loaded yet: call reset(episode) first")
        return self._scene

    @property
    def episode(self) -> Episode | None:
        return self._episode

    @property
    def true_pose(self) -> np.ndarray:
        """The robot's true pose (x, y, yaw), a copy."""
        return self._robot.pose.copy()

    @property
    def t(self) -> float:
        """Simulation time in seconds since the last reset."""
        return self._t

    # ------------------------------------------------------------------ episode control
    def load_scene(self, scene_seed: int) -> Scene:
        """Make `scene_seed` the current scene (no-op if it already is)."""
        if self._scene is not None and self._scene.seed == scene_seed:
            return self._scene
        import pybullet as p

        if self._client is None:
            raise RuntimeError("the environment is closed")
        self._scene = None
        if self._scenes_built >= _SCENES_PER_CLIENT:
            self._client.disconnect()
            self._connect()
        self._client.resetSimulation()
        self._scene = Scene.build(self._client, scene_seed, self._config)
        self._scenes_built += 1
        self._camera.set_light(self._scene.plan.light_direction)
        # a collision-only body for the robot, for users' pybullet queries; invisible to the camera
        r = self._config.robot
        shape = self._client.createCollisionShape(p.GEOM_CYLINDER, radius=r.radius, height=r.height)
        self._body = self._client.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                                  basePosition=[0.0, 0.0, r.height / 2.0])
        return self._scene

    def reset(self, episode: Episode, seed: int | None = None) -> Observation:
        """Start `episode`: load its scene, place the robot at its start, t = 0.

        `seed` fixes every noise stream of the episode; None derives it from the episode, so the
        same episode replays identically.
        """
        if not isinstance(episode, Episode):
            raise ValueError(f"episode must be a sims.world.types.Episode, got {type(episode).__name__}")
        scene = self.load_scene(int(episode.scene_seed))
        start = np.asarray(episode.start, dtype=np.float64)
        if not scene.plan.is_free(start[None, :2], self._config.robot.radius)[0]:
            raise ValueError(f"episode.start {tuple(episode.start)} collides with the scene "
                             f"(scene {episode.scene_seed}, episode {episode.episode_id})")
        self._episode = episode
        root = np.random.SeedSequence(episode_seed(episode) if seed is None else int(seed))
        self._rngs = [np.random.default_rng(s) for s in root.spawn(len(_Stream))]
        self._imu.reset(self._rngs[_Stream.IMU])
        self._wheels.reset(self._rngs[_Stream.WHEEL])
        self._robot.reset(start)
        self._sync_body()
        self._t = 0.0
        return self._observe()

    def step(self, action: Action) -> StepResult:
        """Execute `action` for one step duration and read every sensor."""
        if self._episode is None:
            raise RuntimeError("call reset(episode) before step()")
        try:
            action = Action(action)
        except ValueError:
            raise ValueError(f"action must be one of {[a.name for a in Action]}, got {action!r}") from None
        scene = self.scene
        radius = self._config.robot.radius
        motion: Motion = self._robot.step(action, self._rngs[_Stream.ACTUATION],
                                          lambda xy: scene.plan.is_free(xy, radius))
        self._sync_body()
        t0 = self._t
        t1 = t0 + self._config.robot.step_duration
        dt = self._config.robot.step_duration / (len(self._imu_taus) - 1)
        imu = self._imu.sample(t0, dt, motion.poses_at(self._imu_taus), self._rngs[_Stream.IMU])
        wheel = self._wheels.read(t0, t1, motion.planned, self._rngs[_Stream.WHEEL])
        self._t = t1
        obs = self._observe()
        info = {"planned_delta": motion.planned.copy(), "tau_stop": motion.tau_stop,
                "true_pose": self._robot.pose.copy()}
        return StepResult(obs=obs, t0=t0, t1=t1, action=action, collided=motion.collided,
                          true_delta=relative(motion.start, self._robot.pose), imu=imu,
                          wheel=wheel, info=info)

    def render_rgbd(self, pose: np.ndarray | tuple[float, float, float],
                    noisy: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(rgb, depth) seen from `pose` in the current scene, noise-free unless `noisy` (then the
        episode's noise streams are used, and advanced)."""
        self.scene  # raises if nothing is loaded
        rgb, depth = self._camera.render(np.asarray(pose, dtype=np.float64))
        if noisy:
            if not self._rngs:
                raise RuntimeError("noisy rendering needs the noise streams of reset(episode)")
            rgb = self._rgb_noise.apply(rgb, self._rngs[_Stream.RGB])
            depth = self._depth_noise.apply(depth, self._rngs[_Stream.DEPTH])
        return rgb, depth

    def close(self) -> None:
        """Release the pybullet client (idempotent)."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None
            self._scene = None

    def __enter__(self) -> PointNavEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ internals
    def _connect(self) -> None:
        import pybullet as p
        from pybullet_utils import bullet_client

        self._client = bullet_client.BulletClient(connection_mode=p.DIRECT)
        self._camera = RgbdCamera(self._client, self._config.camera)
        self._scenes_built = 0

    def _observe(self) -> Observation:
        if not self._config.render:
            return Observation(t=self._t, rgb=np.zeros((0, 0, 3), np.uint8), depth=np.zeros((0, 0), np.float32))
        rgb, depth = self.render_rgbd(self._robot.pose, noisy=True)
        return Observation(t=self._t, rgb=rgb, depth=depth)

    def _sync_body(self) -> None:
        if self._body is not None:
            x, y, yaw = self._robot.pose
            self._client.resetBasePositionAndOrientation(
                self._body, [x, y, self._config.robot.height / 2.0],
                self._client.getQuaternionFromEuler([0.0, 0.0, yaw]))

"""The PyBullet PointGoal world: procedural scenes, a noisy LoCoBot-like robot and its sensors.

pybullet is imported only when an environment or a scene is built, so geometry, grids and episode
lists work without it.
"""

from sims.config import (
    ActuationNoiseConfig,
    CameraConfig,
    DepthNoiseConfig,
    ImuConfig,
    MotionNoise,
    RgbNoiseConfig,
    RobotConfig,
    SceneConfig,
    SimConfig,
    WheelConfig,
)
from sims.env import PointNavEnv, episode_seed
from sims.episodes import (
    episode_list,
    geodesic_distance,
    geodesic_distance_map,
    keep_probability,
    largest_component,
    load_episodes,
    sample_distance_map,
    sample_episode,
    save_episodes,
)
from sims.executor import Executor, ExecutorUnavailable, run_unordered
from sims.robot import ActuationNoise, Motion, Robot, compose, nominal_delta, relative, wrap_angle
from sims.scene import (
    FloorPlan,
    Furniture,
    FurnitureKind,
    Scene,
    generate_floor_plan,
    inflated_grid,
    occupancy_grid,
    scene_geometry,
    scene_seeds,
    split_of_seed,
)
from sims.sensors import DepthNoise, Imu, RgbdCamera, RgbNoise, WheelEncoders
from sims.textures import TextureKind, make_texture
from sims.types import (
    Action,
    CameraIntrinsics,
    Episode,
    ImuSamples,
    Observation,
    OccupancyGrid,
    Split,
    StepResult,
    WheelReading,
)

__all__ = [
    "Action", "ActuationNoise", "ActuationNoiseConfig", "CameraConfig", "CameraIntrinsics",
    "DepthNoise", "DepthNoiseConfig", "Episode", "Executor", "ExecutorUnavailable", "FloorPlan",
    "Furniture", "FurnitureKind", "Imu",
    "ImuConfig", "ImuSamples", "Motion", "MotionNoise", "Observation", "OccupancyGrid", "PointNavEnv",
    "RgbNoise", "RgbNoiseConfig", "RgbdCamera", "Robot", "RobotConfig", "Scene", "SceneConfig",
    "SimConfig", "Split", "StepResult", "TextureKind", "WheelConfig", "WheelEncoders", "WheelReading",
    "compose", "episode_list", "episode_seed", "generate_floor_plan", "geodesic_distance",
    "geodesic_distance_map", "inflated_grid", "keep_probability", "largest_component",
    "load_episodes", "make_texture", "nominal_delta", "occupancy_grid", "relative",
    "run_unordered", "sample_distance_map", "sample_episode", "save_episodes", "scene_geometry",
    "scene_seeds", "split_of_seed", "wrap_angle",
]

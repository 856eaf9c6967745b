"""The PyBullet PointGoal world: procedural scenes, a noisy LoCoBot-like robot and its sensors,
navigation, localization, VO data collection and the experiments.

Sub-packages, each importing only those after it: `experiments` (faults, episode runner,
`sims/run.py`, the modality-drop table) -> `localization`, `nav`, `data` -> `world`;
`localization` and `nav` never import each other. `sims.executor` (local pool or Ray) is a leaf
that `data` and `experiments` share. pybullet is imported only when an environment or a scene is
built, so geometry, grids and episode lists work without it.
"""

from sims.world.config import (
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
from sims.nav.episodes import (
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
from sims.world.env import PointNavEnv, episode_seed
from sims.world.robot import ActuationNoise, Motion, Robot, compose, nominal_delta, relative, wrap_angle
from sims.world.scene import (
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
from sims.world.sensors import DepthNoise, Imu, RgbdCamera, RgbNoise, WheelEncoders
from sims.world.textures import TextureKind, make_texture
from sims.world.types import (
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

"""Running PointGoal episodes: one episode with one localization mode is a pure function of its
inputs (`run_episode`), so a process pool gives the same results as a single process.

Frames: true poses are in the scene's map frame; estimated poses are in the episode's start frame
(the body frame at reset) and are mapped to the map frame, through the true start pose, only to
draw and score them. The policy never sees the true pose or map, except in ORACLE mode where the
localizer reads the true pose.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import ndimage

from fusion import se2
from sims.config import SimConfig
from sims.episodes import geodesic_distance_map, sample_distance_map
from sims.faults import Faults, Modality, darken_inputs, drop_inputs, freeze_inputs, parse_drop
from sims.localization import LocalizationMode, Localizer, make_localizer
from sims.measures import MAX_EPISODE_STEPS, EpisodeMetrics, TrajectoryRecorder, episode_metrics
from sims.policy import MapPlanPolicy, PolicyConfig
from sims.types import Action, Episode, Observation, OccupancyGrid

__all__ = ["Modality", "parse_drop", "EpisodeResult", "cached_front_end", "run_episode", "drop_inputs",
           "darken_inputs", "freeze_inputs", "Faults", "GeodesicField"]


class GeodesicField:
    """Geodesic distance to one goal over an inflated grid, defined everywhere: a point inside an
    obstacle or outside the navigable area takes the value of the nearest reachable cell plus the
    straight distance to it (so d_g stays finite when the robot ends against a wall)."""

    def __init__(self, grid: OccupancyGrid, goal_xy: tuple[float, float]) -> None:
        self.grid = grid
        self.dist = geodesic_distance_map(grid, goal_xy)
        finite = np.isfinite(self.dist)
        self._nearest = ndimage.distance_transform_edt(~finite, return_distances=False, return_indices=True)

    def __call__(self, xy) -> float:
        d = sample_distance_map(self.grid, self.dist, (float(xy[0]), float(xy[1])))
        if math.isfinite(d):
            return d
        rows, cols = self.dist.shape
        r, c = self.grid.world_to_cell(float(xy[0]), float(xy[1]))
        r, c = min(max(r, 0), rows - 1), min(max(c, 0), cols - 1)
        nr, nc = int(self._nearest[0][r, c]), int(self._nearest[1][r, c])
        cx, cy = self.grid.cell_to_world(nr, nc)
        return float(self.dist[nr, nc]) + math.hypot(float(xy[0]) - cx, float(xy[1]) - cy)

    def shortest_path(self, start_xy, max_len: int = 5000) -> np.ndarray:
        """(K, 2) world points from start down the distance field to the goal (8-connected)."""
        d = self.dist
        r, c = self.grid.world_to_cell(float(start_xy[0]), float(start_xy[1]))
        rows, cols = d.shape
        path = [self.grid.cell_to_world(r, c)]
        for _ in range(max_len):
            best = (d[r, c], r, c)
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < rows and 0 <= cc < cols and d[rr, cc] < best[0]:
                        best = (d[rr, cc], rr, cc)
            if best[1:] == (r, c):
                break
            r, c = best[1], best[2]
            path.append(self.grid.cell_to_world(r, c))
        return np.array(path)


@dataclass
class EpisodeResult:
    """Outcome of one episode in one mode: the Habitat measures, localization errors and paths.

    true_path / est_path: (N+1, 3) poses in the map frame. ate: RMSE of the estimated positions
    (m); goal_error: |estimated - true| goal in the body frame at the end (m). est_cov: (N+1, 3, 3)
    covariance of the estimate over (x, y, yaw) in the episode start frame, for localizers that
    keep one (else None). vo_cov: (N, 3, 3) the VOT's covariance per step (NaN where the step
    had no VO), for VO and FUSED (else None). health: the fusion's accepted / rejected / late counts
    per source at the end (WHEEL_IMU and FUSED; else None). shadow_paths / shadow_covs: per shadow mode, its
    (N+1, 3) map-frame path and start-frame covariances (or None), as est_path / est_cov.
    """

    episode_id: int
    scene_seed: int
    mode: str
    drop: list[str]
    metrics: EpisodeMetrics
    ate: float
    goal_error: float
    true_path: np.ndarray
    est_path: np.ndarray
    shortest_path: np.ndarray
    start: tuple[float, float, float]
    goal: tuple[float, float]
    collisions_at: list[int] = field(default_factory=list)
    est_cov: np.ndarray | None = None
    vo_cov: np.ndarray | None = None
    dark: list[str] = field(default_factory=list)
    frozen: list[str] = field(default_factory=list)
    health: dict[str, dict] | None = None
    shadow_paths: dict[str, np.ndarray] = field(default_factory=dict)
    shadow_covs: dict[str, np.ndarray | None] = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready: everything but the paths."""
        return {"episode_id": self.episode_id, "scene_seed": self.scene_seed, "mode": self.mode,
                "drop": self.drop, "dark": self.dark, "frozen": self.frozen, **asdict(self.metrics),
                "ate": self.ate, "goal_error": self.goal_error, "health": self.health}


_FRONT_ENDS: dict = {}


def cached_front_end(checkpoint=None):
    """The VOT front end of `checkpoint` (None: the shipped one), loaded once per process and
    shared by every episode this process runs (a worker, a Ray task's process)."""
    from sims.vo_localizer import VoFrontEnd

    key = None if checkpoint is None else str(checkpoint)
    if key not in _FRONT_ENDS:
        _FRONT_ENDS[key] = VoFrontEnd(checkpoint)
    return _FRONT_ENDS[key]


def _make_localizer(mode: LocalizationMode, env, backend: str = "ekf", checkpoint=None) -> Localizer:
    from sims.localization import estimator_config_for

    vo = mode in (LocalizationMode.VO, LocalizationMode.FUSED)
    return make_localizer(mode, true_pose=lambda: env.true_pose,
                          estimator_config=estimator_config_for(env.config, backend),
                          front_end=cached_front_end(checkpoint) if vo else None)


def run_episode(env, episode: Episode, mode: LocalizationMode, drop: frozenset[Modality] = frozenset(),
                policy_config: PolicyConfig | None = None, max_steps: int = MAX_EPISODE_STEPS, *,
                drop_at: int = 0, backend: str = "ekf", checkpoint=None,
                dark: frozenset[Modality] = frozenset(), dark_at: int = 0,
                freeze: frozenset[Modality] = frozenset(), freeze_at: int = 0,
                shadows: tuple[LocalizationMode, ...] = ()) -> EpisodeResult:
    """Run one episode to STOP or `max_steps` in `env` (a `PointNavEnv`) and score it.

    `drop` takes those modalities away from localization from step `drop_at` on (0: the whole
    episode); `dark` blanks those image modalities (black RGB, zero depth, still delivered) from
    step `dark_at` on; `freeze` repeats those image modalities' frame of step `freeze_at` from
    then on (a stuck camera); `backend` is the fusion backend of WHEEL_IMU and FUSED; `checkpoint` the
    VOT of VO and FUSED (None: the shipped one). The policy's own depth map never loses anything.

    `shadows`: further localization modes fed the very same inputs every step without steering
    the robot, to compare estimators on identical data (their paths land in `shadow_paths`)."""
    faults = Faults(frozenset(drop), drop_at, frozenset(dark), dark_at, frozenset(freeze), freeze_at)
    obs = env.reset(episode)
    start = np.asarray(episode.start, dtype=float)
    goal_start = se2.inverse_transform_point(start, episode.goal)  # the PointGoal reading at reset
    localizer = _make_localizer(mode, env, backend, checkpoint)
    localizer.reset(goal_start)
    shadow = {}
    for m in shadows:
        shadow[m.value] = _make_localizer(m, env, backend, checkpoint)
        shadow[m.value].reset(goal_start)
    shadow_paths = {k: [se2.compose(start, loc.pose())] for k, loc in shadow.items()}
    shadow_covs = {k: [loc.covariance()] for k, loc in shadow.items()}
    policy = MapPlanPolicy(env.camera, policy_config)
    policy.reset(goal_start)
    field_ = GeodesicField(env.scene.inflated, episode.goal)
    recorder = TrajectoryRecorder(start[:2], field_(start[:2]), shortest_path_length=episode.geodesic_distance)
    true_path, est_path = [start.copy()], [se2.compose(start, localizer.pose())]
    covs = [localizer.covariance()]
    vo_covs = []
    vo_mode = mode in (LocalizationMode.VO, LocalizationMode.FUSED)
    frozen: Observation | None = None
    collided = False
    collisions_at = []
    for k in range(max_steps):
        action = policy.act(obs, localizer.pose(), localizer.goal(), collided)
        step = env.step(action)
        pose = env.true_pose
        recorder.add_step(pose[:2], field_(pose[:2]), step.collided, action == Action.STOP)
        true_path.append(pose.copy())
        if action == Action.STOP:
            est_path.append(est_path[-1])
            for k_ in shadow_paths:
                shadow_paths[k_].append(shadow_paths[k_][-1])
            break
        seen_step, seen_prev, frozen = faults.view(k, step, obs, frozen)
        localizer.update(seen_step, seen_prev)
        est_path.append(se2.compose(start, localizer.pose()))
        covs.append(localizer.covariance())
        for name, loc in shadow.items():
            loc.update(seen_step, seen_prev)
            shadow_paths[name].append(se2.compose(start, loc.pose()))
            shadow_covs[name].append(loc.covariance())
        if vo_mode:
            vo = localizer.vo_prediction()
            vo_covs.append(np.full((3, 3), np.nan) if vo is None else np.asarray(vo[1], dtype=float))
        collided = step.collided
        if collided:
            collisions_at.append(k)
        obs = step.obs
    true_path, est_path = np.array(true_path), np.array(est_path)
    err = est_path[:, :2] - true_path[:, :2]

    def stack_covs(c: list) -> np.ndarray | None:  # the STOP step repeats the last covariance
        return None if c[0] is None else np.array(c + [c[-1]] * (len(est_path) - len(c)))

    goal_true = se2.inverse_transform_point(true_path[-1], episode.goal)
    goal_est = se2.inverse_transform_point(est_path[-1], episode.goal) if mode == LocalizationMode.ORACLE \
        else np.asarray(localizer.goal())
    return EpisodeResult(
        episode_id=episode.episode_id, scene_seed=episode.scene_seed, mode=mode.value,
        drop=sorted(m.value for m in drop), metrics=episode_metrics(recorder.record(), max_steps=max_steps),
        ate=float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))),
        goal_error=float(np.hypot(*(np.asarray(goal_est) - goal_true))),
        true_path=true_path, est_path=est_path, shortest_path=field_.shortest_path(start[:2]),
        start=tuple(episode.start), goal=tuple(episode.goal), collisions_at=collisions_at,
        est_cov=stack_covs(covs), vo_cov=np.array(vo_covs).reshape(-1, 3, 3) if vo_mode else None,
        health=localizer.health(), dark=sorted(m.value for m in dark), frozen=sorted(m.value for m in freeze),
        shadow_paths={k: np.array(v) for k, v in shadow_paths.items()},
        shadow_covs={k: stack_covs(v) for k, v in shadow_covs.items()})


_ENV = None
_ENV_CONFIG = None


def _process_env(config: SimConfig):
    """One environment per worker process, reused across its episodes."""
    global _ENV, _ENV_CONFIG
    if _ENV is None or _ENV_CONFIG != config:
        from sims.env import PointNavEnv

        if _ENV is not None:
            _ENV.close()
        _ENV, _ENV_CONFIG = PointNavEnv(config), config
    return _ENV


def run_task(task: tuple) -> EpisodeResult:
    """Pool entry point: (episode, mode, drop, sim_config, policy_config, max_steps, options), with
    options a dict of run_episode's keyword arguments (drop_at, dark, freeze, backend, ...)."""
    episode, mode, drop, sim_config, policy_config, max_steps, options = task
    return run_episode(_process_env(sim_config), episode, mode, drop, policy_config, max_steps, **options)

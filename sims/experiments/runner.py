"""Running PointGoal episodes: one episode with one localization mode is a pure function of its
inputs (`run_episode`), so a process pool gives the same results as a single process.

Frames: true poses are in the scene's map frame; estimated poses are in the episode's start frame
(the body frame at reset) and are mapped to the map frame, through the true start pose, only to
draw and score them. The policy never sees the true pose or map, except in ORACLE mode where the
localizer reads the true pose.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from fusion import se2
from sims.experiments.faults import NO_FAULTS, Faults, Modality, darken_inputs, drop_inputs, freeze_inputs, parse_drop
from sims.localization import LocalizationMode, LocalizerSpec, build_localizer
from sims.localization.refined import depth_at_floor
from sims.nav.geodesic import GeodesicField
from sims.nav.measures import MAX_EPISODE_STEPS, EpisodeMetrics, TrajectoryRecorder, episode_metrics
from sims.nav.policy import MapPlanPolicy, PolicyConfig
from sims.world.config import SimConfig
from sims.world.env import PointNavEnv
from sims.world.types import Action, Episode, Observation

__all__ = ["Modality", "parse_drop", "EpisodeResult", "EpisodeTask", "run_episode", "run_task", "drop_inputs",
           "darken_inputs", "freeze_inputs", "Faults", "NO_FAULTS", "GeodesicField"]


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
    refined: the steps whose geometric refinement was fused (FUSED with refinement; else empty),
    each (action, alignment mode, increment (3,), its 3x3 covariance, the true increment (3,),
    whether the depth residual reached its floor (`sims.localization.refined.depth_at_floor`)),
    for calibrating that covariance (`sims.experiments.refine_floors`). accel_scale /
    accel_scale_cov: the accelerometer's scale-factor error (2,) the fusion learned by the end, and
    its 2x2 covariance (localizers with the accelerometer; else None), for calibrating the base
    (`sims.experiments.accel_calibration`).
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
    refined: list[tuple[int, str, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    accel_scale: np.ndarray | None = None
    accel_scale_cov: np.ndarray | None = None

    def summary(self) -> dict:
        """JSON-ready: everything but the paths."""
        return {"episode_id": self.episode_id, "scene_seed": self.scene_seed, "mode": self.mode,
                "drop": self.drop, "dark": self.dark, "frozen": self.frozen, **asdict(self.metrics),
                "ate": self.ate, "goal_error": self.goal_error, "health": self.health}


def run_episode(env: PointNavEnv, episode: Episode, localizer: LocalizerSpec | LocalizationMode,
                faults: Faults = NO_FAULTS, max_steps: int = MAX_EPISODE_STEPS,
                shadows: tuple[LocalizationMode, ...] = (), *,
                policy_config: PolicyConfig | None = None) -> EpisodeResult:
    """Run one episode to STOP or `max_steps` in `env` and score it.

    `localizer` names the localization (a bare mode means its defaults: the ekf backend, the
    shipped VOT); `faults` say which modalities localization loses, sees blank or sees frozen,
    and from which step (the policy's own depth map never loses anything).

    `shadows`: further localization modes (same backend and checkpoint) fed the very same inputs
    every step without steering the robot, to compare estimators on identical data (their paths
    land in `shadow_paths`)."""
    spec = localizer if isinstance(localizer, LocalizerSpec) else LocalizerSpec(localizer)
    mode = spec.mode
    obs = env.reset(episode)
    start = np.asarray(episode.start, dtype=float)
    goal_start = se2.inverse_transform_point(start, episode.goal)  # the PointGoal reading at reset
    active = build_localizer(spec, env)
    active.reset(goal_start)
    shadow = {}
    for m in shadows:
        shadow[m.value] = build_localizer(replace(spec, mode=m), env)
        shadow[m.value].reset(goal_start)
    shadow_paths = {k: [se2.compose(start, loc.pose())] for k, loc in shadow.items()}
    shadow_covs = {k: [loc.covariance()] for k, loc in shadow.items()}
    policy = MapPlanPolicy(env.camera, policy_config)
    policy.reset(goal_start)
    field_ = GeodesicField(env.scene.inflated, episode.goal)
    recorder = TrajectoryRecorder(start[:2], field_(start[:2]), shortest_path_length=episode.geodesic_distance)
    true_path, est_path = [start.copy()], [se2.compose(start, active.pose())]
    covs = [active.covariance()]
    vo_covs = []
    vo_mode = spec.uses_vo
    frozen: Observation | None = None
    collided = False
    collisions_at = []
    refined = []
    for k in range(max_steps):
        action = policy.act(obs, active.pose(), active.goal(), collided)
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
        active.update(seen_step, seen_prev)
        record_refined(active, refined)
        est_path.append(se2.compose(start, active.pose()))
        covs.append(active.covariance())
        for name, loc in shadow.items():
            loc.update(seen_step, seen_prev)
            shadow_paths[name].append(se2.compose(start, loc.pose()))
            shadow_covs[name].append(loc.covariance())
        if vo_mode:
            vo = active.vo_prediction()
            vo_covs.append(np.full((3, 3), np.nan) if vo is None else np.asarray(vo[1], dtype=float))
        collided = step.collided
        if collided:
            collisions_at.append(k)
        obs = step.obs
    active.flush()  # a background alignment of the last step: the final goal estimate has it
    record_refined(active, refined)
    true_path, est_path = np.array(true_path), np.array(est_path)
    err = est_path[:, :2] - true_path[:, :2]

    def stack_covs(c: list) -> np.ndarray | None:  # the STOP step repeats the last covariance
        return None if c[0] is None else np.array(c + [c[-1]] * (len(est_path) - len(c)))

    goal_true = se2.inverse_transform_point(true_path[-1], episode.goal)
    goal_est = se2.inverse_transform_point(est_path[-1], episode.goal) if mode == LocalizationMode.ORACLE \
        else np.asarray(active.goal())
    scale = active.accel_scale()
    return EpisodeResult(
        episode_id=episode.episode_id, scene_seed=episode.scene_seed, mode=mode.value,
        drop=sorted(m.value for m in faults.drop), metrics=episode_metrics(recorder.record(), max_steps=max_steps),
        ate=float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))),
        goal_error=float(np.hypot(*(np.asarray(goal_est) - goal_true))),
        true_path=true_path, est_path=est_path, shortest_path=field_.shortest_path(start[:2]),
        start=tuple(episode.start), goal=tuple(episode.goal), collisions_at=collisions_at,
        est_cov=stack_covs(covs), vo_cov=np.array(vo_covs).reshape(-1, 3, 3) if vo_mode else None,
        health=active.health(), dark=sorted(m.value for m in faults.dark), frozen=sorted(m.value for m in faults.freeze),
        shadow_paths={k: np.array(v) for k, v in shadow_paths.items()},
        shadow_covs={k: stack_covs(v) for k, v in shadow_covs.items()}, refined=refined,
        accel_scale=None if scale is None else scale[0], accel_scale_cov=None if scale is None else scale[1])


def record_refined(localizer: Any, out: list) -> None:
    """Append the alignment `localizer` fused at its last update (or flush), when it passed its
    check, with the action and true increment of the step it aligned (`last_refined_step`: for a
    background alignment the step before the update's)."""
    r = getattr(localizer, "last_refined", None)
    if r is None or not r.ok:
        return
    step = localizer.last_refined_step
    out.append((int(step.action), r.mode, r.increment.copy(), r.cov.copy(), np.array(step.true_delta, float),
                depth_at_floor(r.mode, r.diagnostics)))


_ENV = None
_ENV_CONFIG = None


def _process_env(config: SimConfig):
    """One environment per worker process, reused across its episodes."""
    global _ENV, _ENV_CONFIG
    if _ENV is None or _ENV_CONFIG != config:
        if _ENV is not None:
            _ENV.close()
        _ENV, _ENV_CONFIG = PointNavEnv(config), config
    return _ENV


@dataclass(frozen=True)
class EpisodeTask:
    """One episode with one localization, as a pool worker or a Ray task receives it (picklable;
    `run_task` is a pure function of it)."""

    episode: Episode
    localizer: LocalizerSpec
    faults: Faults = NO_FAULTS
    sim_config: SimConfig = field(default_factory=SimConfig)
    policy_config: PolicyConfig | None = None
    max_steps: int = MAX_EPISODE_STEPS
    shadows: tuple[LocalizationMode, ...] = ()


def run_task(task: EpisodeTask) -> EpisodeResult:
    """Pool / Ray entry point: `task` in this process's environment."""
    return run_episode(_process_env(task.sim_config), task.episode, task.localizer, task.faults,
                       task.max_steps, task.shadows, policy_config=task.policy_config)

"""The simulated world: scenes, robot motion and collisions, camera, IMU and wheel encoders."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pybullet")

from sims.world.config import SimConfig
from sims.world.env import PointNavEnv
from sims.world.robot import ActuationNoise, compose
from sims.world.scene import generate_floor_plan, scene_geometry, scene_seeds, split_of_seed
from sims.world.types import Action, Episode, Split

SCENE = 3
SMALL = SimConfig().with_camera_size(96, 54)  # fast renders where image content does not matter


def free_pose_near_outer_wall(seed: int, distance: float, clear_ahead: float) -> tuple[float, float, float]:
    """A pose `distance` m from the inner face of the outer wall x = 0, facing it (yaw = pi), with
    nothing within `clear_ahead` m of the straight line to the wall."""
    plan, _, _ = scene_geometry(seed)
    face = plan.wall_thickness / 2.0
    x = face + distance
    for y in np.arange(0.5, plan.depth - 0.5, 0.05):
        xs = np.linspace(face + 0.01, x + 0.3, 60)
        line = np.stack([xs, np.full_like(xs, y)], axis=1)
        # only the wall ahead may come closer than `clear_ahead`
        if np.all(plan.clearance(line) >= np.minimum(clear_ahead, xs - face) - 1e-9):
            return (x, float(y), math.pi)
    raise AssertionError(f"no clear approach to the wall x = 0 in scene {seed}")


def episode_at(pose, seed: int = SCENE) -> Episode:
    return Episode(episode_id=0, split=Split.TRAIN, scene_seed=seed, start=tuple(pose),
                   goal=(pose[0] + 1.0, pose[1]), geodesic_distance=1.0)


@pytest.fixture(scope="module")
def small_env():
    with PointNavEnv(SMALL) as env:
        yield env


# ------------------------------------------------------------------ scenes


def test_scene_seed_ranges_are_disjoint() -> None:
    ranges = [set(scene_seeds(s)) for s in Split]
    assert all(not (a & b) for i, a in enumerate(ranges) for b in ranges[i + 1:])
    assert scene_seeds("val") == range(10000, 11000)
    assert split_of_seed(11500) is Split.TEST
    with pytest.raises(ValueError, match="split"):
        scene_seeds("bogus")


def test_floor_plan_is_deterministic_and_varied() -> None:
    a, b = generate_floor_plan(7), generate_floor_plan(7)
    assert a == b
    assert np.array_equal(a.boxes, b.boxes)
    c = generate_floor_plan(8)
    assert (a.width, a.depth) != (c.width, c.depth)
    for seed in range(20):
        plan = generate_floor_plan(seed)
        assert 8.0 <= plan.width <= 15.0 and 8.0 <= plan.depth <= 15.0
        assert len(plan.regions) >= 2 and plan.doors and plan.furniture
    with pytest.raises(ValueError, match="seed"):
        generate_floor_plan(-1)


def test_grids_agree_with_exact_geometry() -> None:
    plan, occ, inflated = scene_geometry(SCENE)
    radius = SimConfig().robot.radius
    rows, cols = occ.occupied.shape
    centres = np.array([occ.cell_to_world(r, c) for r in range(0, rows, 3) for c in range(0, cols, 3)])
    idx = np.array([(r, c) for r in range(0, rows, 3) for c in range(0, cols, 3)])
    clearance = plan.clearance(centres)
    free_inflated = ~inflated.occupied[idx[:, 0], idx[:, 1]]
    # a free configuration-space cell is a pose the robot can stand on, and vice versa
    assert np.all(clearance[free_inflated] >= radius)
    assert np.all(free_inflated[clearance >= radius + 1e-9])
    # a cell centre inside an obstacle is occupied in the exact grid
    assert np.all(occ.occupied[idx[:, 0], idx[:, 1]][clearance == 0.0])
    assert not inflated.occupied.flags.writeable


# ------------------------------------------------------------------ determinism


def run(env: PointNavEnv, episode: Episode, actions, seed: int):
    obs = env.reset(episode, seed=seed)
    frames, poses, imu, wheel = [obs.rgb], [env.true_pose], [], []
    depths = [obs.depth]
    for a in actions:
        r = env.step(a)
        frames.append(r.obs.rgb)
        depths.append(r.obs.depth)
        poses.append(env.true_pose)
        imu.append(r.imu.gyro_z)
        wheel.append((r.wheel.distance, r.wheel.dyaw))
    return frames, depths, np.array(poses), imu, wheel


def test_same_seed_same_trajectory_and_images() -> None:
    _, _, inflated = scene_geometry(SCENE)
    free = np.argwhere(~inflated.occupied)
    start = (*inflated.cell_to_world(*free[len(free) // 2]), 0.3)
    actions = [Action.FORWARD, Action.LEFT, Action.FORWARD, Action.RIGHT, Action.FORWARD, Action.STOP]
    with PointNavEnv(SMALL) as e1, PointNavEnv(SMALL) as e2:
        a = run(e1, episode_at(start), actions, seed=5)
        b = run(e2, episode_at(start), actions, seed=5)
        c = run(e1, episode_at(start), actions, seed=6)
    for fa, fb in zip(a[0], b[0]):
        assert fa.tobytes() == fb.tobytes()
    for da, db in zip(a[1], b[1]):
        assert da.tobytes() == db.tobytes()
    assert np.array_equal(a[2], b[2])
    assert all(np.array_equal(x, y) for x, y in zip(a[3], b[3]))
    assert a[4] == b[4]
    assert not np.array_equal(a[2], c[2])  # another seed, another noise draw


def test_reset_same_scene_keeps_bodies(small_env: PointNavEnv) -> None:
    _, _, inflated = scene_geometry(SCENE)
    free = np.argwhere(~inflated.occupied)
    small_env.reset(episode_at((*inflated.cell_to_world(*free[0]), 0.0)))
    scene = small_env.scene
    small_env.reset(episode_at((*inflated.cell_to_world(*free[-1]), 1.0)))
    assert small_env.scene is scene
    assert small_env.t == 0.0


# ------------------------------------------------------------------ motion and collisions


def test_step_timing_delta_and_stop(small_env: PointNavEnv) -> None:
    _, _, inflated = scene_geometry(SCENE)
    free = np.argwhere(~inflated.occupied)
    small_env.reset(episode_at((*inflated.cell_to_world(*free[len(free) // 3]), -0.7)))
    dt = small_env.config.robot.step_duration
    for k, action in enumerate([Action.FORWARD, Action.LEFT, Action.RIGHT, Action.STOP]):
        before = small_env.true_pose
        r = small_env.step(action)
        assert r.t0 == pytest.approx(k * dt) and r.t1 == pytest.approx((k + 1) * dt)
        assert r.obs.t == r.t1
        assert np.allclose(compose(before, r.true_delta), small_env.true_pose, atol=1e-12)
        assert len(r.imu.t) == small_env.config.imu_samples_per_step
        if action is Action.STOP:
            assert np.array_equal(before, small_env.true_pose)
            assert not r.collided
    with pytest.raises(ValueError, match="action"):
        small_env.step(7)


def test_forward_into_wall_stops_short_without_sliding() -> None:
    cfg = replace(SMALL, render=False)
    radius = cfg.robot.radius
    start = free_pose_near_outer_wall(SCENE, distance=0.45, clear_ahead=radius + 0.3)
    # approach at 40 degrees off the wall normal, so that sliding would show as motion along y
    start = (start[0], start[1], math.pi - math.radians(40.0))
    with PointNavEnv(cfg) as env:
        env.reset(episode_at(start), seed=3)
        plan = env.scene.plan
        collisions = 0
        for _ in range(8):
            before = env.true_pose
            r = env.step(Action.FORWARD)
            after = env.true_pose
            assert plan.clearance(after[None, :2])[0] >= radius  # never inside the wall
            if not r.collided:
                continue
            collisions += 1
            planned = r.info["planned_delta"]
            moved = r.true_delta[:2]
            # no sliding: the body moved along its planned direction, and only part of the way
            cross = planned[0] * moved[1] - planned[1] * moved[0]
            assert abs(cross) <= 1e-9
            assert np.linalg.norm(moved) <= np.linalg.norm(planned[:2]) + 1e-12
            assert np.dot(moved, planned[:2]) >= 0.0
            # the lateral (along-wall, y) change is at most that of this one planned step
            planned_world = compose(before, np.array([planned[0], planned[1], 0.0]))[:2] - before[:2]
            assert abs(after[1] - before[1]) <= abs(planned_world[1]) + 1e-12
            # wheels keep turning: they report the planned travel, not the blocked one
            if np.linalg.norm(moved) < 0.05:
                assert r.wheel.distance > 0.15
        assert collisions >= 3
        # stopped short of the wall face, within the collision refinement
        face = plan.wall_thickness / 2.0
        assert face + radius <= env.true_pose[0] <= face + radius + 0.03


def test_head_on_collision_keeps_lateral_coordinate() -> None:
    cfg = replace(SimConfig.noise_free(), render=False)
    start = free_pose_near_outer_wall(SCENE, distance=0.6, clear_ahead=cfg.robot.radius + 0.2)
    with PointNavEnv(cfg) as env:
        env.reset(episode_at(start))
        results = [env.step(Action.FORWARD) for _ in range(4)]
        assert [r.collided for r in results] == [False, True, True, True]
        assert env.true_pose[1] == pytest.approx(start[1], abs=1e-12)
        face = env.scene.plan.wall_thickness / 2.0
        assert env.true_pose[0] == pytest.approx(face + cfg.robot.radius, abs=0.01)


def test_actuation_noise_statistics() -> None:
    cfg = SimConfig().actuation
    noise = ActuationNoise(cfg)
    rng = np.random.default_rng(123)
    n = 40000
    k = cfg.truncation_sigma
    phi = math.exp(-k * k / 2) / math.sqrt(2 * math.pi)
    shrink = 1.0 - 2 * k * phi / math.erf(k / math.sqrt(2))  # variance factor of a +-k sigma truncation
    m2 = cfg.multiplier
    for action, model, yaw_sign in [(Action.FORWARD, cfg.forward, 1.0), (Action.LEFT, cfg.turn, 1.0),
                                    (Action.RIGHT, cfg.turn, -1.0)]:
        s = noise.sample(action, rng, size=n)
        mean = m2 * np.array([model.translation_mean[0], -model.translation_mean[1], yaw_sign * model.yaw_mean])
        var = m2**2 * shrink * np.array([*model.translation_var, model.yaw_var])
        se_mean = np.sqrt(var / n)
        se_var = var * math.sqrt(2.0 / (n - 1))
        assert np.all(np.abs(s.mean(axis=0) - mean) < 5 * se_mean), (action, s.mean(axis=0), mean)
        assert np.all(np.abs(s.var(axis=0, ddof=1) - var) < 5 * se_var), (action, s.var(axis=0), var)
        bound = m2 * k * np.sqrt(np.array([*model.translation_var, model.yaw_var]))
        assert np.all(np.abs(s - mean) <= bound + 1e-12)
    assert np.array_equal(noise.sample(Action.STOP, rng), np.zeros(3))
    off = ActuationNoise(replace(cfg, enabled=False))
    assert np.array_equal(off.sample(Action.FORWARD, rng, size=3), np.zeros((3, 3)))


# ------------------------------------------------------------------ sensors


def test_camera_intrinsics_match_the_field_of_view() -> None:
    cam = SimConfig().camera
    assert cam.vfov_deg == pytest.approx(43.03, abs=0.01)
    with PointNavEnv(SMALL) as env:
        k = env.camera
        assert (k.width, k.height) == (96, 54)
        assert 2 * math.degrees(math.atan(k.width / 2 / k.fx)) == pytest.approx(70.0)
        assert k.mount_height == 0.88


def test_camera_principal_point_is_where_the_renderer_draws_the_axis() -> None:
    """A box face parallel to the image plane, swept over one pixel in small steps: the mean of
    its drawn pixels' centre minus its projection through `intrinsics` is zero (the rounding of
    the drawn edges averages out over the sweep), on both axes. The array's centre,
    ((W - 1) / 2, (H - 1) / 2), would be half a pixel off on each."""
    import pybullet as p
    from pybullet_utils import bullet_client

    from sims.world.config import CameraConfig
    from sims.world.sensors import RgbdCamera

    client = bullet_client.BulletClient(connection_mode=p.DIRECT)
    try:
        camera = RgbdCamera(client, CameraConfig(width=160, height=80))
        k, mount, face = camera.intrinsics, camera.config.mount_height, 2.45
        half = [0.05, 0.11, 0.09]
        shape = client.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        vis = client.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.8, 0.2, 0.2, 1])
        du, dv = [], []
        for i in range(12):
            y = 0.31 + (i / 12) * face / k.fx  # one pixel of lateral sweep
            z = mount + 0.17 + (i / 12) * face / k.fy
            body = client.createMultiBody(0, shape, vis, basePosition=[face + half[0], y, z])
            depth = camera.render(np.zeros(3))[1]
            client.removeBody(body)
            rows, cols = np.nonzero((depth > 0) & (depth < face + 0.01))
            du.append(0.5 * (cols.min() + cols.max()) - (k.cx - k.fx * y / face))
            dv.append(0.5 * (rows.min() + rows.max()) - (k.cy - k.fy * (z - mount) / face))
    finally:
        client.disconnect()
    assert (k.cx, k.cy) == (80.0, 39.0)
    assert abs(np.mean(du)) < 0.12 and abs(np.mean(dv)) < 0.12, (np.mean(du), np.mean(dv))


@pytest.mark.parametrize("distance", [0.8, 2.5, 4.0])
def test_depth_is_linearised_z_depth(distance: float) -> None:
    cfg = SimConfig.noise_free()
    for seed in range(SCENE, SCENE + 30):
        try:
            pose = free_pose_near_outer_wall(seed, distance=distance, clear_ahead=0.3)
            break
        except AssertionError:
            continue
    with PointNavEnv(cfg) as env:
        env.reset(episode_at(pose, seed))
        rgb, depth = env.render_rgbd(pose)
        h, w = depth.shape
        assert rgb.shape == (h, w, 3) and rgb.dtype == np.uint8 and depth.dtype == np.float32
        centre = depth[h // 2 - 1:h // 2 + 1, w // 2]
        assert np.all(np.abs(centre - distance) < 0.02), centre
        # a wall facing the camera has the same z-depth across its whole image
        band = depth[h // 2 - 5:h // 2 + 5, w // 2 - 5:w // 2 + 6]
        assert np.all(np.abs(band - distance) < 0.02)


def test_noise_models_change_images_but_keep_ranges() -> None:
    pose = free_pose_near_outer_wall(SCENE, distance=2.0, clear_ahead=0.6)
    with PointNavEnv(SimConfig()) as env:
        obs = env.reset(episode_at(pose))
        clean_rgb, clean_depth = env.render_rgbd(pose)
        assert obs.rgb.shape == clean_rgb.shape and obs.rgb.dtype == np.uint8
        diff = obs.rgb.astype(float) - clean_rgb
        assert 15.0 < diff.std() < 35.0  # 0.1 of full scale, less where clipping bites
        valid = obs.depth > 0
        assert valid.mean() > 0.9
        assert np.all((obs.depth[valid] >= 0.1) & (obs.depth[valid] < 10.0))
        both = valid & (clean_depth > 0)
        assert np.median(np.abs(obs.depth[both] - clean_depth[both])) < 0.1


def test_imu_integrates_to_true_heading_change() -> None:
    cfg = replace(SimConfig.noise_free(), render=False)
    noisy_motion = replace(cfg, actuation=SimConfig().actuation)
    for config in (cfg, noisy_motion):
        _, _, inflated = scene_geometry(SCENE)
        free = np.argwhere(~inflated.occupied)
        with PointNavEnv(config) as env:
            env.reset(episode_at((*inflated.cell_to_world(*free[len(free) // 2]), 0.1)))
            for action in (Action.LEFT, Action.RIGHT, Action.FORWARD):
                r = env.step(action)
                dt = np.diff(np.concatenate([[r.t0], r.imu.t]))
                assert np.allclose(dt, config.robot.step_duration / config.imu_samples_per_step)
                assert np.sum(r.imu.gyro_z * dt) == pytest.approx(r.true_delta[2], abs=1e-9)
                assert r.imu.t[-1] == pytest.approx(r.t1)
                if action is not Action.FORWARD and config is cfg:
                    assert r.true_delta[2] == pytest.approx(math.radians(30.0) * (1 if action is Action.LEFT else -1))
                    assert r.wheel.dyaw == pytest.approx(r.true_delta[2])


def test_gyro_noise_and_bias_are_plausible() -> None:
    cfg = replace(SimConfig(), render=False)
    _, _, inflated = scene_geometry(SCENE)
    free = np.argwhere(~inflated.occupied)
    with PointNavEnv(cfg) as env:
        env.reset(episode_at((*inflated.cell_to_world(*free[len(free) // 2]), 0.1)), seed=1)
        r = env.step(Action.STOP)  # standing still: the gyro reads bias + white noise
        per_sample = cfg.imu.gyro_noise_density * math.sqrt(cfg.imu.rate_hz)
        assert r.imu.gyro_z.std() == pytest.approx(per_sample, rel=0.3)
        assert abs(r.imu.gyro_z.mean()) < 5 * cfg.imu.gyro_bias_init_std
        assert np.all(np.isfinite(r.imu.accel_xy)) and r.imu.accel_xy.shape == (len(r.imu.t), 2)


def test_bad_start_is_refused(small_env: PointNavEnv) -> None:
    with pytest.raises(ValueError, match="episode.start"):
        small_env.reset(episode_at((0.0, 0.0, 0.0)))


def test_client_replacement_keeps_images_identical(monkeypatch) -> None:
    import sims.world.env as env_module

    monkeypatch.setattr(env_module, "_SCENES_PER_CLIENT", 2)
    episodes = []
    for seed in (SCENE, SCENE + 1, SCENE + 2, SCENE):
        _, _, inflated = scene_geometry(seed)
        free = np.argwhere(~inflated.occupied)
        episodes.append(episode_at((*inflated.cell_to_world(*free[len(free) // 2]), 0.5), seed))
    with PointNavEnv(SMALL) as env:
        first = env.reset(episodes[0], seed=0).rgb
        for ep in episodes[1:3]:
            env.reset(ep, seed=0)
        again = env.reset(episodes[3], seed=0).rgb  # built by a fresh client
    assert first.tobytes() == again.tobytes()

"""Map-and-plan agent and mapper on a synthetic 2-D world (no pybullet): a room split by a wall with a
doorway, depth from a column ray caster, exact kinematics, oracle localization."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from fusion.se2 import between, compose, inverse, transform_point
from sims.localization import OracleLocalizer
from sims.nav.mapping import EgocentricMapper
from sims.nav.policy import MapPlanPolicy, PolicyConfig
from sims.world.types import Action, CameraIntrinsics, ImuSamples, Observation, StepResult, WheelReading

RES = 0.05
ROBOT_RADIUS = 0.18


def make_camera(width: int, height: int, hfov_deg: float = 70.0, mount_height: float = 0.88) -> CameraIntrinsics:
    f = 0.5 * width / math.tan(math.radians(0.5 * hfov_deg))
    return CameraIntrinsics(width=width, height=height, fx=f, fy=f, cx=0.5 * (width - 1),
                            cy=0.5 * (height - 1), mount_height=mount_height, near=0.1, far=10.0)


class GridWorld:
    """True occupancy (row = y, col = x, origin (0, 0)), full-height walls, flat floor."""

    def __init__(self, occupied: np.ndarray) -> None:
        self.occupied = occupied
        # Clearance of each cell centre to the nearest occupied cell, metres.
        self.clearance = ndimage.distance_transform_edt(~occupied) * RES

    def is_occupied(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        rows = np.floor(y / RES).astype(int)
        cols = np.floor(x / RES).astype(int)
        out = np.ones(np.shape(x), dtype=bool)
        ok = (rows >= 0) & (rows < self.occupied.shape[0]) & (cols >= 0) & (cols < self.occupied.shape[1])
        out[ok] = self.occupied[rows[ok], cols[ok]]
        return out

    def free_at(self, x: float, y: float) -> bool:
        r, c = int(math.floor(y / RES)), int(math.floor(x / RES))
        inside = 0 <= r < self.occupied.shape[0] and 0 <= c < self.occupied.shape[1]
        return inside and self.clearance[r, c] >= ROBOT_RADIUS

    def render_depth(self, cam: CameraIntrinsics, pose: np.ndarray) -> np.ndarray:
        """Planar depth (H, W): per column, march the floor-plane ray to the first wall; per pixel,
        the nearer of that wall and the floor, 0 beyond `far`."""
        us = np.arange(cam.width)
        vs = np.arange(cam.height)
        a_y = -(us - cam.cx) / cam.fx
        a_z = -(vs - cam.cy) / cam.fy
        bearing = pose[2] + np.arctan(a_y)
        step = 0.5 * RES
        r = step * np.arange(1, int(cam.far * math.sqrt(1 + a_y.max() ** 2) / step) + 1)
        xs = pose[0] + np.cos(bearing)[:, None] * r[None, :]
        ys = pose[1] + np.sin(bearing)[:, None] * r[None, :]
        hit = self.is_occupied(xs, ys)
        first = np.where(hit.any(axis=1), r[np.argmax(hit, axis=1)], np.inf)
        wall_depth = first / np.sqrt(1.0 + a_y ** 2)
        with np.errstate(divide="ignore"):
            floor_depth = np.where(a_z < 0, cam.mount_height / -a_z, np.inf)
        depth = np.minimum(wall_depth[None, :], floor_depth[:, None])
        depth[depth > cam.far] = 0.0
        return depth.astype(np.float32)

    def move(self, pose: np.ndarray, action: Action) -> tuple[np.ndarray, bool]:
        """Exact kinematics; a blocked forward motion stops at the last free sub-step."""
        if action == Action.LEFT:
            return compose(pose, (0.0, 0.0, math.radians(30))), False
        if action == Action.RIGHT:
            return compose(pose, (0.0, 0.0, -math.radians(30))), False
        if action == Action.STOP:
            return pose.copy(), False
        current = pose.copy()
        for _ in range(10):
            nxt = compose(current, (0.025, 0.0, 0.0))
            if not self.free_at(nxt[0], nxt[1]):
                return current, True
            current = nxt
        return current, False


def doorway_layout(seed: int) -> tuple[GridWorld, np.ndarray, np.ndarray]:
    """8 m x 6 m room, a wall across it with a 0.9 m doorway; start left, goal right of the wall."""
    rng = np.random.default_rng(seed)
    rows, cols = int(6.0 / RES), int(8.0 / RES)
    occ = np.zeros((rows, cols), dtype=bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    wall_x = rng.uniform(3.5, 4.5)
    door_y = rng.uniform(1.2, 4.8)
    wc = int(wall_x / RES)
    occ[:, wc:wc + 2] = True
    occ[int((door_y - 0.45) / RES):int((door_y + 0.45) / RES), wc:wc + 2] = False
    world = GridWorld(occ)
    start = np.array([rng.uniform(1.0, 2.5), rng.uniform(0.8, 5.2), rng.uniform(-math.pi, math.pi)])
    goal = np.array([rng.uniform(5.5, 7.2), rng.uniform(0.8, 5.2)])
    return world, start, goal


def fake_step(obs: Observation, t0: float, action: Action, collided: bool, delta: np.ndarray) -> StepResult:
    t1 = t0 + 1.0
    return StepResult(obs=obs, t0=t0, t1=t1, action=action, collided=collided, true_delta=delta,
                      imu=ImuSamples(t=np.zeros(0), gyro_z=np.zeros(0), accel_xy=np.zeros((0, 2))),
                      wheel=WheelReading(t0=t0, t1=t1, distance=0.0, dyaw=0.0))


def run_episode(world: GridWorld, start: np.ndarray, goal: np.ndarray, cam: CameraIntrinsics,
                max_steps: int = 200) -> tuple[np.ndarray, bool, int, int]:
    """(final true pose, called STOP, steps, collisions) of the agent with oracle localization."""
    true = {"pose": start.copy()}
    loc = OracleLocalizer(lambda: true["pose"])
    goal_start = transform_point(inverse(start), goal)
    loc.reset(goal_start)
    policy = MapPlanPolicy(cam)
    policy.reset(goal_start)
    obs = Observation(t=0.0, rgb=np.zeros((cam.height, cam.width, 3), np.uint8),
                      depth=world.render_depth(cam, start))
    collided, collisions = False, 0
    for step in range(1, max_steps + 1):
        action = policy.act(obs, loc.pose(), loc.goal(), collided)
        if action == Action.STOP:
            return true["pose"], True, step, collisions
        before = true["pose"]
        true["pose"], collided = world.move(before, action)
        collisions += collided
        new_obs = Observation(t=float(step), rgb=obs.rgb, depth=world.render_depth(cam, true["pose"]))
        delta = between(before, true["pose"])
        loc.update(fake_step(new_obs, float(step - 1), action, collided, delta), obs)
        obs = new_obs
    return true["pose"], False, max_steps, collisions


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_agent_reaches_goal_through_doorway(seed: int) -> None:
    world, start, goal = doorway_layout(seed)
    cam = make_camera(96, 54)
    final, stopped, steps, collisions = run_episode(world, start, goal, cam)
    assert stopped, f"no STOP within 200 steps; ended at {final[:2]}, goal {goal}"
    assert steps < 200
    assert collisions <= 1  # the mapped wall and its margin keep the body off it
    assert np.hypot(*(final[:2] - goal)) < 0.36
    # At least the straight-line number of forward steps, and not much more than the route needs.
    assert int(np.hypot(*(goal - start[:2])) / 0.25) <= steps < 60


def test_agent_stops_at_once_when_on_goal() -> None:
    world, start, _ = doorway_layout(0)
    cam = make_camera(96, 54)
    goal = start[:2] + 0.1 * np.array([math.cos(start[2]), math.sin(start[2])])
    _, stopped, steps, _ = run_episode(world, start, goal, cam)
    assert stopped and steps == 1


def test_mapper_marks_wall_at_two_metres() -> None:
    cam = make_camera(341, 192)
    mapper = EgocentricMapper(cam)
    depth = np.full((cam.height, cam.width), 2.0, dtype=np.float32)
    mapper.update(depth, (0.0, 0.0, 0.0))
    occ = mapper.occupied
    row0, col0 = mapper.world_to_cell(np.array([0.0, 0.0]))
    col_wall = mapper.world_to_cell(np.array([2.0, 0.0]))[1]
    assert (row0, col0) == (400, 400) and col_wall == col0 + 40  # 40 m map, 0.05 m cells, centred
    # Every cell of the wall segment inside the horizontal FOV (|y| <= 2 tan 35 deg = 1.40 m).
    half_width = 2.0 * math.tan(math.radians(35.0))
    rows_in_fov = np.arange(mapper.world_to_cell(np.array([0.0, -half_width + 0.06]))[0],
                            mapper.world_to_cell(np.array([0.0, half_width - 0.06]))[0] + 1)
    assert occ[rows_in_fov, col_wall].all()
    assert occ.sum() == np.count_nonzero(occ[:, col_wall])  # nothing off the wall line
    assert not occ[row0, col_wall - 4] and not occ[row0, col_wall + 1]
    assert not occ[mapper.world_to_cell(np.array([0.0, half_width + 0.2]))[0], col_wall]


def test_mapper_uses_pose_and_clears_floor_before_far_wall() -> None:
    cam = make_camera(341, 192)
    mapper = EgocentricMapper(cam)
    # A wall at world y = 5 seen from (4, 1) facing +y: 4 m ahead (the world's other edges lie
    # outside the 70 deg view).
    occ = np.zeros((int(8 / RES), int(8 / RES)), dtype=bool)
    occ[int(5.0 / RES):int(5.0 / RES) + 2, :] = True
    world = GridWorld(occ)
    pose = np.array([4.0, 1.0, math.pi / 2])
    mapper.update(world.render_depth(cam, pose), pose)
    grid = mapper.grid()
    wall_row, col = grid.world_to_cell(4.0, 5.01)
    assert grid.occupied[wall_row, col] and grid.occupied[wall_row, grid.world_to_cell(6.5, 5.0)[1]]
    assert grid.occupied.sum() == grid.occupied[wall_row].sum()
    # Between the nearest visible floor (2.24 m ahead) and the wall the floor is observed free.
    assert mapper.near_floor_range == pytest.approx(0.88 / ((191 - 95.5) / cam.fy))
    for y in (3.5, 4.0, 4.6):
        r, c = grid.world_to_cell(4.0, y)
        assert mapper.log_odds[r, c] < 0
    # Closer than that the floor is out of view and stays unknown.
    r, c = grid.world_to_cell(4.0, 2.5)
    assert mapper.log_odds[r, c] == 0 and not mapper.observed[r, c]


def test_bump_marks_the_cells_ahead_and_stops_forward() -> None:
    cam = make_camera(96, 54)
    policy = MapPlanPolicy(cam)
    policy.reset((3.0, 0.0))
    blank = Observation(t=0.0, rgb=np.zeros((cam.height, cam.width, 3), np.uint8),
                        depth=np.zeros((cam.height, cam.width), np.float32))
    assert policy.act(blank, (0.0, 0.0, 0.0), (3.0, 0.0)) == Action.FORWARD
    action = policy.act(blank, (0.0, 0.0, 0.0), (3.0, 0.0), collided=True)
    grid = policy.mapper.grid()
    # The arc lies 0.05 m beyond the 0.18 m body edge, +-30 deg around the heading.
    assert grid.occupied[grid.world_to_cell(0.23, 0.0)]
    for a in (math.radians(30), math.radians(-30)):
        assert grid.occupied[grid.world_to_cell(0.23 * math.cos(a), 0.23 * math.sin(a))]
    assert not grid.occupied[grid.world_to_cell(0.23 * math.cos(math.radians(60)), 0.23 * math.sin(math.radians(60)))]
    assert not grid.occupied[grid.world_to_cell(0.0, 0.23)]
    assert not grid.occupied[grid.world_to_cell(0.1, 0.0)]  # the footprint stays free
    assert action in (Action.LEFT, Action.RIGHT)


def test_policy_config_is_checked() -> None:
    cam = make_camera(96, 54)
    with pytest.raises(ValueError, match="plan_resolution"):
        MapPlanPolicy(cam, PolicyConfig(plan_resolution=0.12))
    with pytest.raises(ValueError, match="forward_clearance"):
        MapPlanPolicy(cam, PolicyConfig(forward_clearance=0.1))
    with pytest.raises(ValueError, match="goal_xy"):
        MapPlanPolicy(cam).reset((float("inf"), 0.0))


def test_goal_estimate_inside_a_mapped_obstacle_is_still_approached() -> None:
    cam = make_camera(96, 54)
    blank = Observation(t=0.0, rgb=np.zeros((cam.height, cam.width, 3), np.uint8),
                        depth=np.zeros((cam.height, cam.width), np.float32))
    for x_range, status in (((1.95, 2.1), "PLANNED"), ((1.4, 2.6), "STRAIGHT")):
        policy = MapPlanPolicy(cam)
        policy.reset((2.0, 0.0))
        # A thin wall through the goal leaves a route to it; a thick block does not.
        xs, ys = np.meshgrid(np.arange(*x_range, 0.02), np.arange(-1.0, 1.0, 0.02))
        policy.mapper.mark_obstacle(np.stack([xs.ravel(), ys.ravel()], axis=1))
        assert policy.act(blank, (0.0, 0.0, 0.0), (2.0, 0.0)) == Action.FORWARD
        assert policy.status.name == status


def _walled_off_by_a_bump(forget_bumps: bool) -> tuple[MapPlanPolicy, Action, tuple[int, int]]:
    """A wall across the whole map at x = 1 m with a 0.7 m doorway, the goal behind it, and the
    robot bumping at (0.75, 0) facing the doorway: the bump's arc (0.23 m ahead, +-0.115 m wide)
    leaves 0.24 m on either side, too narrow for the 0.36 m body. Returns the policy, its action
    from 0.5 m further back and the map cell of the arc's centre."""
    cam = make_camera(96, 54)
    blank = Observation(t=0.0, rgb=np.zeros((cam.height, cam.width, 3), np.uint8),
                        depth=np.zeros((cam.height, cam.width), np.float32))
    policy = MapPlanPolicy(cam, PolicyConfig(forget_bumps=forget_bumps))
    policy.reset((2.0, 0.0))
    xs, ys = np.meshgrid(np.arange(1.0, 1.1, 0.02), np.arange(-12.0, 12.0, 0.02))
    wall = np.stack([xs.ravel(), ys.ravel()], axis=1)
    policy.mapper.mark_obstacle(wall[np.abs(wall[:, 1]) > 0.35])
    assert policy.act(blank, (0.75, 0.0, 0.0), (1.25, 0.0)) == Action.FORWARD
    assert policy.status.name == "PLANNED"
    policy.act(blank, (0.75, 0.0, 0.0), (1.25, 0.0), collided=True)
    # Next to the robot the planner lets a route squeeze past the arc; half a metre back it cannot.
    action = policy.act(blank, (0.25, 0.0, 0.0), (1.75, 0.0))
    return policy, action, policy.mapper.world_to_cell(np.array([0.98, 0.0]))


def test_without_the_recovery_a_bump_in_the_doorway_leaves_no_route() -> None:
    policy, _, arc = _walled_off_by_a_bump(forget_bumps=False)
    assert policy.status.name == "STRAIGHT"
    assert policy.mapper.occupied[arc]


def test_the_recovery_forgets_the_bump_and_plans_through_the_doorway() -> None:
    policy, action, arc = _walled_off_by_a_bump(forget_bumps=True)
    assert policy.status.name == "REOPENED"
    assert policy.mapper.log_odds[arc] == 0.0 and not policy.mapper.observed[arc]
    # The wall the camera mapped stays; only the bump's cells were forgotten.
    assert policy.mapper.occupied[policy.mapper.world_to_cell(np.array([1.05, 0.5]))]
    assert policy.mapper.occupied[policy.mapper.world_to_cell(np.array([1.05, -3.0]))]
    assert action == Action.FORWARD
    # The waypoint, `lookahead` (0.6 m) down the route, lies on the doorway's axis.
    assert policy.waypoint[0] == pytest.approx(0.85, abs=0.06) and abs(policy.waypoint[1]) < 0.1


def test_mapper_forget_checks_the_mask_shape() -> None:
    mapper = EgocentricMapper(make_camera(96, 54))
    with pytest.raises(ValueError, match="cells"):
        mapper.forget(np.zeros((3, 3), dtype=bool))

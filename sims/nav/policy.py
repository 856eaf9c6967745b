"""A map-and-plan PointNav agent: depth -> occupancy in the estimated frame -> fast marching from the
estimated goal -> a discrete action.

Inputs per step are only what a real robot has: the depth image, the *estimated* pose (x, y, yaw)
in the estimate's world frame (the episode start frame), the *estimated* goal in the current
estimated body frame (`Localizer.pose()` and `Localizer.goal()`) and the last step's collision
flag. The agent never reads the true pose or the true map.

Planning: the fine log-odds map is cropped around the robot and the goal, max-pooled to
`plan_resolution`, and `skfmm.travel_time` gives the cost-to-go to the goal: cells closer to an
obstacle than the robot radius are blocked, cells within the extra margin are slow, unknown cells
count as free (optimistic: the agent explores towards the goal). A collision marks an arc in front
of the body as occupied; when no route is left, those bump marks are forgotten and the plan is
tried again (a bump marked at a wrong pose estimate can close the only doorway).

Acting: every heading the agent can reach by k turns of 30 degrees is scored by the cost-to-go
after one forward step along it plus a small cost per turn; headings whose step would bring the
body within `forward_clearance` of a mapped obstacle are excluded. The best heading gives
FORWARD (k = 0) or a turn towards it. The turn cost equals the forward progress lost by moving
`turn_threshold_deg` off the best direction, so in open space the agent turns once the bearing
error exceeds that threshold. When no heading makes progress (a stale or inconsistent map) the
agent turns towards a waypoint `lookahead` down the cost field; a run of `max_turns` turns forces a
step forward. It calls STOP when the estimated
goal distance is below `stop_distance`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import skfmm
from numpy.typing import ArrayLike
from scipy import ndimage

from fusion.measurements import FORWARD_STEP, TURN_STEP
from fusion.se2 import transform_point
from sims.nav.mapping import EgocentricMapper, MapperConfig
from sims.world.types import Action, CameraIntrinsics, Observation


@dataclass(frozen=True)
class PolicyConfig:
    """Tunables of `MapPlanPolicy` (metres and degrees as named)."""

    robot_radius: float = 0.18
    """Body radius (LoCoBot-like cylinder)."""
    inflation_margin: float = 0.10
    """Clearance wanted on top of the radius (map discretisation, pose errors, turning near walls);
    cells inside it are passable at `margin_speed`, cells inside the radius are not."""
    margin_speed: float = 0.2
    """Planning speed inside the margin relative to free space (1 / cost multiplier)."""
    escape_speed: float = 0.05
    """Planning speed inside the radius, next to the robot or the goal only (elsewhere those cells
    are blocked): a pose error or a goal near a wall must not strand the plan."""
    stop_distance: float = 0.20
    """STOP when the estimated goal distance is below this (success needs < 0.36 m true geodesic)."""
    turn_threshold_deg: float = 15.0
    """Bearing error worth one turn in open space (sets the per-turn cost); half the 30 deg turn,
    so a turn never overshoots into the opposite one."""
    forward_clearance: float = 0.20
    """A forward step is ruled out when a mapped obstacle cell centre lies closer than this to the
    body centre along it (the radius plus half a map cell)."""
    lookahead: float = 0.6
    """Distance walked down the cost field to the fallback waypoint."""
    max_turns: int = 12
    """After this many turns in a row (a full revolution) FORWARD is taken where the map allows,
    after twice as many regardless: the map may be wrong, and a bump then corrects it."""
    plan_resolution: float = 0.10
    """Planning cell size; a whole multiple of the map resolution."""
    crop_margin: float = 4.0
    """The planning window is the robot-goal bounding box grown by this; it is rebuilt when the
    robot or the goal comes within half of it from the window's edge."""
    map_margin: float = 10.0
    """At reset the map spans the start-goal segment plus this on every side."""
    bump_arc_deg: float = 30.0
    """After a collision, cells on an arc of +-this in front of the body are marked occupied."""
    bump_distance: float = 0.05
    """How far beyond the body's edge that arc lies."""
    forget_bumps: bool = True
    """When no window has a route to the goal, the cells bumps have marked go back to unknown and
    the plan is tried again. A bump is marked at the *estimated* pose, so a pose error can put its
    arc into the doorway the route needs and wall the robot in. A real obstacle the camera sees is
    mapped again within a step; one it cannot see (below the camera's view or too close) is
    bumped into and marked again."""
    mapper: MapperConfig = field(default_factory=MapperConfig)
    """Occupancy mapping settings (resolution, heights, ranges, log-odds)."""


class PlanStatus(Enum):
    """How the last step's plan was found."""

    PLANNED = "planned"  # a route inside the planning window
    WIDENED = "widened"  # only inside a window grown by three crop margins
    TIGHT = "tight"  # only with the blocking radius reduced by half a planning cell
    REOPENED = "reopened"  # only after the bump marks were forgotten (PolicyConfig.forget_bumps)
    STRAIGHT = "straight"  # no route at all: heading straight at the goal


@dataclass
class _Field:
    """Cost-to-go (m) over a planning window whose cell (0, 0) is planning cell (row0, col0)."""

    cost: np.ndarray
    row0: int
    col0: int


class MapPlanPolicy:
    """Map-and-plan agent; `reset` once per episode, then `act` once per step."""

    def __init__(self, camera: CameraIntrinsics, config: PolicyConfig | None = None) -> None:
        self.config = PolicyConfig() if config is None else config
        _validate(self.config)
        cfg = self.config
        self.camera = camera
        self.mapper = EgocentricMapper(camera, cfg.mapper)
        self._factor = int(round(cfg.plan_resolution / cfg.mapper.resolution))
        self._soft_radius = cfg.robot_radius + cfg.inflation_margin
        self._turn_cost = FORWARD_STEP * (1.0 - math.cos(math.radians(cfg.turn_threshold_deg)))
        # Map-cell offsets within `forward_clearance` of a point, for the forward-step check.
        k = int(math.ceil(cfg.forward_clearance / cfg.mapper.resolution))
        dr, dc = np.mgrid[-k:k + 1, -k:k + 1]
        within = np.hypot(dr, dc) * cfg.mapper.resolution < cfg.forward_clearance
        self._disk = np.stack([dr[within], dc[within]], axis=1)
        # Turns to each reachable heading: 0, +-1, ..., +-5, and 6 (half a revolution, to the left).
        self._turn_counts = np.arange(-5, 7)
        self._ahead = 5  # index of zero turns
        self._step_fractions = np.arange(1, 6) / 5.0
        self.reset(np.zeros(2))

    def reset(self, goal_xy: ArrayLike) -> None:
        """Start an episode. `goal_xy` is the goal in the start body frame (m), which is the
        estimate's world frame; the map is sized to hold start, goal and `map_margin` around them."""
        goal = np.asarray(goal_xy, dtype=float).reshape(-1)
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"goal_xy must be a finite (x, y), got {goal_xy!r}")
        size = float(np.max(np.abs(goal))) + 2.0 * self.config.map_margin
        self.mapper.reset(size_m=size, center=0.5 * goal)
        self._goal_world = goal.copy()
        self._window: tuple[int, int, int, int] | None = None
        self._cache_key: tuple | None = None
        self._cache_cost: np.ndarray | None = None
        self._field: _Field | None = None
        self._turns = 0
        self._bumped = np.zeros(self.mapper.shape, dtype=bool)
        self.status = PlanStatus.PLANNED
        self.waypoint = goal.copy()

    def act(self, obs: Observation, pose: ArrayLike, goal_body: ArrayLike, collided: bool = False) -> Action:
        """The next action, from the observation after the last step, the estimated pose (x, y, yaw)
        in the estimate's world frame, the estimated goal (x, y) in the estimated body frame, and the
        last step's collision flag."""
        pose = np.asarray(pose, dtype=float).reshape(-1)
        goal_body = np.asarray(goal_body, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be a finite (x, y, yaw), got {pose!r}")
        if goal_body.shape != (2,) or not np.all(np.isfinite(goal_body)):
            raise ValueError(f"goal_body must be a finite (x, y), got {goal_body!r}")
        cfg = self.config
        # The localizer may refine its goal estimate; the plan follows it in the world frame.
        self._goal_world = transform_point(pose, goal_body)
        self.mapper.update(obs.depth, pose)
        if collided:
            self._mark_bump(pose)
        # The robot stands where it is, so its footprint is free whatever the depth says.
        self.mapper.mark_free_disk(pose[:2], cfg.robot_radius)

        if float(np.hypot(*goal_body)) < cfg.stop_distance:
            return Action.STOP
        self._plan(pose[:2])
        action = self._choose(pose)
        self._turns = 0 if action == Action.FORWARD else self._turns + 1
        return action

    def _choose(self, pose: np.ndarray) -> Action:
        """Score the heading after k turns by the cost-to-go one forward step along it (the
        Euclidean distance to the waypoint when there is no cost field) plus the turn cost."""
        cfg = self.config
        headings = pose[2] + self._turn_counts * TURN_STEP
        blocked = self._steps_blocked(pose, headings)
        if self._turns >= 2 * cfg.max_turns or (self._turns >= cfg.max_turns and not blocked[self._ahead]):
            return Action.FORWARD
        ends = pose[:2] + FORWARD_STEP * np.stack([np.cos(headings), np.sin(headings)], axis=1)
        if self._field is not None:
            cost_now = self._cost_at(pose[None, :2])[0]
            cost_end = self._cost_at(ends)
        else:
            cost_now = float(np.hypot(*(self.waypoint - pose[:2])))
            cost_end = np.hypot(*(self.waypoint - ends).T)
        cost_end = np.where(blocked, np.inf, cost_end)
        if np.min(cost_end) < cost_now:
            best = int(np.argmin(cost_end + self._turn_cost * np.abs(self._turn_counts)))
            k = int(self._turn_counts[best])
            return Action.FORWARD if k == 0 else (Action.LEFT if k > 0 else Action.RIGHT)
        # No step makes progress (a stale map, or the waypoint right behind a mapped obstacle):
        # turn towards the waypoint and let the turn counter force a step eventually.
        dx, dy = self.waypoint - pose[:2]
        return Action.LEFT if math.remainder(math.atan2(dy, dx) - pose[2], 2.0 * math.pi) > 0 else Action.RIGHT

    def _steps_blocked(self, pose: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """Per heading: whether a mapped obstacle lies within `forward_clearance` of the body centre
        somewhere along a forward step from the current position."""
        mapper = self.mapper
        d = FORWARD_STEP * self._step_fractions
        xs = pose[0] + np.cos(headings)[:, None] * d[None, :]
        ys = pose[1] + np.sin(headings)[:, None] * d[None, :]
        rows, cols = mapper.world_to_cell(np.stack([xs, ys], axis=-1))
        rows = rows[..., None] + self._disk[:, 0]
        cols = cols[..., None] + self._disk[:, 1]
        inside = (rows >= 0) & (rows < mapper.shape[0]) & (cols >= 0) & (cols < mapper.shape[1])
        occ = np.zeros(rows.shape, dtype=bool)
        occ[inside] = mapper.log_odds[rows[inside], cols[inside]] > mapper.config.occupied_threshold
        return occ.reshape(len(headings), -1).any(axis=1)

    def _cost_at(self, xy: np.ndarray) -> np.ndarray:
        """Cost-to-go (m) at world points xy (N, 2), bilinear between the four surrounding cell
        centres (the cell's own value where one of them is unreachable); inf outside the window."""
        res = self.config.plan_resolution
        f = self._field
        n_rows, n_cols = f.cost.shape
        fr = (xy[:, 1] - self.mapper.origin[1]) / res - f.row0 - 0.5
        fc = (xy[:, 0] - self.mapper.origin[0]) / res - f.col0 - 0.5
        r0 = np.clip(np.floor(fr).astype(int), 0, n_rows - 2)
        c0 = np.clip(np.floor(fc).astype(int), 0, n_cols - 2)
        wr = np.clip(fr - r0, 0.0, 1.0)
        wc = np.clip(fc - c0, 0.0, 1.0)
        q00, q01 = f.cost[r0, c0], f.cost[r0, c0 + 1]
        q10, q11 = f.cost[r0 + 1, c0], f.cost[r0 + 1, c0 + 1]
        with np.errstate(invalid="ignore"):
            out = (q00 * (1 - wc) + q01 * wc) * (1 - wr) + (q10 * (1 - wc) + q11 * wc) * wr
        rows = np.floor(fr + 0.5).astype(int)
        cols = np.floor(fc + 0.5).astype(int)
        inside = (rows >= 0) & (rows < n_rows) & (cols >= 0) & (cols < n_cols)
        own = np.full(len(xy), np.inf)
        own[inside] = f.cost[rows[inside], cols[inside]]
        return np.where(inside & np.isfinite(out), out, own)

    def _mark_bump(self, pose: np.ndarray) -> None:
        cfg = self.config
        r = cfg.robot_radius + cfg.bump_distance
        half = math.radians(cfg.bump_arc_deg)
        n = max(3, int(math.ceil(2 * half * r / (0.5 * cfg.mapper.resolution))) + 1)
        angles = pose[2] + np.linspace(-half, half, n)
        cells = self.mapper.mark_obstacle(np.stack([pose[0] + r * np.cos(angles),
                                                    pose[1] + r * np.sin(angles)], axis=1))
        self._bumped.reshape(-1)[cells] = True

    def _plan(self, robot_xy: np.ndarray) -> None:
        """Cost field and fallback waypoint for this step.

        Tries the planning window, then a wider one, then the wider one with the blocking radius
        reduced by half a planning cell (max-pooling to planning cells makes obstacles up to that
        much fatter, which can close a narrow but passable gap); when none has a route, forgets
        the bump marks and tries them again (`forget_bumps`), and heads straight for the goal when
        there is still none.
        """
        cfg = self.config
        radius = cfg.robot_radius
        tight = radius - 0.5 * cfg.plan_resolution
        window = self._plan_window(robot_xy)
        wide = self._window_around(robot_xy, 3.0 * cfg.crop_margin)
        attempts = [(window, radius, PlanStatus.PLANNED)]
        if wide != window:
            attempts.append((wide, radius, PlanStatus.WIDENED))
        attempts.append((wide, tight, PlanStatus.TIGHT))
        for win, blocking, status in attempts:
            if self._follow(win, robot_xy, blocking):
                self.status = status
                return
        if cfg.forget_bumps and self._bumped.any():
            self.mapper.forget(self._bumped)
            self._bumped[:] = False
            for win, blocking, _ in attempts:
                if self._follow(win, robot_xy, blocking):
                    self.status = PlanStatus.REOPENED
                    return
        self.status = PlanStatus.STRAIGHT
        self._field = None
        self.waypoint = self._goal_world.copy()

    def _plan_window(self, robot_xy: np.ndarray) -> tuple[int, int, int, int]:
        """(row0, col0, row1, col1) of the planning window in planning cells. Kept from step to step
        (so the cost field can be reused) while robot and goal stay half a margin inside it."""
        cfg = self.config
        n_rows = self.mapper.shape[0] // self._factor
        n_cols = self.mapper.shape[1] // self._factor
        if self._window is not None:
            keep = int(0.5 * cfg.crop_margin / cfg.plan_resolution)
            r0, c0, r1, c1 = self._window
            lo_r = 0 if r0 == 0 else r0 + keep
            lo_c = 0 if c0 == 0 else c0 + keep
            hi_r = n_rows if r1 == n_rows else r1 - keep
            hi_c = n_cols if c1 == n_cols else c1 - keep
            cells = [self._plan_cell(robot_xy), self._plan_cell(self._goal_world)]
            if all(lo_r <= r < hi_r and lo_c <= c < hi_c for r, c in cells):
                return self._window
        self._window = self._window_around(robot_xy, cfg.crop_margin)
        return self._window

    def _window_around(self, robot_xy: np.ndarray, margin: float) -> tuple[int, int, int, int]:
        """The robot-goal bounding box grown by `margin` (m), in planning cells, clipped to the map."""
        n_rows = self.mapper.shape[0] // self._factor
        n_cols = self.mapper.shape[1] // self._factor
        r0, c0 = self._plan_cell(np.minimum(robot_xy, self._goal_world) - margin)
        r1, c1 = self._plan_cell(np.maximum(robot_xy, self._goal_world) + margin)
        return (max(r0, 0), max(c0, 0), min(r1 + 1, n_rows), min(c1 + 1, n_cols))

    def _plan_cell(self, xy: np.ndarray) -> tuple[int, int]:
        res = self.config.plan_resolution
        return (int(math.floor((xy[1] - self.mapper.origin[1]) / res)),
                int(math.floor((xy[0] - self.mapper.origin[0]) / res)))

    def _cost_field(self, raw: np.ndarray, goal: tuple[int, int], robot: tuple[int, int] | None,
                    blocking: float) -> np.ndarray:
        """Travel cost (m at free-space speed) to the goal cell over `raw` (planning cells, True =
        occupied); inf where unreachable.

        Cells closer than `blocking` (the robot radius) to an obstacle are blocked; cells within the
        margin are passable at `margin_speed`, so routes keep clear of walls but a slightly narrow
        doorway stays open. Next to the robot and the goal the blocked cells are passable at `escape_speed`, so
        that the route leaves a wall by the shortest way. `robot` is None when the robot is clear of
        obstacles, which keeps the field independent of its position and so reusable.
        """
        cfg = self.config
        res = cfg.plan_resolution
        clearance = ndimage.distance_transform_edt(~raw) * res
        hard = clearance < blocking
        speed = np.where(clearance < self._soft_radius, cfg.margin_speed, 1.0)
        near = int(math.ceil(self._soft_radius / res)) + 1
        rows, cols = raw.shape
        for cr, cc in [goal] + ([robot] if robot is not None else []):
            sl = (slice(max(cr - near, 0), min(cr + near + 1, rows)),
                  slice(max(cc - near, 0), min(cc + near + 1, cols)))
            escape = hard[sl] & ~raw[sl]
            speed[sl][escape] = cfg.escape_speed
            hard[sl] &= raw[sl]
        # A goal estimate inside a mapped obstacle (drift) is still approached: its 3x3 block opens.
        around = (slice(max(goal[0] - 1, 0), goal[0] + 2), slice(max(goal[1] - 1, 0), goal[1] + 2))
        speed[around][raw[around]] = cfg.escape_speed
        hard[around] = False
        phi = np.ones((rows, cols))
        phi[goal] = -1.0
        try:
            cost = np.ma.filled(skfmm.travel_time(np.ma.MaskedArray(phi, hard), speed, dx=res), np.inf)
        except ValueError:  # no front to march from (a window of one cell): no route
            return np.full((rows, cols), np.inf)
        cost = np.asarray(cost, dtype=float)
        cost[goal] = 0.0
        return cost

    def _follow(self, window: tuple[int, int, int, int], robot_xy: np.ndarray, blocking: float) -> bool:
        """Cost field over `window` and the waypoint `lookahead` down it; False when the robot has
        no route to the goal there."""
        r0, c0, r1, c1 = window
        f = self._factor
        fine = self.mapper.occupied[r0 * f:r1 * f, c0 * f:c1 * f]
        raw = fine.reshape(r1 - r0, f, c1 - c0, f).any(axis=(1, 3))
        rows, cols = raw.shape
        res = self.config.plan_resolution
        rr, rc = self._plan_cell(robot_xy)
        rr, rc = rr - r0, rc - c0
        if not (0 <= rr < rows and 0 <= rc < cols):
            return False
        gr, gc = self._plan_cell(self._goal_world)
        # A goal estimate off the map is approached through the nearest window cell.
        gr, gc = int(np.clip(gr - r0, 0, rows - 1)), int(np.clip(gc - c0, 0, cols - 1))

        near = int(math.ceil(self._soft_radius / res)) + 1
        robot = (rr, rc) if raw[max(rr - near, 0):rr + near + 1, max(rc - near, 0):rc + near + 1].any() else None
        key = (window, gr, gc, robot, blocking, raw.tobytes())
        if key != self._cache_key:
            self._cache_cost = self._cost_field(raw, (gr, gc), robot, blocking)
            self._cache_key = key
        cost = self._cache_cost
        if not math.isfinite(cost[rr, rc]):
            return False
        self._field = _Field(cost, r0, c0)

        # Steepest descent over the 8-neighbourhood stays inside the traversable cells.
        walked = 0.0
        r, c = rr, rc
        while walked < self.config.lookahead and (r, c) != (gr, gc):
            best, step = cost[r, c], None
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    nr, nc = r + dr, c + dc
                    if (dr or dc) and 0 <= nr < rows and 0 <= nc < cols and cost[nr, nc] < best:
                        best, step = cost[nr, nc], (dr, dc)
            if step is None:
                break
            r, c = r + step[0], c + step[1]
            walked += res * math.hypot(*step)
        if (r, c) == (gr, gc):
            self.waypoint = self._goal_world.copy()
        else:
            self.waypoint = np.array([self.mapper.origin[0] + (c0 + c + 0.5) * res,
                                      self.mapper.origin[1] + (r0 + r + 0.5) * res])
        return True


def _validate(cfg: PolicyConfig) -> None:
    if cfg.robot_radius <= 0:
        raise ValueError(f"robot_radius must be positive, got {cfg.robot_radius}")
    if cfg.inflation_margin < 0:
        raise ValueError(f"inflation_margin must be >= 0, got {cfg.inflation_margin}")
    if not (0 < cfg.escape_speed <= cfg.margin_speed <= 1):
        raise ValueError("need 0 < escape_speed <= margin_speed <= 1")
    if cfg.stop_distance <= 0:
        raise ValueError(f"stop_distance must be positive, got {cfg.stop_distance}")
    if not 0 < cfg.turn_threshold_deg < 180:
        raise ValueError(f"turn_threshold_deg must be in (0, 180), got {cfg.turn_threshold_deg}")
    if cfg.forward_clearance < cfg.robot_radius:
        raise ValueError(f"forward_clearance ({cfg.forward_clearance}) must be at least robot_radius")
    if cfg.lookahead <= 0:
        raise ValueError(f"lookahead must be positive, got {cfg.lookahead}")
    if cfg.max_turns < 1:
        raise ValueError(f"max_turns must be >= 1, got {cfg.max_turns}")
    ratio = cfg.plan_resolution / cfg.mapper.resolution
    if cfg.plan_resolution <= 0 or abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ValueError(f"plan_resolution ({cfg.plan_resolution}) must be a whole multiple of the map "
                         f"resolution ({cfg.mapper.resolution})")
    if cfg.crop_margin <= 0 or cfg.map_margin <= 0:
        raise ValueError("crop_margin and map_margin must be positive")

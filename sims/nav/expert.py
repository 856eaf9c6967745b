"""The shortest-path expert that drives data collection. It reads the TRUE pose and map, which
data collection may do (the navigation policy never does). Frames: map frame, REP-103."""

from __future__ import annotations

import math

import numpy as np

from fusion.measurements import FORWARD_STEP, TURN_STEP
from sims.nav.episodes import geodesic_distance_map, sample_distance_map
from sims.world.types import Action, OccupancyGrid

__all__ = ["ShortestPathFollower"]


class ShortestPathFollower:
    """Greedy descent of the geodesic distance to the goal, in 30-degree headings.

    Every heading reachable by k turns (k = -5..6) is scored by the geodesic distance after one
    forward step along it (inf if that step crosses an inflated obstacle cell). FORWARD is taken
    when the current heading scores within `tolerance` of the best and makes progress, else a turn
    towards the best. A heading whose FORWARD just collided is excluded until a step succeeds,
    since a blocked robot barely moves and would otherwise retry the same step forever.
    """

    TURNS = np.arange(-5, 7)

    def __init__(self, grid: OccupancyGrid, goal_xy: tuple[float, float], step: float = FORWARD_STEP,
                 turn: float = TURN_STEP, tolerance: float = 0.02) -> None:
        self.grid = grid
        self.dist = geodesic_distance_map(grid, goal_xy)
        self.step = step
        self.turn = turn
        self.tolerance = tolerance  # m; ~23 deg of bearing error before a turn pays off
        self._blocked_yaw: float | None = None

    def distance(self, xy: tuple[float, float]) -> float:
        """Geodesic distance (m) from `xy` to the goal."""
        return sample_distance_map(self.grid, self.dist, xy)

    def _cell_free(self, x: float, y: float) -> bool:
        r, c = self.grid.world_to_cell(x, y)
        rows, cols = self.grid.occupied.shape
        return 0 <= r < rows and 0 <= c < cols and not self.grid.occupied[r, c]

    def score(self, pose: np.ndarray, yaw: float) -> float:
        """Geodesic distance after a forward step along `yaw` from `pose`; inf when blocked."""
        x, y = float(pose[0]), float(pose[1])
        cx, cy = math.cos(yaw), math.sin(yaw)
        for f in (1.0 / 3.0, 2.0 / 3.0):
            if not self._cell_free(x + f * self.step * cx, y + f * self.step * cy):
                return math.inf
        end = (x + self.step * cx, y + self.step * cy)
        return self.distance(end) if self._cell_free(*end) else math.inf

    def act(self, pose: np.ndarray) -> Action:
        """The next action from the true pose (x, y, yaw) in the map frame."""
        here = self.distance((float(pose[0]), float(pose[1])))
        scores = []
        for k in self.TURNS:
            yaw = float(pose[2]) + k * self.turn
            blocked = (self._blocked_yaw is not None
                       and abs(math.remainder(yaw - self._blocked_yaw, 2 * math.pi)) < self.turn / 2)
            scores.append(math.inf if blocked else self.score(pose, yaw))
        scores = np.asarray(scores)
        ahead = scores[self.TURNS == 0][0]
        best = int(np.argmin(scores + 1e-3 * np.abs(self.TURNS)))  # ties: the fewest turns
        if math.isfinite(ahead) and ahead <= scores[best] + self.tolerance and ahead < here:
            return Action.FORWARD
        if not math.isfinite(scores[best]):
            return Action.LEFT  # nothing reachable: turn on the spot until something opens up
        return Action.LEFT if self.TURNS[best] > 0 else Action.RIGHT

    def observe(self, action: Action, collided: bool, yaw_before: float) -> None:
        """Tell the follower how its last action went."""
        if action is Action.FORWARD:
            self._blocked_yaw = yaw_before if collided else None

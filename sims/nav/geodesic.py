"""Geodesic distance to a goal that is defined everywhere, for scoring episodes (Habitat's d_g
and SoftSPL need it after every step, even when the robot ends against a wall). Map frame, metres."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from sims.nav.episodes import geodesic_distance_map, sample_distance_map
from sims.world.types import OccupancyGrid

__all__ = ["GeodesicField"]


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

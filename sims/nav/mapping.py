"""Occupancy mapping from depth images in the *estimated* world frame.

Camera model: pinhole with `CameraIntrinsics`, OpenCV pixel convention (pixel (u, v) with integer
coordinates is a pixel centre; u grows to the right, v downwards), optical axis along the body x
axis, no tilt, at `mount_height` above the floor and `camera_forward_offset` ahead of the body
origin. Depth is the planar depth along the optical axis in metres (the z-buffer's linearised
value), 0 where invalid. Body frame REP-103: x forward, y left, z up.

A back-projected point is
- an obstacle when its height above the floor lies in [min_obstacle_height, max_obstacle_height];
- floor (observed free) when it is lower than min_obstacle_height;
- ignored when higher (it passes over the robot).
Each subsampled image column is one ray in the floor plane; the part of that ray between the
nearest floor range the camera can see (below it the floor is out of the view, and low objects
there are hidden) and the column's first obstacle or farthest floor point is also observed free.

The map holds log-odds per cell; `occupied` thresholds them. The grid uses `OccupancyGrid`'s
convention: row index grows with y, column index with x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sims.world.types import CameraIntrinsics, OccupancyGrid


@dataclass(frozen=True)
class MapperConfig:
    """Tunables of `EgocentricMapper` (metres unless stated)."""

    resolution: float = 0.05
    """Cell size."""
    size_m: float = 40.0
    """Side of the square map, centred on `center` at reset."""
    pixel_stride: int = 4
    """Use every n-th pixel in both image axes (341x192 -> 86x48 points)."""
    min_obstacle_height: float = 0.10
    """Points lower than this above the floor are floor (depth noise and floor texture stay below)."""
    max_obstacle_height: float = 1.20
    """Points higher than this clear the robot (camera at 0.88 m; the body ends just above it)."""
    max_range: float = 5.0
    """Points farther than this (in the floor plane) are dropped: depth noise grows as d^2 and a
    heading error moves far points most."""
    camera_forward_offset: float = 0.0
    """Camera position ahead of the body origin along body x."""
    log_odds_hit: float = 0.85
    """Added to a cell with an obstacle point in this frame."""
    log_odds_free: float = 0.4
    """Subtracted from a cell observed free in this frame (weaker than a hit: thin obstacles win)."""
    log_odds_min: float = -2.0
    log_odds_max: float = 3.5
    """Clamps, so that a cell can change its mind within a few frames."""
    occupied_threshold: float = 0.5
    """A cell is occupied when its log-odds exceed this (one hit suffices)."""


class EgocentricMapper:
    """A fixed-size 2-D log-odds occupancy map fed by depth images and estimated poses."""

    def __init__(self, camera: CameraIntrinsics, config: MapperConfig | None = None) -> None:
        self.camera = camera
        self.config = MapperConfig() if config is None else config
        _validate(self.config)
        cfg = self.config
        stride = cfg.pixel_stride
        self._us = np.arange(0, camera.width, stride)
        self._vs = np.arange(0, camera.height, stride)
        # Per-pixel direction per metre of depth: body y (left) and height change.
        self._a_y = (-(self._us - camera.cx) / camera.fx)[None, :]
        self._a_z = (-(self._vs - camera.cy) / camera.fy)[:, None]
        # Horizontal range per metre of depth for each column.
        self._range_per_depth = np.sqrt(1.0 + self._a_y ** 2)
        self._col_dir = np.stack([1.0 / self._range_per_depth[0], self._a_y[0] / self._range_per_depth[0]], axis=1)
        # The bottom image row sees the floor no closer than this; nearer low objects are hidden.
        lowest = (camera.height - 1 - camera.cy) / camera.fy
        self.near_floor_range = camera.mount_height / lowest if lowest > 0 else math.inf
        n_free = int(max(0.0, cfg.max_range - self.near_floor_range) / cfg.resolution) + 1
        self._free_samples = self.near_floor_range + cfg.resolution * np.arange(n_free)
        self.reset()

    def reset(self, size_m: float | None = None, center: ArrayLike = (0.0, 0.0)) -> None:
        """Clear the map; make it `size_m` (default `config.size_m`) square around `center` (m)."""
        size = self.config.size_m if size_m is None else float(size_m)
        if not math.isfinite(size) or size <= 0:
            raise ValueError(f"size_m must be positive, got {size_m}")
        n = int(math.ceil(size / self.config.resolution))
        cx, cy = (float(v) for v in np.asarray(center, dtype=float).reshape(2))
        half = 0.5 * n * self.config.resolution
        self.origin = (cx - half, cy - half)
        self.log_odds = np.zeros((n, n), dtype=np.float32)
        self.observed = np.zeros((n, n), dtype=bool)

    @property
    def resolution(self) -> float:
        """Cell size, metres."""
        return self.config.resolution

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the map."""
        return self.log_odds.shape

    @property
    def occupied(self) -> np.ndarray:
        """(rows, cols) bool, True where the log-odds exceed `occupied_threshold`."""
        return self.log_odds > self.config.occupied_threshold

    def grid(self) -> OccupancyGrid:
        """The current occupancy as an `OccupancyGrid` in the estimated world frame."""
        return OccupancyGrid(occupied=self.occupied, resolution=self.resolution, origin=self.origin)

    def world_to_cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) int arrays of the cells containing world points xy (N, 2)."""
        res = self.config.resolution
        cols = np.floor((xy[..., 0] - self.origin[0]) / res).astype(np.int64)
        rows = np.floor((xy[..., 1] - self.origin[1]) / res).astype(np.int64)
        return rows, cols

    def update(self, depth: np.ndarray, pose: ArrayLike) -> None:
        """Fuse one depth image (H, W) float metres, 0 = invalid, taken at body pose (x, y, yaw)."""
        cam = self.camera
        if depth.shape != (cam.height, cam.width):
            raise ValueError(f"depth must have shape {(cam.height, cam.width)}, got {depth.shape}")
        px, py, yaw = _as_pose(pose)
        cfg = self.config
        d = depth[self._vs[:, None], self._us[None, :]].astype(np.float64)
        valid = np.isfinite(d) & (d > 0.0)
        d = np.where(valid, d, 0.0)
        height = cam.mount_height + self._a_z * d
        rng = d * self._range_per_depth
        valid &= rng <= cfg.max_range
        is_obs = valid & (height >= cfg.min_obstacle_height) & (height <= cfg.max_obstacle_height)
        is_floor = valid & (height < cfg.min_obstacle_height)

        c, s = math.cos(yaw), math.sin(yaw)
        cam_x = px + c * cfg.camera_forward_offset
        cam_y = py + s * cfg.camera_forward_offset
        bx = d[is_obs | is_floor]
        by = (self._a_y * d)[is_obs | is_floor]
        wx = cam_x + c * bx - s * by
        wy = cam_y + s * bx + c * by
        kind_obs = is_obs[is_obs | is_floor]
        obs_idx = self._flat_indices(wx[kind_obs], wy[kind_obs])
        floor_idx = self._flat_indices(wx[~kind_obs], wy[~kind_obs])

        # Column rays: free between the near floor range and the first obstacle / last floor point.
        first_obs = np.where(is_obs, rng, np.inf).min(axis=0)
        last_floor = np.where(is_floor, rng, 0.0).max(axis=0)
        extent = np.minimum(first_obs - 1.5 * cfg.resolution, last_floor)
        ray_mask = self._free_samples[None, :] < extent[:, None]
        cols, k = np.nonzero(ray_mask)
        if cols.size:
            dist = self._free_samples[k]
            fx_b = self._col_dir[cols, 0] * dist
            fy_b = self._col_dir[cols, 1] * dist
            ray_idx = self._flat_indices(cam_x + c * fx_b - s * fy_b, cam_y + s * fx_b + c * fy_b)
            free_idx = np.concatenate([floor_idx, ray_idx])
        else:
            free_idx = floor_idx

        obs_idx = np.unique(obs_idx)
        free_idx = np.setdiff1d(free_idx, obs_idx, assume_unique=False)
        flat = self.log_odds.reshape(-1)
        seen = self.observed.reshape(-1)
        flat[obs_idx] = np.minimum(flat[obs_idx] + cfg.log_odds_hit, cfg.log_odds_max)
        flat[free_idx] = np.maximum(flat[free_idx] - cfg.log_odds_free, cfg.log_odds_min)
        seen[obs_idx] = True
        seen[free_idx] = True

    def mark_obstacle(self, xy: ArrayLike) -> np.ndarray:
        """Force world points xy (N, 2), metres, to occupied (e.g. a bump the camera did not see).
        Returns the flat indices (into `log_odds.reshape(-1)`) of the cells it set."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        idx = self._flat_indices(pts[:, 0], pts[:, 1])
        self.log_odds.reshape(-1)[idx] = self.config.log_odds_max
        self.observed.reshape(-1)[idx] = True
        return idx

    def forget(self, cells: np.ndarray) -> None:
        """Return the cells where the boolean mask `cells` (the map's shape) is true to unknown:
        log-odds 0, not observed."""
        cells = np.asarray(cells, dtype=bool)
        if cells.shape != self.log_odds.shape:
            raise ValueError(f"cells: expected a mask of shape {self.log_odds.shape}, got {cells.shape}")
        self.log_odds[cells] = 0.0
        self.observed[cells] = False

    def mark_free_disk(self, center_xy: ArrayLike, radius: float) -> None:
        """Force cells whose centres lie within `radius` (m) of `center_xy` to free (the robot's own
        footprint: it stands there, so nothing else does)."""
        cx, cy = (float(v) for v in np.asarray(center_xy, dtype=float).reshape(2))
        res = self.config.resolution
        r_cells = int(math.ceil(radius / res)) + 1
        row0, col0 = self.world_to_cell(np.array([cx, cy]))
        rows = np.arange(row0 - r_cells, row0 + r_cells + 1)
        cols = np.arange(col0 - r_cells, col0 + r_cells + 1)
        rows = rows[(rows >= 0) & (rows < self.shape[0])]
        cols = cols[(cols >= 0) & (cols < self.shape[1])]
        if rows.size == 0 or cols.size == 0:
            return
        yc = self.origin[1] + (rows + 0.5) * res
        xc = self.origin[0] + (cols + 0.5) * res
        inside = (xc[None, :] - cx) ** 2 + (yc[:, None] - cy) ** 2 <= radius ** 2
        block = self.log_odds[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
        block[inside] = np.minimum(block[inside], self.config.log_odds_min)
        self.observed[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] |= inside

    def _flat_indices(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        res = self.config.resolution
        cols = np.floor((x - self.origin[0]) / res).astype(np.int64)
        rows = np.floor((y - self.origin[1]) / res).astype(np.int64)
        n_rows, n_cols = self.log_odds.shape
        keep = (rows >= 0) & (rows < n_rows) & (cols >= 0) & (cols < n_cols)
        return rows[keep] * n_cols + cols[keep]


def _as_pose(pose: ArrayLike) -> tuple[float, float, float]:
    arr = np.asarray(pose, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"pose must be a finite (x, y, yaw), got {pose!r}")
    return float(arr[0]), float(arr[1]), float(arr[2])


def _validate(cfg: MapperConfig) -> None:
    if cfg.resolution <= 0:
        raise ValueError(f"resolution must be positive, got {cfg.resolution}")
    if cfg.pixel_stride < 1:
        raise ValueError(f"pixel_stride must be >= 1, got {cfg.pixel_stride}")
    if not cfg.min_obstacle_height < cfg.max_obstacle_height:
        raise ValueError("min_obstacle_height must be below max_obstacle_height")
    if cfg.max_range <= 0:
        raise ValueError(f"max_range must be positive, got {cfg.max_range}")
    if not cfg.log_odds_min < 0 < cfg.log_odds_max:
        raise ValueError("log_odds_min must be negative and log_odds_max positive")

"""Geodesic distances and PointGoal episode sampling.

Geodesic distances come from fast marching (scikit-fmm) on an occupancy grid, normally the scene's
grid inflated by the robot radius, so they are the lengths of paths the robot centre can follow.
Episodes follow Habitat's PointNav recipe: start and goal in the largest navigable component,
geodesic distance in [1, 30] m, and pairs that are nearly straight (geodesic / euclidean < 1.1)
kept only with probability 20 (ratio - 0.98)^2. All randomness comes from explicit seeds.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict

import numpy as np
from scipy import ndimage

from sims.world.config import SimConfig
from sims.world.scene import scene_geometry, scene_seeds
from sims.world.types import Episode, OccupancyGrid, Split

MIN_GEODESIC = 1.0  # m
MAX_GEODESIC = 30.0  # m
RATIO_THRESHOLD = 1.1  # geodesic / euclidean below which pairs are thinned out


def _check_xy(name: str, xy) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in xy)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair of numbers (x, y) in metres, got {xy!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{name} must be finite, got {xy!r}")
    return x, y


def geodesic_distance_map(grid: OccupancyGrid, goal_xy: tuple[float, float]) -> np.ndarray:
    """Geodesic distance (m) from every cell centre of `grid` to `goal_xy`, by fast marching.

    Occupied cells and cells that cannot reach the goal are inf. The front starts from a small
    circle (1.5 cells) around the exact goal position, so distances are measured to the goal point
    itself, not to a cell centre. A goal inside an occupied cell frees that one cell.
    """
    import skfmm

    gx, gy = _check_xy("goal_xy", goal_xy)
    res = grid.resolution
    rows, cols = grid.occupied.shape
    gr, gc = grid.world_to_cell(gx, gy)
    if not (0 <= gr < rows and 0 <= gc < cols):
        raise ValueError(f"goal_xy {goal_xy!r} lies outside the grid")
    xc = grid.origin[0] + (np.arange(cols) + 0.5) * res
    yc = grid.origin[1] + (np.arange(rows) + 0.5) * res
    euclid = np.hypot(xc[None, :] - gx, yc[:, None] - gy)
    r0 = 1.5 * res
    phi = euclid - r0
    phi[gr, gc] = min(phi[gr, gc], -0.5 * res)  # the goal's own cell is always inside the front
    mask = grid.occupied.copy()
    mask[gr, gc] = False
    dist = skfmm.distance(np.ma.MaskedArray(phi, mask), dx=res)
    out = np.asarray(np.ma.filled(dist, np.inf), dtype=np.float64) + r0
    out[np.ma.getmaskarray(dist)] = np.inf
    inside = (phi < 0) & ~mask
    # inside the start circle the euclidean distance is exact
    out[inside] = euclid[inside]
    return out


def sample_distance_map(grid: OccupancyGrid, dist_map: np.ndarray, xy: tuple[float, float]) -> float:
    """Value of a distance map at world point `xy`: bilinear between the four surrounding cell
    centres when all are finite, else the value of the cell that contains the point."""
    x, y = _check_xy("xy", xy)
    res = grid.resolution
    fx = (x - grid.origin[0]) / res - 0.5
    fy = (y - grid.origin[1]) / res - 0.5
    c0, r0 = int(math.floor(fx)), int(math.floor(fy))
    rows, cols = dist_map.shape
    if 0 <= r0 and r0 + 1 < rows and 0 <= c0 and c0 + 1 < cols:
        quad = dist_map[r0:r0 + 2, c0:c0 + 2]
        if np.all(np.isfinite(quad)):
            wx, wy = fx - c0, fy - r0
            top = quad[0, 0] * (1 - wx) + quad[0, 1] * wx
            bottom = quad[1, 0] * (1 - wx) + quad[1, 1] * wx
            return float(top * (1 - wy) + bottom * wy)
    r, c = grid.world_to_cell(x, y)
    if 0 <= r < rows and 0 <= c < cols:
        return float(dist_map[r, c])
    return math.inf


def geodesic_distance(grid: OccupancyGrid, a_xy: tuple[float, float], b_xy: tuple[float, float]) -> float:
    """Geodesic distance (m) from `a_xy` to `b_xy` on `grid`; inf if unreachable."""
    return sample_distance_map(grid, geodesic_distance_map(grid, b_xy), a_xy)


def largest_component(grid: OccupancyGrid) -> np.ndarray:
    """Boolean mask of the largest 4-connected set of free cells (4-connected, as fast marching
    propagates)."""
    labels, n = ndimage.label(~grid.occupied)
    if n == 0:
        return np.zeros_like(grid.occupied)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return labels == int(np.argmax(sizes))


def keep_probability(ratio: float) -> float:
    """Habitat's acceptance probability of a start/goal pair with geodesic/euclidean `ratio`."""
    if ratio >= RATIO_THRESHOLD:
        return 1.0
    return min(1.0, 20.0 * (ratio - 0.98) ** 2)


def sample_episode(grid: OccupancyGrid, rng: np.random.Generator, *, episode_id: int = 0,
                   split: Split = Split.TRAIN, scene_seed: int = 0,
                   min_geodesic: float = MIN_GEODESIC, max_geodesic: float = MAX_GEODESIC,
                   max_goal_tries: int = 50, starts_per_goal: int = 40) -> Episode:
    """One episode on the inflated `grid`: goal and start at cell centres of its largest free
    component, yaw uniform in [-pi, pi), Habitat's distance and ratio rules."""
    if not 0.0 < min_geodesic <= max_geodesic:
        raise ValueError(f"need 0 < min_geodesic <= max_geodesic, got {min_geodesic}, {max_geodesic}")
    cells = np.argwhere(largest_component(grid))
    if len(cells) < 2:
        raise ValueError(f"scene {scene_seed}: the grid has no navigable area")
    for _ in range(max_goal_tries):
        gr, gc = cells[rng.integers(len(cells))]
        goal = grid.cell_to_world(int(gr), int(gc))
        dist = geodesic_distance_map(grid, goal)
        picks = cells[rng.integers(len(cells), size=starts_per_goal)]
        accept = rng.random(starts_per_goal)
        for (sr, sc), u in zip(picks, accept):
            g = float(dist[sr, sc])
            if not min_geodesic <= g <= max_geodesic:
                continue
            start = grid.cell_to_world(int(sr), int(sc))
            euclid = math.hypot(start[0] - goal[0], start[1] - goal[1])
            if u > keep_probability(g / max(euclid, 1e-9)):
                continue
            yaw = float(rng.uniform(-math.pi, math.pi))
            return Episode(episode_id=int(episode_id), split=Split(split), scene_seed=int(scene_seed),
                           start=(float(start[0]), float(start[1]), yaw),
                           goal=(float(goal[0]), float(goal[1])), geodesic_distance=g)
    raise ValueError(f"scene {scene_seed}: no start/goal pair with geodesic distance in "
                     f"[{min_geodesic}, {max_geodesic}] m found")


def episode_list(split: Split | str, n: int, seed: int = 0, *, episodes_per_scene: int = 1,
                 config: SimConfig | None = None) -> list[Episode]:
    """A fixed list of `n` episodes of `split` (the same call always gives the same list).

    Episode i lives in scene seed `scene_seeds(split)[(i // episodes_per_scene) % len]`, so the
    list cycles through the split's scenes, `episodes_per_scene` consecutive episodes per scene
    (consecutive episodes in one scene let `PointNavEnv` skip rebuilding it). Episode i is drawn
    from its own seed (seed, split, i), so a shorter list is a prefix of a longer one.
    """
    split = Split(split)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if episodes_per_scene < 1:
        raise ValueError(f"episodes_per_scene must be >= 1, got {episodes_per_scene}")
    cfg = config or SimConfig()
    seeds = scene_seeds(split)
    out = []
    for i in range(n):
        scene_seed = seeds[(i // episodes_per_scene) % len(seeds)]
        _, _, inflated = scene_geometry(scene_seed, cfg)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), split.code, i]))
        out.append(sample_episode(inflated, rng, episode_id=i, split=split, scene_seed=scene_seed))
    return out


def save_episodes(episodes: list[Episode], path: str | os.PathLike) -> None:
    """Write episodes to a JSON file (a list of objects with the Episode fields)."""
    rows = []
    for ep in episodes:
        row = asdict(ep)
        row["split"] = Split(ep.split).value
        rows.append(row)
    with open(path, "w", encoding="utf-8") as f:
        json.dump({"episodes": rows}, f, indent=1)


def load_episodes(path: str | os.PathLike) -> list[Episode]:
    """Read episodes written by `save_episodes`."""
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    rows = data["episodes"] if isinstance(data, dict) else data
    out = []
    for row in rows:
        try:
            out.append(Episode(episode_id=int(row["episode_id"]), split=Split(row["split"]),
                               scene_seed=int(row["scene_seed"]), start=tuple(float(v) for v in row["start"]),
                               goal=tuple(float(v) for v in row["goal"]),
                               geodesic_distance=float(row["geodesic_distance"])))
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"path {os.fspath(path)!r}: bad episode entry {row!r}: {err}") from None
    return out

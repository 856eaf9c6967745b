"""Geodesic distances (fast marching against Dijkstra) and PointGoal episode lists."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

pytest.importorskip("skfmm")

from sims.nav.episodes import (
    MAX_GEODESIC,
    MIN_GEODESIC,
    episode_list,
    geodesic_distance,
    geodesic_distance_map,
    keep_probability,
    largest_component,
    load_episodes,
    sample_episode,
    save_episodes,
)
from sims.world.scene import scene_geometry, scene_seeds
from sims.world.types import Episode, OccupancyGrid, Split


def dijkstra_8(grid: OccupancyGrid, source: tuple[int, int]) -> np.ndarray:
    """Shortest 8-connected path lengths (m) between free cell centres, without cutting corners
    (a diagonal move needs both cells it passes between to be free, as a 4-neighbour front does)."""
    free = ~grid.occupied
    rows, cols = free.shape
    ids = np.arange(rows * cols).reshape(rows, cols)
    src, dst, w = [], [], []
    for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        if dr and dc:
            a &= free[r0 + dr:r1 + dr, c0:c1] & free[r0:r1, c0 + dc:c1 + dc]
        src.append(ids[r0:r1, c0:c1][a])
        dst.append(ids[r0 + dr:r1 + dr, c0 + dc:c1 + dc][a])
        w.append(np.full(int(a.sum()), math.hypot(dr, dc) * grid.resolution))
    src, dst, w = np.concatenate(src), np.concatenate(dst), np.concatenate(w)
    graph = coo_matrix((w, (src, dst)), shape=(rows * cols, rows * cols)).tocsr()
    return dijkstra(graph, directed=False, indices=int(ids[source])).reshape(rows, cols)


@pytest.mark.parametrize("scene_seed", [0, 5])
def test_fast_marching_between_euclidean_and_dijkstra(scene_seed: int) -> None:
    _, _, grid = scene_geometry(scene_seed)
    cells = np.argwhere(largest_component(grid))
    rng = np.random.default_rng(scene_seed)
    goal_cell = tuple(cells[rng.integers(len(cells))])
    goal = grid.cell_to_world(*goal_cell)
    fmm = geodesic_distance_map(grid, goal)
    dij = dijkstra_8(grid, goal_cell)
    reach = np.isfinite(dij)
    # the same cells are reachable, and occupied cells are inf
    assert np.array_equal(np.isfinite(fmm), reach)
    assert np.all(np.isinf(fmm[grid.occupied & ~np.isfinite(dij)]))
    rows, cols = np.nonzero(reach)
    xs = grid.origin[0] + (cols + 0.5) * grid.resolution
    ys = grid.origin[1] + (rows + 0.5) * grid.resolution
    euclid = np.hypot(xs - goal[0], ys - goal[1])
    f, d = fmm[reach], dij[reach]
    tol = grid.resolution
    assert np.all(f <= d + tol), float(np.max(f - d))
    assert np.all(f >= euclid - tol), float(np.max(euclid - f))
    # where a wall is in the way the geodesic is clearly longer than the straight line
    assert np.max(f - euclid) > 1.0


def test_geodesic_distance_between_points() -> None:
    _, _, grid = scene_geometry(0)
    cells = np.argwhere(largest_component(grid))
    a = grid.cell_to_world(*cells[10])
    b = grid.cell_to_world(*cells[-10])
    g = geodesic_distance(grid, a, b)
    assert math.hypot(a[0] - b[0], a[1] - b[1]) - 1e-9 <= g < math.inf
    # nearly symmetric (fast marching is run from the second point)
    assert geodesic_distance(grid, b, a) == pytest.approx(g, rel=0.02)
    assert geodesic_distance(grid, a, a) == pytest.approx(0.0, abs=1e-9)
    blocked = tuple(grid.cell_to_world(*np.argwhere(grid.occupied)[0]))
    assert geodesic_distance(grid, blocked, b) == math.inf
    with pytest.raises(ValueError, match="goal_xy"):
        geodesic_distance_map(grid, (float("nan"), 0.0))
    with pytest.raises(ValueError, match="goal_xy"):
        geodesic_distance_map(grid, (1e6, 0.0))


def test_keep_probability_follows_habitat() -> None:
    assert keep_probability(1.0) == pytest.approx(20 * 0.02**2)
    assert keep_probability(1.05) == pytest.approx(20 * 0.07**2)
    assert keep_probability(1.1) == 1.0 and keep_probability(2.0) == 1.0


def test_episode_list_is_fixed_and_valid() -> None:
    eps = episode_list(Split.VAL, 12, seed=0, episodes_per_scene=3)
    assert eps == episode_list("val", 12, seed=0, episodes_per_scene=3)
    assert eps[:5] == episode_list(Split.VAL, 5, seed=0, episodes_per_scene=3)
    assert eps != episode_list(Split.VAL, 12, seed=1, episodes_per_scene=3)
    seeds = scene_seeds(Split.VAL)
    assert [e.scene_seed for e in eps] == [seeds[i // 3] for i in range(12)]
    assert [e.episode_id for e in eps] == list(range(12))
    for ep in eps:
        assert ep.split is Split.VAL
        assert MIN_GEODESIC <= ep.geodesic_distance <= MAX_GEODESIC
        _, _, grid = scene_geometry(ep.scene_seed)
        comp = largest_component(grid)
        assert comp[grid.world_to_cell(*ep.start[:2])] and comp[grid.world_to_cell(*ep.goal)]
        assert -math.pi <= ep.start[2] <= math.pi
        assert geodesic_distance(grid, ep.start[:2], ep.goal) == pytest.approx(ep.geodesic_distance, abs=1e-6)


def test_episode_list_cycles_through_the_scenes() -> None:
    eps = episode_list(Split.TRAIN, 6)
    assert [e.scene_seed for e in eps] == list(range(6))
    assert all(MIN_GEODESIC <= e.geodesic_distance <= MAX_GEODESIC for e in eps)
    with pytest.raises(ValueError, match="n must"):
        episode_list(Split.TRAIN, -1)
    with pytest.raises(ValueError):
        episode_list("holdout", 1)


def test_sampling_prefers_non_straight_pairs() -> None:
    _, _, grid = scene_geometry(11000)
    rng = np.random.default_rng(0)
    ratios = []
    for i in range(40):
        ep = sample_episode(grid, rng, episode_id=i, split=Split.TEST, scene_seed=11000)
        euclid = math.hypot(ep.start[0] - ep.goal[0], ep.start[1] - ep.goal[1])
        ratios.append(ep.geodesic_distance / euclid)
    ratios = np.array(ratios)
    assert np.all(ratios >= 1.0 - 0.02)
    assert np.mean(ratios < 1.1) < 0.6  # near-straight pairs are thinned out
    with pytest.raises(ValueError, match="min_geodesic"):
        sample_episode(grid, rng, min_geodesic=5.0, max_geodesic=1.0)


def test_save_and_load_round_trip(tmp_path) -> None:
    eps = episode_list(Split.TEST, 3)
    path = tmp_path / "episodes.json"
    save_episodes(eps, path)
    assert load_episodes(path) == eps
    path.write_text('{"episodes": [{"episode_id": 0}]}')
    with pytest.raises(ValueError, match="bad episode"):
        load_episodes(path)
    one = Episode(1, Split.TRAIN, 4, (1.0, 2.0, 0.5), (3.0, 4.0), 2.5)
    save_episodes([one], path)
    assert load_episodes(path) == [one]

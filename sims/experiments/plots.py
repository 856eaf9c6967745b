"""Top-down episode figures in the style of the paper's Figure 3: the map, start, goal, shortest
path, the true path and the estimated path (all in the scene's map frame, metres)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sims.world.types import OccupancyGrid


def plot_episode(path: str | Path, grid: OccupancyGrid, result, title: str | None = None) -> None:
    """Write a PNG of one `EpisodeResult` over its scene's occupancy grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, cols = grid.occupied.shape
    x0, y0 = grid.origin
    extent = (x0, x0 + cols * grid.resolution, y0, y0 + rows * grid.resolution)
    fig, ax = plt.subplots(figsize=(6, 6 * rows / max(cols, 1) + 0.6), dpi=100)
    ax.imshow(grid.occupied, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6,
              interpolation="nearest")
    sp = result.shortest_path
    if len(sp):
        ax.plot(sp[:, 0], sp[:, 1], color="tab:green", lw=1.5, ls="--", label="shortest path")
    ax.plot(result.true_path[:, 0], result.true_path[:, 1], color="tab:blue", lw=2, label="true path")
    ax.plot(result.est_path[:, 0], result.est_path[:, 1], color="tab:red", lw=1.5, label="estimated path")
    if result.collisions_at:
        c = result.true_path[np.array(result.collisions_at) + 1]
        ax.scatter(c[:, 0], c[:, 1], marker="x", color="black", s=25, label="collision", zorder=5)
    ax.scatter([result.start[0]], [result.start[1]], marker="o", color="tab:blue", s=60, zorder=6, label="start")
    ax.scatter([result.goal[0]], [result.goal[1]], marker="*", color="gold", edgecolor="black", s=220,
               zorder=6, label="goal")
    m = result.metrics
    ax.set_title(title or f"scene {result.scene_seed} ep {result.episode_id} [{result.mode}] "
                 f"S={m.success:.0f} SPL={m.spl:.2f} d_g={m.distance_to_goal:.2f} m", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

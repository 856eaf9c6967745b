"""PointNav evaluation measures, as Habitat defines them (Anderson et al. 2018, "On Evaluation of
Embodied Agents"; habitat-lab `habitat.tasks.nav.nav`).

All distances are metres in the scene's map frame, measured on the *true* trajectory; geodesic
distances are shortest-path lengths on the navigable (inflated) grid. Only evaluation reads these
true quantities; the agent never sees them.

Habitat's conventions that matter here:
- `distance_to_goal` is the geodesic distance from the agent's current position to the goal; the
  episode value is the one after the last step.
- the agent's path length p sums the Euclidean distances between the positions after consecutive
  steps (turns and blocked moves add nothing), starting at the start position;
- l (the shortest path length of SPL) and d_0 (SoftSPL's initial distance) are both the geodesic
  distance to the goal at reset, i.e. the episode's start-goal geodesic distance;
- the STOP action is a step: an episode that calls STOP as its 500th action may still succeed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

SUCCESS_DISTANCE = 0.36
"""Habitat PointNav success radius, metres (geodesic distance to the goal when STOP is called)."""

MAX_EPISODE_STEPS = 500
"""Habitat PointNav step limit; STOP must be called within this many actions."""


def path_length(positions: ArrayLike) -> float:
    """Length p (m) of a polyline of positions (N, 2): the sum of Euclidean segment lengths.

    `positions[0]` is the start; a single position gives 0.
    """
    pts = np.asarray(positions, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
        raise ValueError(f"positions must have shape (N>=1, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("positions must be finite")
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def success(called_stop: bool, distance_to_goal: float, num_steps: int,
            success_distance: float = SUCCESS_DISTANCE, max_steps: int = MAX_EPISODE_STEPS) -> float:
    """Success S in {0, 1}: 1 iff STOP was called, the geodesic distance to the goal at that moment is
    below `success_distance` (m, strict, as Habitat's `<`) and the episode used at most `max_steps`
    actions (STOP included)."""
    _check_distance("distance_to_goal", distance_to_goal)
    if num_steps < 0:
        raise ValueError(f"num_steps must be >= 0, got {num_steps}")
    return float(bool(called_stop) and num_steps <= max_steps and distance_to_goal < success_distance)


def spl(success_value: float, shortest_path_length: float, agent_path_length: float) -> float:
    """Success weighted by Path Length: SPL = S * l / max(p, l).

    S: success (0 or 1); l: shortest geodesic start-goal distance (m, > 0); p: the agent's path
    length (m).
    """
    _check_positive("shortest_path_length", shortest_path_length)
    _check_distance("agent_path_length", agent_path_length)
    return float(success_value) * shortest_path_length / max(agent_path_length, shortest_path_length)


def soft_spl(initial_distance_to_goal: float, final_distance_to_goal: float,
             shortest_path_length: float, agent_path_length: float) -> float:
    """SoftSPL = max(0, 1 - d_T / d_0) * l / max(p, l).

    d_0: geodesic distance to the goal at the start (m, > 0); d_T: at the end (m; inf, for a position
    off the navigable grid, gives 0); l and p as in `spl`. Needs no STOP.
    """
    _check_positive("initial_distance_to_goal", initial_distance_to_goal)
    _check_distance("final_distance_to_goal", final_distance_to_goal)
    _check_positive("shortest_path_length", shortest_path_length)
    _check_distance("agent_path_length", agent_path_length)
    soft_success = max(0.0, 1.0 - final_distance_to_goal / initial_distance_to_goal)
    return soft_success * shortest_path_length / max(agent_path_length, shortest_path_length)


def collision_count(collided: Sequence[bool]) -> int:
    """Number of steps whose motion was blocked (Habitat's `collisions.count`)."""
    return int(sum(bool(c) for c in collided))


@dataclass(frozen=True)
class TrajectoryRecord:
    """What evaluation needs from one episode, all in the true map frame.

    positions: (N+1, 2) true (x, y) at reset and after each of the N steps, metres.
    geodesic_distances: (N+1,) geodesic distance to the goal at those positions, metres.
    called_stop: whether the agent ended the episode with STOP.
    num_steps: N, actions taken, STOP included.
    collided: (N,) per-step collision flags.
    shortest_path_length: l; None means `geodesic_distances[0]` (Habitat's choice).
    """

    positions: np.ndarray
    geodesic_distances: np.ndarray
    called_stop: bool
    num_steps: int
    collided: np.ndarray
    shortest_path_length: float | None = None


class TrajectoryRecorder:
    """Builds a `TrajectoryRecord` step by step while an episode runs."""

    def __init__(self, start_xy: ArrayLike, start_geodesic_distance: float,
                 shortest_path_length: float | None = None) -> None:
        self._positions = [np.asarray(start_xy, dtype=float)[:2].copy()]
        self._geodesic = [float(start_geodesic_distance)]
        self._collided: list[bool] = []
        self._called_stop = False
        self._shortest = shortest_path_length

    def add_step(self, xy: ArrayLike, geodesic_distance: float, collided: bool, stop: bool) -> None:
        """Record the true position and geodesic distance after one action (`stop`: it was STOP)."""
        if self._called_stop:
            raise ValueError("stop: the episode already ended with STOP")
        self._positions.append(np.asarray(xy, dtype=float)[:2].copy())
        self._geodesic.append(float(geodesic_distance))
        self._collided.append(bool(collided))
        self._called_stop = bool(stop)

    def record(self) -> TrajectoryRecord:
        """The trajectory so far."""
        return TrajectoryRecord(positions=np.array(self._positions),
                                geodesic_distances=np.array(self._geodesic),
                                called_stop=self._called_stop,
                                num_steps=len(self._collided),
                                collided=np.array(self._collided, dtype=bool),
                                shortest_path_length=self._shortest)


@dataclass(frozen=True)
class EpisodeMetrics:
    """Habitat PointNav measures of one episode (distances in metres)."""

    success: float
    spl: float
    soft_spl: float
    distance_to_goal: float
    path_length: float
    collisions: int
    num_steps: int
    shortest_path_length: float


def episode_metrics(record: TrajectoryRecord, success_distance: float = SUCCESS_DISTANCE,
                    max_steps: int = MAX_EPISODE_STEPS) -> EpisodeMetrics:
    """All measures of one episode from its true trajectory."""
    positions = np.asarray(record.positions, dtype=float)
    geodesic = np.asarray(record.geodesic_distances, dtype=float)
    if geodesic.ndim != 1 or geodesic.shape[0] != positions.shape[0]:
        raise ValueError(f"geodesic_distances must have shape ({positions.shape[0]},) to match "
                         f"positions, got {geodesic.shape}")
    if record.num_steps != positions.shape[0] - 1:
        raise ValueError(f"num_steps ({record.num_steps}) must be len(positions) - 1 "
                         f"({positions.shape[0] - 1})")
    if len(record.collided) != record.num_steps:
        raise ValueError(f"collided must have {record.num_steps} entries, got {len(record.collided)}")
    p = path_length(positions)
    d0 = float(geodesic[0])
    d_t = float(geodesic[-1])
    l_shortest = d0 if record.shortest_path_length is None else float(record.shortest_path_length)
    s = success(record.called_stop, d_t, record.num_steps, success_distance, max_steps)
    return EpisodeMetrics(success=s,
                          spl=spl(s, l_shortest, p),
                          soft_spl=soft_spl(d0, d_t, l_shortest, p),
                          distance_to_goal=d_t,
                          path_length=p,
                          collisions=collision_count(record.collided),
                          num_steps=record.num_steps,
                          shortest_path_length=l_shortest)


def aggregate(metrics: Sequence[EpisodeMetrics]) -> dict[str, float]:
    """Mean of every `EpisodeMetrics` field over episodes, plus `episodes` (the count).

    Habitat reports these plain means; an infinite distance_to_goal makes its mean infinite.
    """
    if len(metrics) == 0:
        raise ValueError("metrics must hold at least one episode")
    out = {f.name: float(np.mean([getattr(m, f.name) for m in metrics])) for f in fields(EpisodeMetrics)}
    out["episodes"] = float(len(metrics))
    return out


def _check_distance(name: str, value: float) -> None:
    if math.isnan(value) or value < 0.0:
        raise ValueError(f"{name} must be a non-negative distance in metres, got {value}")


def _check_positive(name: str, value: float) -> None:
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a positive finite distance in metres, got {value}")

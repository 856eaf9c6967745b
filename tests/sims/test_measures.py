"""Habitat PointNav measures on hand-computed episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sims.nav.measures import (EpisodeMetrics, TrajectoryRecord, TrajectoryRecorder, aggregate,
                           collision_count, episode_metrics, path_length, soft_spl, spl, success)


def straight_record(goal_x: float, n_forward: int, stop: bool, collided_at: tuple[int, ...] = ()) -> TrajectoryRecord:
    """Forward steps of 0.25 m along x from the origin towards a goal at (goal_x, 0), open floor
    (geodesic = Euclidean), then STOP if `stop` (STOP is a step that does not move)."""
    xs = 0.25 * np.arange(n_forward + 1)
    if stop:
        xs = np.append(xs, xs[-1])
    positions = np.stack([xs, np.zeros_like(xs)], axis=1)
    n = len(xs) - 1
    collided = np.zeros(n, dtype=bool)
    collided[list(collided_at)] = True
    return TrajectoryRecord(positions=positions, geodesic_distances=np.abs(goal_x - xs), called_stop=stop,
                            num_steps=n, collided=collided)


def test_straight_success() -> None:
    m = episode_metrics(straight_record(goal_x=2.1, n_forward=8, stop=True))
    assert m.success == 1.0
    assert m.path_length == pytest.approx(2.0)
    assert m.shortest_path_length == pytest.approx(2.1)
    assert m.distance_to_goal == pytest.approx(0.1)
    # p < l (the goal counts as reached 0.1 m short): SPL = 2.1 / max(2.0, 2.1) = 1.
    assert m.spl == pytest.approx(1.0)
    assert m.soft_spl == pytest.approx((1 - 0.1 / 2.1) * 1.0)
    assert m.num_steps == 9 and m.collisions == 0


def test_stop_far_from_goal_fails() -> None:
    m = episode_metrics(straight_record(goal_x=3.0, n_forward=4, stop=True, collided_at=(1, 3)))
    assert m.success == 0.0 and m.spl == 0.0
    assert m.distance_to_goal == pytest.approx(2.0)
    assert m.soft_spl == pytest.approx(1.0 / 3.0)  # (1 - 2/3) * 3 / max(1, 3)
    assert m.collisions == 2


def test_detour_twice_the_shortest_path_halves_spl() -> None:
    # Goal at (2, 0) behind a thin wall the robot walks around: (0,0) -> (0,1) -> (2,1) -> (2,0).
    positions = np.array([[0, 0], [0, 1], [1, 1], [2, 1], [2, 0], [2, 0]], dtype=float)
    geodesic = np.array([2.0, 3.0, 2.0, 1.0, 0.0, 0.0])
    record = TrajectoryRecord(positions=positions, geodesic_distances=geodesic, called_stop=True,
                              num_steps=5, collided=np.zeros(5, dtype=bool))
    m = episode_metrics(record)
    assert m.path_length == pytest.approx(4.0)
    assert m.success == 1.0
    assert m.spl == pytest.approx(0.5)
    assert m.soft_spl == pytest.approx(0.5)


def test_no_stop_has_zero_success_but_soft_spl() -> None:
    m = episode_metrics(straight_record(goal_x=2.1, n_forward=8, stop=False))
    assert m.success == 0.0 and m.spl == 0.0
    assert m.soft_spl == pytest.approx(1 - 0.1 / 2.1)
    assert m.soft_spl > 0.95


def test_success_boundaries() -> None:
    assert success(True, 0.3599, 500) == 1.0
    assert success(True, 0.36, 10) == 0.0  # Habitat's test is strict
    assert success(True, 0.1, 501) == 0.0  # over the step limit
    assert success(False, 0.0, 10) == 0.0
    assert success(True, 0.5, 10, success_distance=0.6) == 1.0


def test_formulas_directly() -> None:
    assert spl(1.0, 3.0, 4.0) == pytest.approx(0.75)
    assert spl(1.0, 3.0, 1.0) == pytest.approx(1.0)
    assert soft_spl(4.0, 1.0, 4.0, 8.0) == pytest.approx(0.75 * 0.5)
    assert soft_spl(4.0, 6.0, 4.0, 8.0) == 0.0  # ended farther than it started
    assert soft_spl(4.0, math.inf, 4.0, 8.0) == 0.0
    assert path_length([[0, 0], [3, 4], [3, 4], [0, 0]]) == pytest.approx(10.0)
    assert path_length([[1.0, 1.0]]) == 0.0
    assert collision_count([True, False, True, True]) == 3


def test_shortest_path_length_overrides_initial_distance() -> None:
    rec = straight_record(goal_x=2.0, n_forward=8, stop=True)
    rec = TrajectoryRecord(rec.positions, rec.geodesic_distances, rec.called_stop, rec.num_steps,
                           rec.collided, shortest_path_length=1.0)
    m = episode_metrics(rec)
    assert m.spl == pytest.approx(0.5)  # 1 / max(2, 1)
    assert m.soft_spl == pytest.approx(0.5)  # d_0 stays the initial geodesic distance (2 m)


def test_recorder_builds_the_record() -> None:
    rec = TrajectoryRecorder(start_xy=(0.0, 0.0), start_geodesic_distance=1.0)
    rec.add_step((0.25, 0.0), 0.75, collided=False, stop=False)
    rec.add_step((0.25, 0.0), 0.75, collided=True, stop=False)
    rec.add_step((0.5, 0.0), 0.5, collided=False, stop=False)
    rec.add_step((0.5, 0.0), 0.5, collided=False, stop=True)
    with pytest.raises(ValueError, match="stop"):
        rec.add_step((0.5, 0.0), 0.5, collided=False, stop=True)
    m = episode_metrics(rec.record())
    assert (m.num_steps, m.collisions, m.success) == (4, 1, 0.0)
    assert m.path_length == pytest.approx(0.5)
    assert m.soft_spl == pytest.approx(0.5)


def test_aggregate_means() -> None:
    a = episode_metrics(straight_record(goal_x=2.1, n_forward=8, stop=True))
    b = episode_metrics(straight_record(goal_x=3.0, n_forward=4, stop=True, collided_at=(1, 3)))
    out = aggregate([a, b])
    assert out["episodes"] == 2.0
    assert out["success"] == pytest.approx(0.5)
    assert out["spl"] == pytest.approx(0.5)
    assert out["soft_spl"] == pytest.approx(0.5 * ((1 - 0.1 / 2.1) + 1 / 3))
    assert out["distance_to_goal"] == pytest.approx(1.05)
    assert out["collisions"] == pytest.approx(1.0)
    assert set(out) == {f for f in EpisodeMetrics.__dataclass_fields__} | {"episodes"}


def test_bad_input_names_the_argument() -> None:
    with pytest.raises(ValueError, match="shortest_path_length"):
        spl(1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="initial_distance_to_goal"):
        soft_spl(0.0, 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="distance_to_goal"):
        success(True, float("nan"), 3)
    with pytest.raises(ValueError, match="positions"):
        path_length(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="metrics"):
        aggregate([])
    rec = straight_record(goal_x=2.0, n_forward=2, stop=False)
    with pytest.raises(ValueError, match="geodesic_distances"):
        episode_metrics(TrajectoryRecord(rec.positions, rec.geodesic_distances[:-1], False, 2, rec.collided))

"""Tests of fusion.metrics on hand-computed trajectories (poses (x, y, yaw), metres/radians)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from fusion import se2
from fusion.metrics import (
    Alignment,
    AteResult,
    RpeResult,
    ate,
    chi2_band,
    nees,
    nis,
    pose_error,
    rpe,
)


def straight_line(n: int = 5) -> np.ndarray:
    """n poses 1 m apart along +x, heading 0."""
    return np.column_stack((np.arange(n, dtype=float), np.zeros(n), np.zeros(n)))


def random_trajectory(rng: np.random.Generator, n: int = 40) -> np.ndarray:
    """A random walk of body-frame increments, so that headings and positions are coupled."""
    poses = [np.array([0.0, 0.0, 0.0])]
    for _ in range(n - 1):
        inc = np.array([rng.uniform(0.2, 1.0), rng.normal(0.0, 0.1), rng.normal(0.0, 0.3)])
        poses.append(se2.compose(poses[-1], inc))
    return np.array(poses)


def transform_trajectory(t: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Apply the rigid transform t on the left of every pose."""
    return np.array([se2.compose(t, p) for p in poses])


# --- ATE ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("align", [Alignment.NONE, Alignment.SE2])
def test_ate_identical_trajectories_is_zero(align: Alignment) -> None:
    gt = straight_line()
    res = ate(gt.copy(), gt, align=align)
    assert isinstance(res, AteResult)
    for value in (res.trans_rmse, res.trans_mean, res.trans_median, res.trans_max, res.yaw_rmse):
        assert value == pytest.approx(0.0, abs=1e-12)
    assert res.trans_errors.shape == (5,)
    np.testing.assert_allclose(res.trans_errors, 0.0, atol=1e-12)
    np.testing.assert_allclose(res.alignment, 0.0, atol=1e-12)


def test_ate_constant_offset() -> None:
    gt = straight_line()
    est = gt + np.array([0.3, 0.4, 0.0])

    res = ate(est, gt)
    # A 3-4-5 triangle: every pose is 0.5 m off.
    assert res.trans_rmse == pytest.approx(0.5, abs=1e-12)
    assert res.trans_mean == pytest.approx(0.5, abs=1e-12)
    assert res.trans_median == pytest.approx(0.5, abs=1e-12)
    assert res.trans_max == pytest.approx(0.5, abs=1e-12)
    assert res.yaw_rmse == 0.0
    np.testing.assert_allclose(res.trans_errors, 0.5, atol=1e-12)
    np.testing.assert_array_equal(res.alignment, np.zeros(3))

    aligned = ate(est, gt, align=Alignment.SE2)
    assert aligned.trans_rmse == pytest.approx(0.0, abs=1e-12)
    assert aligned.yaw_rmse == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(aligned.alignment, [-0.3, -0.4, 0.0], atol=1e-12)


def test_ate_rotated_90_degrees_about_origin() -> None:
    gt = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.5], [3.0, 1.0, 1.0], [3.0, 2.0, 2.0]])
    # Rotating by +90 deg about the origin: (x, y) -> (-y, x) and yaw -> yaw + pi/2.
    est = np.column_stack((-gt[:, 1], gt[:, 0], gt[:, 2] + math.pi / 2))

    res = ate(est, gt)
    # A point at radius r rotated by 90 deg moves by r * sqrt(2).
    radii = np.hypot(gt[:, 0], gt[:, 1])
    np.testing.assert_allclose(res.trans_errors, math.sqrt(2.0) * radii, atol=1e-12)
    assert res.trans_max == pytest.approx(math.sqrt(2.0) * math.sqrt(13.0), abs=1e-12)
    assert res.yaw_rmse == pytest.approx(math.pi / 2, abs=1e-12)
    np.testing.assert_allclose(res.yaw_errors, math.pi / 2, atol=1e-12)

    aligned = ate(est, gt, align=Alignment.SE2)
    assert aligned.trans_rmse == pytest.approx(0.0, abs=1e-12)
    assert aligned.trans_max == pytest.approx(0.0, abs=1e-12)
    assert aligned.yaw_rmse == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(aligned.alignment, [0.0, 0.0, -math.pi / 2], atol=1e-12)


def test_ate_statistics_hand_computed() -> None:
    gt = np.zeros((4, 3))
    est = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [3.0, 4.0, 0.0]])
    res = ate(est, gt)
    np.testing.assert_allclose(res.trans_errors, [0.0, 1.0, 2.0, 5.0], atol=1e-12)
    assert res.trans_rmse == pytest.approx(math.sqrt((0 + 1 + 4 + 25) / 4), abs=1e-12)
    assert res.trans_mean == pytest.approx(2.0, abs=1e-12)
    assert res.trans_median == pytest.approx(1.5, abs=1e-12)
    assert res.trans_max == pytest.approx(5.0, abs=1e-12)


def test_ate_yaw_error_is_wrapped() -> None:
    # Headings just either side of the +-pi cut differ by 0.1 rad, not by 2*pi - 0.1.
    gt = np.array([[0.0, 0.0, -math.pi + 0.05], [1.0, 0.0, 0.0]])
    est = np.array([[0.0, 0.0, math.pi - 0.05], [1.0, 0.0, 0.1]])
    res = ate(est, gt)
    np.testing.assert_allclose(res.yaw_errors, [-0.1, 0.1], atol=1e-12)
    assert res.yaw_rmse == pytest.approx(0.1, abs=1e-12)


def test_ate_se2_alignment_recovers_rigid_transform() -> None:
    rng = np.random.default_rng(7)
    gt = random_trajectory(rng)
    t_true = np.array([4.0, -2.5, 2.3])
    est = transform_trajectory(t_true, gt)

    res = ate(est, gt, align=Alignment.SE2)
    assert res.trans_max == pytest.approx(0.0, abs=1e-9)
    assert res.yaw_rmse == pytest.approx(0.0, abs=1e-12)
    # The applied transform maps est back onto gt, i.e. it is the inverse of t_true.
    inv = se2.inverse(t_true)
    np.testing.assert_allclose(res.alignment[:2], inv[:2], atol=1e-9)
    assert abs(se2.wrap_angle(res.alignment[2] - inv[2])) < 1e-12


def test_ate_se2_alignment_never_worse_than_none() -> None:
    rng = np.random.default_rng(11)
    gt = random_trajectory(rng)
    est = transform_trajectory(np.array([0.5, 0.2, 0.1]), gt)
    est[:, :2] += rng.normal(0.0, 0.05, size=(len(gt), 2))
    # Alignment minimises the sum of squared position errors, so it cannot increase the RMSE.
    assert ate(est, gt, align=Alignment.SE2).trans_rmse <= ate(est, gt).trans_rmse


def test_ate_single_pose_se2_alignment_uses_heading() -> None:
    # One pose carries no rotation information in its position; the heading supplies it.
    res = ate(np.array([[1.0, 2.0, 0.3]]), np.array([[-1.0, 0.5, -0.4]]), align=Alignment.SE2)
    assert res.trans_rmse == pytest.approx(0.0, abs=1e-12)
    assert res.yaw_rmse == pytest.approx(0.0, abs=1e-12)
    assert res.alignment[2] == pytest.approx(-0.7, abs=1e-12)


def test_ate_accepts_lists() -> None:
    res = ate([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [[0.0, 0.3, 0.0], [1.0, 0.3, 0.0]])
    assert res.trans_rmse == pytest.approx(0.3, abs=1e-12)


# --- RPE ---------------------------------------------------------------------------------------


def drifting_estimate() -> tuple[np.ndarray, np.ndarray]:
    """gt drives 1 m straight per step; est drives 1 m per step but turns 0.1 rad each step."""
    gt = straight_line(3)
    est = np.array(
        [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.1],
            [1.0 + math.cos(0.1), math.sin(0.1), 0.2],
        ]
    )
    return est, gt


def test_rpe_identical_trajectories_is_zero() -> None:
    gt = straight_line()
    res = rpe(gt.copy(), gt)
    assert isinstance(res, RpeResult)
    assert res.trans_rmse == 0.0 and res.trans_mean == 0.0 and res.yaw_rmse == 0.0
    assert res.trans_errors.shape == (4,)
    assert res.delta == 1


def test_rpe_yaw_drift_delta_1() -> None:
    est, gt = drifting_estimate()
    res = rpe(est, gt, delta=1)
    # Each estimated step is (1, 0, 0.1) against a true step (1, 0, 0):
    # E = between((1, 0, 0), (1, 0, 0.1)) = (0, 0, 0.1).
    np.testing.assert_allclose(res.trans_errors, [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(res.yaw_errors, [0.1, 0.1], atol=1e-12)
    assert res.trans_rmse == pytest.approx(0.0, abs=1e-12)
    assert res.trans_mean == pytest.approx(0.0, abs=1e-12)
    assert res.yaw_rmse == pytest.approx(0.1, abs=1e-12)


def test_rpe_yaw_drift_delta_2() -> None:
    est, gt = drifting_estimate()
    res = rpe(est, gt, delta=2)
    # Estimated motion (1 + cos 0.1, sin 0.1, 0.2) against the true (2, 0, 0):
    # E = (cos 0.1 - 1, sin 0.1, 0.2), |t(E)| = sqrt(2 - 2 cos 0.1) = 2 sin 0.05.
    assert res.trans_errors.shape == (1,)
    assert res.trans_rmse == pytest.approx(2.0 * math.sin(0.05), abs=1e-12)
    assert res.trans_rmse == pytest.approx(0.0999583, abs=1e-7)
    assert res.trans_mean == pytest.approx(2.0 * math.sin(0.05), abs=1e-12)
    assert res.yaw_rmse == pytest.approx(0.2, abs=1e-12)
    assert res.delta == 2


def test_rpe_scale_drift() -> None:
    gt = straight_line(4)
    est = gt * np.array([1.1, 1.0, 1.0])  # 10 % too long every step
    res = rpe(est, gt)
    np.testing.assert_allclose(res.trans_errors, 0.1, atol=1e-12)
    assert res.trans_rmse == pytest.approx(0.1, abs=1e-12)
    assert res.yaw_rmse == 0.0


def test_rpe_matches_pairwise_reference_and_is_alignment_invariant() -> None:
    rng = np.random.default_rng(3)
    gt = random_trajectory(rng, n=30)
    est = gt + rng.normal(0.0, [0.05, 0.05, 0.02], size=gt.shape)
    delta = 4
    res = rpe(est, gt, delta=delta)

    ref = [
        se2.between(se2.between(gt[i], gt[i + delta]), se2.between(est[i], est[i + delta]))
        for i in range(len(gt) - delta)
    ]
    ref = np.array(ref)
    np.testing.assert_allclose(res.trans_errors, np.hypot(ref[:, 0], ref[:, 1]), atol=1e-12)
    np.testing.assert_allclose(res.yaw_errors, ref[:, 2], atol=1e-12)

    # The other ordering between(d_est, d_gt) is E^-1: same norms, so the same RMSE.
    swapped = np.array(
        [
            se2.between(se2.between(est[i], est[i + delta]), se2.between(gt[i], gt[i + delta]))
            for i in range(len(gt) - delta)
        ]
    )
    assert res.trans_rmse == pytest.approx(
        math.sqrt(np.mean(swapped[:, 0] ** 2 + swapped[:, 1] ** 2)), abs=1e-12
    )
    assert res.yaw_rmse == pytest.approx(math.sqrt(np.mean(swapped[:, 2] ** 2)), abs=1e-12)

    # A rigid transform of the whole estimate leaves every relative motion unchanged.
    moved = rpe(transform_trajectory(np.array([10.0, -3.0, 1.2]), est), gt, delta=delta)
    np.testing.assert_allclose(moved.trans_errors, res.trans_errors, atol=1e-9)
    np.testing.assert_allclose(moved.yaw_errors, res.yaw_errors, atol=1e-12)


# --- pose_error, NEES, NIS ---------------------------------------------------------------------


def test_pose_error_world_frame_and_wrapped() -> None:
    err = pose_error(np.array([1.0, 2.0, 3.0]), np.array([0.5, 1.0, -3.0]))
    # 3 - (-3) = 6 rad wraps to 6 - 2*pi.
    np.testing.assert_allclose(err, [0.5, 1.0, 6.0 - 2.0 * math.pi], atol=1e-12)

    batch = pose_error(np.array([[1.0, 0.0, math.pi], [0.0, 0.0, 0.0]]), np.zeros((2, 3)))
    assert batch.shape == (2, 3)
    np.testing.assert_allclose(batch, [[1.0, 0.0, math.pi], [0.0, 0.0, 0.0]], atol=1e-12)


def test_nees_single_hand_computed() -> None:
    value = nees(np.array([1.0, 2.0]), np.diag([1.0, 4.0]))
    # 1^2 / 1 + 2^2 / 4 = 2.
    assert isinstance(value, float)
    assert value == pytest.approx(2.0, abs=1e-12)


def test_nees_correlated_covariance() -> None:
    cov = np.array([[2.0, 1.0], [1.0, 2.0]])
    # cov^-1 = [[2, -1], [-1, 2]] / 3, so e = (1, 1) gives (2 - 1 - 1 + 2) / 3 = 2/3.
    assert nees([1.0, 1.0], cov) == pytest.approx(2.0 / 3.0, abs=1e-12)


def test_nees_batch() -> None:
    errs = np.array([[1.0, 2.0], [2.0, 0.0], [0.0, 0.0]])
    per_step = nees(errs, np.array([np.diag([1.0, 4.0]), np.diag([4.0, 1.0]), np.eye(2)]))
    np.testing.assert_allclose(per_step, [2.0, 1.0, 0.0], atol=1e-12)
    shared = nees(errs, np.diag([1.0, 4.0]))
    np.testing.assert_allclose(shared, [2.0, 4.0, 0.0], atol=1e-12)


def test_nees_three_dim_pose_error() -> None:
    err = pose_error([1.0, 0.0, math.pi - 0.1], [0.0, 0.0, -math.pi + 0.1])
    # Yaw error wraps to -0.2 rad: 1 / 0.25 + 0.04 / 0.01 = 4 + 4 = 8.
    assert nees(err, np.diag([0.25, 1.0, 0.01])) == pytest.approx(8.0, abs=1e-9)


def test_nis_hand_computed() -> None:
    assert nis(np.array([3.0]), np.array([[9.0]])) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(nis(np.array([[1.0, 2.0]]), np.diag([1.0, 4.0])), [2.0])


# --- chi-square band ---------------------------------------------------------------------------


def test_chi2_band_matches_scipy() -> None:
    lo, hi = chi2_band(3, 50)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 150) / 50, rel=1e-12)
    assert hi == pytest.approx(stats.chi2.ppf(0.975, 150) / 50, rel=1e-12)
    # Hand check: mean 3, half-width about 1.96 * sqrt(2 * 3 / 50) = 0.68 (skewed upwards).
    assert lo == pytest.approx(2.36, abs=0.01)
    assert hi == pytest.approx(3.72, abs=0.01)


def test_chi2_band_more_runs_is_narrower() -> None:
    # With 100 runs the 95 % band for dof 3 is the often-quoted (2.54, 3.50).
    lo, hi = chi2_band(3, 100)
    assert lo == pytest.approx(2.54, abs=0.01)
    assert hi == pytest.approx(3.50, abs=0.01)
    lo50, hi50 = chi2_band(3, 50)
    assert lo50 < lo < 3.0 < hi < hi50


def test_chi2_band_single_run_and_confidence() -> None:
    lo, hi = chi2_band(1, 1)
    assert lo == pytest.approx(0.000982069, rel=1e-5)
    assert hi == pytest.approx(5.023886, rel=1e-6)
    lo90, hi90 = chi2_band(2, 10, confidence=0.90)
    assert lo90 == pytest.approx(stats.chi2.ppf(0.05, 20) / 10, rel=1e-12)
    assert hi90 == pytest.approx(stats.chi2.ppf(0.95, 20) / 10, rel=1e-12)


# --- input validation --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("est", "gt", "match"),
    [
        (np.zeros((3, 2)), np.zeros((3, 3)), "est"),
        (np.zeros(3), np.zeros((1, 3)), "est"),
        (np.zeros((0, 3)), np.zeros((0, 3)), "est"),
        (np.zeros((3, 3)), np.zeros((3, 3, 1)), "gt"),
        (np.zeros((3, 3)), np.zeros((4, 3)), "same length"),
        (np.array([[0.0, np.nan, 0.0]]), np.zeros((1, 3)), "est.*NaN"),
        (np.zeros((1, 3)), np.array([[0.0, 0.0, np.inf]]), "gt.*NaN"),
        ([["a", "b", "c"]], np.zeros((1, 3)), "est"),
    ],
)
def test_trajectory_metrics_reject_bad_inputs(est, gt, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ate(est, gt)
    # rpe validates the trajectories before delta, so the same message comes back.
    with pytest.raises(ValueError, match=match):
        rpe(est, gt)


def test_ate_rejects_bad_alignment() -> None:
    with pytest.raises(ValueError, match="align"):
        ate(straight_line(), straight_line(), align="se2")  # type: ignore[arg-type]


@pytest.mark.parametrize("delta", [0, -1, 5, 6, 1.5, True])
def test_rpe_rejects_bad_delta(delta) -> None:
    with pytest.raises(ValueError, match="delta"):
        rpe(straight_line(5), straight_line(5), delta=delta)


def test_rpe_largest_delta_is_accepted() -> None:
    assert rpe(straight_line(5), straight_line(5), delta=4).trans_errors.shape == (1,)


@pytest.mark.parametrize(
    ("err", "cov", "match"),
    [
        (np.zeros(2), np.eye(3), "cov"),
        (np.zeros((2, 2, 2)), np.eye(2), "err"),
        (np.zeros(2), np.zeros((3, 2, 2)), "cov"),
        (np.zeros((2, 2)), np.array([np.eye(2)] * 3), "cov"),
        (np.array([np.nan, 0.0]), np.eye(2), "err.*NaN"),
        (np.zeros(2), np.array([[1.0, np.nan], [np.nan, 1.0]]), "cov.*NaN"),
        (np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]), "cov.*symmetric"),
        (np.zeros(2), np.diag([1.0, -1.0]), "cov.*positive definite"),
        (np.zeros(2), np.zeros((2, 2)), "cov.*positive definite"),
        (["x", "y"], np.eye(2), "err.*numeric"),
    ],
)
def test_nees_rejects_bad_inputs(err, cov, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        nees(err, cov)


def test_nis_names_its_arguments() -> None:
    with pytest.raises(ValueError, match="innovation"):
        nis(np.array([np.nan]), np.eye(1))
    with pytest.raises(ValueError, match="S"):
        nis(np.zeros(2), np.eye(3))


@pytest.mark.parametrize(
    ("est", "gt", "match"),
    [
        (np.zeros(2), np.zeros(2), "est"),
        (np.zeros(3), np.zeros((1, 3)), "same shape"),
        (np.zeros((2, 3)), np.array([[0.0, 0.0, np.nan]] * 2), "gt.*NaN"),
    ],
)
def test_pose_error_rejects_bad_inputs(est, gt, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        pose_error(est, gt)


@pytest.mark.parametrize(
    ("dof", "n_runs", "confidence", "match"),
    [
        (0, 50, 0.95, "dof"),
        (2.5, 50, 0.95, "dof"),
        (3, 0, 0.95, "n_runs"),
        (3, 50, 1.0, "confidence"),
        (3, 50, 0.0, "confidence"),
        (3, 50, float("nan"), "confidence"),
    ],
)
def test_chi2_band_rejects_bad_inputs(dof, n_runs, confidence, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        chi2_band(dof, n_runs, confidence)

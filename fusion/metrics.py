"""Trajectory and filter-consistency metrics on SE(2) pose arrays.

A trajectory is an ``(N, 3)`` array of poses ``(x, y, yaw)`` in one world frame (metres,
radians, REP-103). ``est`` is the estimate and ``gt`` the ground truth, sampled at the same N
instants (row i of one corresponds to row i of the other; no time association is done here).

Metrics:

* :func:`ate` - absolute trajectory error, optionally after a rigid SE(2) alignment.
* :func:`rpe` - relative pose error over a fixed index offset ``delta``.
* :func:`pose_error` - world-frame pose difference ``est - gt`` with the yaw wrapped.
* :func:`nees` / :func:`nis` - normalised (estimation error / innovation) squared.
* :func:`chi2_band` - two-sided chi-square acceptance band for an average of NEES/NIS runs.

Every yaw difference is wrapped to (-pi, pi] before it is squared or averaged.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from fusion.se2 import wrap_angle

__all__ = [
    "Alignment",
    "AteResult",
    "RpeResult",
    "ate",
    "rpe",
    "pose_error",
    "nees",
    "nis",
    "chi2_band",
]


class Alignment(enum.Enum):
    """How the estimate is aligned to the ground truth before :func:`ate`.

    NONE: compare the poses as given.
    SE2: apply the rigid transform (rotation + translation, no scale) of the plane that
    minimises the sum of squared position errors (closed-form 2-D Horn/Umeyama).
    """

    NONE = "none"
    SE2 = "se2"


@dataclass(frozen=True)
class AteResult:
    """Absolute trajectory error of an estimate against ground truth.

    Attributes:
        trans_rmse: sqrt(mean_i ||p_est_i - p_gt_i||^2), metres.
        trans_mean: mean_i ||p_est_i - p_gt_i||, metres.
        trans_median: median_i ||p_est_i - p_gt_i||, metres.
        trans_max: max_i ||p_est_i - p_gt_i||, metres.
        yaw_rmse: sqrt(mean_i wrap(yaw_est_i - yaw_gt_i)^2), radians.
        trans_errors: (N,) per-pose translation errors ||p_est_i - p_gt_i||, metres.
        yaw_errors: (N,) per-pose signed yaw errors wrap(yaw_est_i - yaw_gt_i), radians.
        alignment: (3,) the SE(2) transform (x, y, yaw) that was applied on the left of every
            estimated pose (world frame of gt <- world frame of est); zeros for Alignment.NONE.
    """

    trans_rmse: float
    trans_mean: float
    trans_median: float
    trans_max: float
    yaw_rmse: float
    trans_errors: np.ndarray
    yaw_errors: np.ndarray
    alignment: np.ndarray


@dataclass(frozen=True)
class RpeResult:
    """Relative pose error over index pairs (i, i + delta).

    Attributes:
        trans_rmse: sqrt(mean_i ||t(E_i)||^2), metres.
        trans_mean: mean_i ||t(E_i)||, metres.
        yaw_rmse: sqrt(mean_i yaw(E_i)^2), radians, yaw(E_i) in (-pi, pi].
        trans_errors: (N - delta,) per-pair translation errors ||t(E_i)||, metres.
        yaw_errors: (N - delta,) per-pair signed yaw errors yaw(E_i), radians.
        delta: the index offset the pairs were formed with.
    """

    trans_rmse: float
    trans_mean: float
    yaw_rmse: float
    trans_errors: np.ndarray
    yaw_errors: np.ndarray
    delta: int


# --- validation --------------------------------------------------------------------------------


def _as_finite(value: ArrayLike, name: str) -> np.ndarray:
    """`value` as a float array; ValueError naming `name` if it is not numeric or not finite."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _as_trajectory(value: ArrayLike, name: str) -> np.ndarray:
    """Validate an (N, 3) pose array with N >= 1, returned as float."""
    arr = _as_finite(value, name)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise ValueError(f"{name} must have shape (N, 3) with N >= 1, got {arr.shape}")
    return arr


def _trajectory_pair(est: ArrayLike, gt: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    est_arr = _as_trajectory(est, "est")
    gt_arr = _as_trajectory(gt, "gt")
    if est_arr.shape[0] != gt_arr.shape[0]:
        raise ValueError(
            f"est and gt must have the same length, got {est_arr.shape[0]} and {gt_arr.shape[0]}"
        )
    return est_arr, gt_arr


# --- vectorised SE(2) helpers (same conventions as fusion.se2, row-wise on (M, 3) arrays) ------


def _between_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise inverse(a_i) * b_i: pose b_i expressed in the frame of a_i."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[:, 2] - a[:, 2])))


def _align_se2(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Rigid transform T = (x, y, yaw) minimising sum_i ||p_gt_i - (R(yaw) p_est_i + t)||^2.

    Closed form in 2-D: with centred positions e_i, g_i, the optimal angle is
    atan2(sum e_i x g_i, sum e_i . g_i) and t = mean(g) - R mean(e).
    """
    mu_e = est[:, :2].mean(axis=0)
    mu_g = gt[:, :2].mean(axis=0)
    e = est[:, :2] - mu_e
    g = gt[:, :2] - mu_g
    cross = float(np.sum(e[:, 0] * g[:, 1] - e[:, 1] * g[:, 0]))
    dot = float(np.sum(e[:, 0] * g[:, 0] + e[:, 1] * g[:, 1]))
    scale = float(np.sum(e * e) + np.sum(g * g))
    if math.hypot(cross, dot) <= 1e-12 * max(scale, 1e-300):
        # Positions carry no rotation information (a single pose, or all positions coincide):
        # take the rotation from the headings instead, as their circular mean difference.
        dyaw = wrap_angle(gt[:, 2] - est[:, 2])
        yaw = math.atan2(float(np.mean(np.sin(dyaw))), float(np.mean(np.cos(dyaw))))
    else:
        yaw = math.atan2(cross, dot)
    c, s = math.cos(yaw), math.sin(yaw)
    t = mu_g - np.array([c * mu_e[0] - s * mu_e[1], s * mu_e[0] + c * mu_e[1]])
    return np.array([t[0], t[1], wrap_angle(yaw)])


def _apply_left(transform: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Row-wise transform * pose_i."""
    c, s = math.cos(transform[2]), math.sin(transform[2])
    x = transform[0] + c * poses[:, 0] - s * poses[:, 1]
    y = transform[1] + s * poses[:, 0] + c * poses[:, 1]
    return np.column_stack((x, y, wrap_angle(poses[:, 2] + transform[2])))


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


# --- trajectory errors -------------------------------------------------------------------------


def ate(est: ArrayLike, gt: ArrayLike, align: Alignment = Alignment.NONE) -> AteResult:
    """Absolute trajectory error between two (N, 3) pose arrays in a common world frame.

    With ``align=Alignment.SE2`` the estimate is first mapped by the rigid transform T that
    minimises the sum of squared position errors (rotation and translation, no scale; yaw is
    not used unless the positions are degenerate); each aligned pose is T * est_i. Then for
    every i the translation error is ||p_est_i - p_gt_i|| (metres) and the yaw error
    wrap(yaw_est_i - yaw_gt_i) (radians).

    Args:
        est: (N, 3) estimated poses (x, y, yaw), metres/radians.
        gt: (N, 3) ground-truth poses, same instants and units.
        align: Alignment.NONE (default) or Alignment.SE2.

    Returns:
        AteResult with RMSE/mean/median/max translation error (metres), yaw RMSE (radians),
        per-pose errors, and the alignment transform applied.

    Raises:
        ValueError: for a shape other than (N, 3), N < 1, different lengths, NaN/inf values,
            or an ``align`` that is not an Alignment.
    """
    est_arr, gt_arr = _trajectory_pair(est, gt)
    if not isinstance(align, Alignment):
        raise ValueError(f"align must be an Alignment, got {align!r}")
    transform = _align_se2(est_arr, gt_arr) if align is Alignment.SE2 else np.zeros(3)
    aligned = _apply_left(transform, est_arr) if align is Alignment.SE2 else est_arr

    trans_errors = np.hypot(aligned[:, 0] - gt_arr[:, 0], aligned[:, 1] - gt_arr[:, 1])
    yaw_errors = np.atleast_1d(wrap_angle(aligned[:, 2] - gt_arr[:, 2]))
    return AteResult(
        trans_rmse=_rms(trans_errors),
        trans_mean=float(np.mean(trans_errors)),
        trans_median=float(np.median(trans_errors)),
        trans_max=float(np.max(trans_errors)),
        yaw_rmse=_rms(yaw_errors),
        trans_errors=trans_errors,
        yaw_errors=yaw_errors,
        alignment=transform,
    )


def rpe(est: ArrayLike, gt: ArrayLike, delta: int = 1) -> RpeResult:
    """Relative pose error over the index pairs (i, i + delta), i = 0 .. N - delta - 1.

    Per pair, with estimate P and ground truth Q (Sturm et al., 2012)::

        E_i = (Q_i^-1 Q_{i+delta})^-1 (P_i^-1 P_{i+delta})
            = between(between(gt_i, gt_j), between(est_i, est_j)),   j = i + delta

    i.e. the estimated motion expressed in the frame of the true motion's end point. Its
    translation norm (metres) equals that of between(between(est_i, est_j),
    between(gt_i, gt_j)) = E_i^-1 and its yaw (radians) is the same up to sign, so both
    orderings give the same RMSE values. RPE is invariant to any rigid transform applied to a
    whole trajectory, so no alignment is needed.

    Args:
        est: (N, 3) estimated poses (x, y, yaw), metres/radians.
        gt: (N, 3) ground-truth poses, same instants and units.
        delta: index offset, 1 <= delta < N.

    Returns:
        RpeResult with translation RMSE and mean (metres), yaw RMSE (radians) and per-pair errors.

    Raises:
        ValueError: for bad shapes, different lengths, NaN/inf values, or delta outside [1, N).
    """
    est_arr, gt_arr = _trajectory_pair(est, gt)
    n = est_arr.shape[0]
    if isinstance(delta, bool) or not isinstance(delta, (int, np.integer)):
        raise ValueError(f"delta must be an integer, got {delta!r}")
    if not 1 <= delta < n:
        raise ValueError(f"delta must satisfy 1 <= delta < N = {n}, got {delta}")

    d_est = _between_rows(est_arr[:-delta], est_arr[delta:])
    d_gt = _between_rows(gt_arr[:-delta], gt_arr[delta:])
    err = _between_rows(d_gt, d_est)
    trans_errors = np.hypot(err[:, 0], err[:, 1])
    yaw_errors = err[:, 2]
    return RpeResult(
        trans_rmse=_rms(trans_errors),
        trans_mean=float(np.mean(trans_errors)),
        yaw_rmse=_rms(yaw_errors),
        trans_errors=trans_errors,
        yaw_errors=yaw_errors,
        delta=int(delta),
    )


def pose_error(est: ArrayLike, gt: ArrayLike) -> np.ndarray:
    """World-frame pose difference est - gt: (dx, dy, wrap(dyaw)), metres/radians.

    This is the additive error that matches the (x, y, yaw) state of a filter whose covariance
    is expressed in the world frame, as needed by :func:`nees`.

    Args:
        est: (3,) pose or (N, 3) poses (x, y, yaw).
        gt: array of the same shape.

    Returns:
        Array of the input shape; the yaw component is wrapped to (-pi, pi].

    Raises:
        ValueError: for a last dimension other than 3, more than 2 dimensions, different
            shapes, or NaN/inf values.
    """
    est_arr = _as_finite(est, "est")
    gt_arr = _as_finite(gt, "gt")
    for name, arr in (("est", est_arr), ("gt", gt_arr)):
        if arr.ndim not in (1, 2) or arr.shape[-1] != 3:
            raise ValueError(f"{name} must have shape (3,) or (N, 3), got {arr.shape}")
    if est_arr.shape != gt_arr.shape:
        raise ValueError(
            f"est and gt must have the same shape, got {est_arr.shape} and {gt_arr.shape}"
        )
    err = est_arr - gt_arr
    err[..., 2] = wrap_angle(err[..., 2])
    return err


# --- consistency statistics --------------------------------------------------------------------


def _normalised_squared(
    vec: ArrayLike, mat: ArrayLike, vec_name: str, mat_name: str
) -> float | np.ndarray:
    """vec^T mat^-1 vec for one (k,) vector and (k, k) matrix, or a batch.

    Batches: vec (N, k) with mat (N, k, k), or with one shared (k, k) mat.
    Returns a float for one vector and an (N,) array for a batch.
    """
    v = _as_finite(vec, vec_name)
    m = _as_finite(mat, mat_name)
    if v.ndim not in (1, 2) or v.shape[-1] < 1:
        raise ValueError(f"{vec_name} must have shape (k,) or (N, k), got {v.shape}")
    k = v.shape[-1]
    if m.ndim not in (2, 3) or m.shape[-2:] != (k, k):
        raise ValueError(
            f"{mat_name} must have shape ({k}, {k}) or (N, {k}, {k}) to match {vec_name}, "
            f"got {m.shape}"
        )
    if m.ndim == 3 and (v.ndim != 2 or m.shape[0] != v.shape[0]):
        raise ValueError(
            f"a batch of {mat_name} with shape {m.shape} needs {vec_name} of shape "
            f"({m.shape[0]}, {k}), got {v.shape}"
        )
    m_t = np.swapaxes(m, -1, -2)
    # Covariances that went through filter updates are symmetric only up to rounding; accept
    # that, but reject matrices that are clearly not covariances.
    if not np.allclose(m, m_t, rtol=1e-9, atol=1e-12 * max(float(np.max(np.abs(m))), 1e-300)):
        raise ValueError(f"{mat_name} must be symmetric")
    sym = 0.5 * (m + m_t)
    try:
        chol = np.linalg.cholesky(sym)
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"{mat_name} must be positive definite") from exc

    # Solving L y = v and summing y^2 is the numerically stable form of v^T M^-1 v.
    if v.ndim == 1:
        y = np.linalg.solve(chol, v)
        return float(y @ y)
    if m.ndim == 2:
        y = np.linalg.solve(chol, v.T)  # (k, N): one triangular system with N right-hand sides
        return np.sum(y * y, axis=0)
    y = np.linalg.solve(chol, v[..., None])[..., 0]
    return np.sum(y * y, axis=-1)


def nees(err: ArrayLike, cov: ArrayLike) -> float | np.ndarray:
    """Normalised estimation error squared, eps = e^T P^-1 e (dimensionless).

    For a consistent filter eps follows chi-square with k = len(e) degrees of freedom, so its
    mean over runs should fall inside :func:`chi2_band`. Angular components of ``err`` must
    already be wrapped (use :func:`pose_error` for (x, y, yaw) states) and be in the same frame
    and units as ``cov``.

    Args:
        err: (k,) error, or (N, k) batch of errors (estimate minus truth).
        cov: (k, k) covariance, or (N, k, k) one per error; a single (k, k) is shared by a batch.

    Returns:
        float for a single error, (N,) array for a batch.

    Raises:
        ValueError: for mismatched shapes, NaN/inf values, or a covariance that is not
            symmetric positive definite.
    """
    return _normalised_squared(err, cov, "err", "cov")


# S is the standard symbol for the innovation covariance, hence the upper-case argument name.
def nis(innovation: ArrayLike, S: ArrayLike) -> float | np.ndarray:  # noqa: N803
    """Normalised innovation squared, nu^T S^-1 nu (dimensionless).

    ``innovation`` is z - h(x_pred) with angles wrapped, and ``S`` = H P H^T + R its covariance.
    For a consistent filter it follows chi-square with k = len(nu) degrees of freedom.

    Args:
        innovation: (k,) innovation, or (N, k) batch.
        S: (k, k) innovation covariance, or (N, k, k); a single (k, k) is shared by a batch.

    Returns:
        float for a single innovation, (N,) array for a batch.

    Raises:
        ValueError: as for :func:`nees`, naming ``innovation`` or ``S``.
    """
    return _normalised_squared(innovation, S, "innovation", "S")


def chi2_band(dof: int, n_runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided acceptance band for the average of n_runs chi-square(dof) samples.

    If eps_1 .. eps_n are independent chi-square(dof) (e.g. NEES of n Monte-Carlo runs at one
    time step), n * mean(eps) is chi-square(dof * n), so the band is::

        (chi2.ppf((1 - c) / 2, dof * n) / n,  chi2.ppf((1 + c) / 2, dof * n) / n)

    Example: dof = 3, n_runs = 50, c = 0.95 gives about (2.36, 3.72).

    Args:
        dof: degrees of freedom of each sample (state or measurement dimension), >= 1.
        n_runs: number of averaged samples, >= 1.
        confidence: probability mass inside the band, 0 < confidence < 1.

    Returns:
        (lower, upper) bounds on the average (dimensionless).

    Raises:
        ValueError: for dof < 1, n_runs < 1, non-integers, or confidence outside (0, 1).
    """
    for name, value in (("dof", dof), ("n_runs", n_runs)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not (isinstance(confidence, (int, float, np.floating)) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    total_dof = int(dof) * int(n_runs)
    lower = float(stats.chi2.ppf((1.0 - confidence) / 2.0, total_dof)) / n_runs
    upper = float(stats.chi2.ppf((1.0 + confidence) / 2.0, total_dof)) / n_runs
    return lower, upper

"""Property tests of fusion.se2 against gtsam.Pose2 (the reference implementation).

Poses are (x, y, yaw) in metres/radians; yaw is compared modulo 2*pi because gtsam reports
headings in [-pi, pi] while fusion.se2 uses (-pi, pi].
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fusion import se2

PROPERTY = settings(derandomize=True, max_examples=200, deadline=None)

# Positions up to 100 m keep absolute float error well under the tolerances below.
_coord = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
# Headings deliberately exceed (-pi, pi] so that wrapping of the inputs is exercised too.
_yaw = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False, allow_infinity=False)
poses = st.tuples(_coord, _coord, _yaw).map(np.array)
points = st.tuples(_coord, _coord).map(np.array)
# Tangent vectors (v_x, v_y, omega); omega up to +-3*pi to cover exp() beyond one turn.
_omega = st.floats(min_value=-3 * math.pi, max_value=3 * math.pi)
tangents = st.tuples(_coord, _coord, _omega).map(np.array)

ATOL = 1e-9
FD_STEP = 1e-6
FD_ATOL = 1e-5


def yaw_diff(a: float, b: float) -> float:
    """|a - b| modulo 2*pi, in [0, pi] (radians)."""
    return abs(math.remainder(a - b, 2.0 * math.pi))


def to_gtsam(p: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def assert_pose_close(ours: np.ndarray, ref: gtsam.Pose2, atol: float = ATOL) -> None:
    """Translation equal to atol (metres) and yaw equal modulo 2*pi to atol (radians)."""
    assert ours.shape == (3,)
    np.testing.assert_allclose(ours[:2], [ref.x(), ref.y()], rtol=0.0, atol=atol)
    assert yaw_diff(ours[2], ref.theta()) <= atol
    # The output heading must already be wrapped, whatever the input heading was.
    assert -math.pi < ours[2] <= math.pi


def central_difference(f, x: np.ndarray, h: float = FD_STEP) -> np.ndarray:
    """3x3 Jacobian of a pose-valued f at x by central differences, additive in (x, y, yaw).

    The yaw row of each difference is wrapped so that a perturbation crossing +-pi does not
    produce a spurious 2*pi jump.
    """
    jac = np.zeros((3, 3))
    for k in range(3):
        dx = np.zeros(3)
        dx[k] = h
        diff = f(x + dx) - f(x - dx)
        diff[2] = se2.wrap_angle(diff[2])
        jac[:, k] = diff / (2.0 * h)
    return jac


# --- group operations -------------------------------------------------------------------------


@PROPERTY
@given(poses, poses)
def test_compose_matches_gtsam(a: np.ndarray, b: np.ndarray) -> None:
    assert_pose_close(se2.compose(a, b), to_gtsam(a).compose(to_gtsam(b)))


@PROPERTY
@given(poses)
def test_inverse_matches_gtsam(a: np.ndarray) -> None:
    assert_pose_close(se2.inverse(a), to_gtsam(a).inverse())


@PROPERTY
@given(poses)
def test_compose_with_inverse_is_identity(a: np.ndarray) -> None:
    ident = se2.compose(a, se2.inverse(a))
    np.testing.assert_allclose(ident[:2], 0.0, atol=ATOL)
    assert yaw_diff(ident[2], 0.0) <= ATOL


@PROPERTY
@given(poses, poses)
def test_between_matches_gtsam(a: np.ndarray, b: np.ndarray) -> None:
    assert_pose_close(se2.between(a, b), to_gtsam(a).between(to_gtsam(b)))


@PROPERTY
@given(poses, poses)
def test_between_is_inverse_compose(a: np.ndarray, b: np.ndarray) -> None:
    ref = se2.compose(se2.inverse(a), b)
    ours = se2.between(a, b)
    np.testing.assert_allclose(ours[:2], ref[:2], atol=ATOL)
    assert yaw_diff(ours[2], ref[2]) <= ATOL


@PROPERTY
@given(poses, points)
def test_transform_point_matches_gtsam(a: np.ndarray, p: np.ndarray) -> None:
    ours = se2.transform_point(a, p)
    assert ours.shape == (2,)
    np.testing.assert_allclose(ours, to_gtsam(a).transformFrom(p), atol=ATOL)


@PROPERTY
@given(poses, points)
def test_inverse_transform_point_matches_gtsam(a: np.ndarray, p: np.ndarray) -> None:
    ours = se2.inverse_transform_point(a, p)
    assert ours.shape == (2,)
    np.testing.assert_allclose(ours, to_gtsam(a).transformTo(p), atol=ATOL)
    # Round trip: parent -> frame a -> parent.
    np.testing.assert_allclose(se2.transform_point(a, ours), p, atol=ATOL)


@PROPERTY
@given(_yaw)
def test_rot2_matches_gtsam(yaw: float) -> None:
    np.testing.assert_allclose(se2.rot2(yaw), gtsam.Rot2(yaw).matrix(), atol=1e-12)


# --- exponential / logarithm maps --------------------------------------------------------------


def reference_exp(xi: np.ndarray) -> np.ndarray:
    """Exact SE(2) exponential written with half-angle forms, accurate for every omega != 0.

    Used where gtsam itself is inaccurate: its Expmap/Logmap divide (v - R v) by omega, which
    cancels catastrophically for |omega| << 1 (about 1e-8 m of error at omega = 1e-9).
    """
    vx, vy, th = (float(c) for c in xi)
    if th == 0.0:
        return np.array([vx, vy, 0.0])
    a = math.sin(th) / th
    b = 2.0 * math.sin(th / 2.0) ** 2 / th  # (1 - cos th) / th without cancellation
    return np.array([a * vx - b * vy, b * vx + a * vy, se2.wrap_angle(th)])


# gtsam's cancellation error is about eps * |v| / |omega|; below this the comparison is made
# against reference_exp instead.
_GTSAM_MIN_OMEGA = 1e-3


@PROPERTY
@given(poses)
def test_log_matches_gtsam(p: np.ndarray) -> None:
    yaw = se2.wrap_angle(p[2])
    # The logarithm is discontinuous at yaw = +-pi (omega jumps between pi and -pi, and the
    # translational part with it), and gtsam and se2 put the cut on different sides of it.
    assume(_GTSAM_MIN_OMEGA <= abs(yaw) < math.pi - 1e-6)
    np.testing.assert_allclose(se2.log(p), gtsam.Pose2.Logmap(to_gtsam(p)), atol=1e-8)


@PROPERTY
@given(tangents)
def test_exp_matches_gtsam(xi: np.ndarray) -> None:
    assume(abs(xi[2]) >= _GTSAM_MIN_OMEGA)
    assert_pose_close(se2.exp(xi), gtsam.Pose2.Expmap(xi), atol=1e-8)


@PROPERTY
@given(tangents)
def test_exp_matches_reference(xi: np.ndarray) -> None:
    ref = reference_exp(xi)
    ours = se2.exp(xi)
    # se2 evaluates (1 - cos omega) / omega directly above its 1e-6 rad series threshold, which
    # costs about eps / |omega| of relative accuracy (metres per metre of |v|).
    speed = math.hypot(xi[0], xi[1])
    atol = 1e-12 * (1.0 + speed) + 4.0 * np.finfo(float).eps * speed / max(abs(xi[2]), 1e-6)
    np.testing.assert_allclose(ours[:2], ref[:2], rtol=0.0, atol=atol)
    assert yaw_diff(ours[2], ref[2]) <= 1e-12


@PROPERTY
@given(poses)
def test_exp_log_round_trip(p: np.ndarray) -> None:
    back = se2.exp(se2.log(p))
    np.testing.assert_allclose(back[:2], p[:2], atol=1e-8)
    assert yaw_diff(back[2], p[2]) <= 1e-9
    assert -math.pi < se2.log(p)[2] <= math.pi


@PROPERTY
@given(tangents)
def test_log_exp_round_trip(xi: np.ndarray) -> None:
    # log is the inverse of exp only on the principal branch |omega| < pi.
    assume(abs(xi[2]) < math.pi - 1e-6)
    np.testing.assert_allclose(se2.log(se2.exp(xi)), xi, atol=1e-8)


@pytest.mark.parametrize("omega", [0.0, 1e-12, -1e-9, 1e-7, 5e-7, -2e-6, 1e-5])
def test_exp_log_near_zero_rotation(omega: float) -> None:
    # Both sides of the series threshold (1e-6 rad) must be accurate. Just above it the closed
    # form (1 - cos omega) / omega loses about eps / omega ~ 1e-10 to cancellation, hence 1e-9.
    xi = np.array([0.7, -1.3, omega])
    np.testing.assert_allclose(se2.exp(xi), reference_exp(xi), rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(se2.log(se2.exp(xi)), xi, rtol=0.0, atol=1e-9)


# --- adjoint -----------------------------------------------------------------------------------


@PROPERTY
@given(poses)
def test_adjoint_matches_gtsam(p: np.ndarray) -> None:
    np.testing.assert_allclose(se2.adjoint(p), to_gtsam(p).AdjointMap(), atol=ATOL)


@PROPERTY
@given(poses, tangents)
def test_adjoint_conjugation(p: np.ndarray, xi: np.ndarray) -> None:
    # Defining property: p * exp(xi) * p^-1 == exp(Ad_p xi).
    small = xi * 1e-2  # stay on the principal branch of exp so that both sides are comparable
    lhs = se2.compose(se2.compose(p, se2.exp(small)), se2.inverse(p))
    rhs = se2.exp(se2.adjoint(p) @ small)
    np.testing.assert_allclose(lhs[:2], rhs[:2], atol=1e-8)
    assert yaw_diff(lhs[2], rhs[2]) <= 1e-9


# --- wrap_angle --------------------------------------------------------------------------------


@PROPERTY
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False))
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = se2.wrap_angle(a)
    assert isinstance(w, float)
    assert -math.pi < w <= math.pi
    # Same angle: differs from the input by a multiple of 2*pi (up to float error of |a|).
    assert yaw_diff(w, a) <= 1e-9 * max(1.0, abs(a))


@PROPERTY
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False))
def test_wrap_angle_idempotent(a: float) -> None:
    w = se2.wrap_angle(a)
    assert se2.wrap_angle(w) == pytest.approx(w, abs=1e-12)


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3 * math.pi, math.pi),
        (-3 * math.pi, math.pi),
        (2 * math.pi, 0.0),
        (0.0, 0.0),
        (math.pi / 2, math.pi / 2),
        (-math.pi / 2, -math.pi / 2),
        (3 * math.pi / 2, -math.pi / 2),
    ],
)
def test_wrap_angle_values(angle: float, expected: float) -> None:
    assert se2.wrap_angle(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_boundary_is_exactly_pi() -> None:
    # The half-open range (-pi, pi] must put both ends of the cut on +pi, bit for bit, so that
    # callers can compare headings with ==.
    assert se2.wrap_angle(math.pi) == math.pi
    assert se2.wrap_angle(-math.pi) == math.pi
    assert se2.wrap_angle(3 * math.pi) == math.pi


def test_wrap_angle_array() -> None:
    out = se2.wrap_angle(np.array([math.pi, -math.pi, 3 * math.pi, 0.5, -7.0]))
    assert isinstance(out, np.ndarray)
    assert out.shape == (5,)
    expected = [math.pi, math.pi, math.pi, 0.5, -7.0 + 2 * math.pi]
    np.testing.assert_allclose(out, expected, atol=1e-12)
    assert np.all(out > -math.pi) and np.all(out <= math.pi)


# --- Jacobians ---------------------------------------------------------------------------------

# Smaller coordinates for the finite-difference checks: their truncation error grows with the
# lever arm, and 10 m is plenty to exercise every term.
_fd_coord = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False, allow_infinity=False)
fd_poses = st.tuples(_fd_coord, _fd_coord, _yaw).map(np.array)


@PROPERTY
@given(fd_poses, fd_poses)
def test_compose_jacobians_finite_difference(a: np.ndarray, b: np.ndarray) -> None:
    ja, jb = se2.compose_jacobians(a, b)
    assert ja.shape == (3, 3) and jb.shape == (3, 3)
    np.testing.assert_allclose(ja, central_difference(lambda x: se2.compose(x, b), a), atol=FD_ATOL)
    np.testing.assert_allclose(jb, central_difference(lambda x: se2.compose(a, x), b), atol=FD_ATOL)


@PROPERTY
@given(fd_poses, fd_poses)
def test_between_jacobians_finite_difference(a: np.ndarray, b: np.ndarray) -> None:
    ja, jb = se2.between_jacobians(a, b)
    assert ja.shape == (3, 3) and jb.shape == (3, 3)
    np.testing.assert_allclose(ja, central_difference(lambda x: se2.between(x, b), a), atol=FD_ATOL)
    np.testing.assert_allclose(jb, central_difference(lambda x: se2.between(a, x), b), atol=FD_ATOL)


def test_compose_and_between_broadcast_over_pose_arrays():
    rng = np.random.default_rng(0)
    a = rng.uniform(-3, 3, (5, 3))
    b = rng.uniform(-3, 3, (5, 3))
    batch_c = se2.compose(a, b)
    batch_b = se2.between(a, b)
    for i in range(5):
        np.testing.assert_allclose(batch_c[i], se2.compose(a[i], b[i]), atol=1e-12)
        np.testing.assert_allclose(batch_b[i], se2.between(a[i], b[i]), atol=1e-12)
    # One pose against many increments.
    np.testing.assert_allclose(se2.compose(a[0], b)[3], se2.compose(a[0], b[3]), atol=1e-12)

"""SE(2) rigid-body transforms on plain numpy arrays.

A pose is ``(x, y, yaw)``: the position of a body frame in a parent frame (metres) and its heading
(radians, counter-clockwise positive, REP-103). An increment between two poses is
``between(a, b) = inverse(a) * b``: pose b expressed in the frame of a.

``log``/``exp`` use the exact SE(2) exponential map with tangent coordinates ``(v_x, v_y, omega)``,
the convention of ``gtsam.Pose2.Logmap``/``Expmap``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "wrap_angle",
    "compose",
    "inverse",
    "between",
    "transform_point",
    "inverse_transform_point",
    "log",
    "exp",
    "rot2",
    "adjoint",
    "compose_jacobians",
    "between_jacobians",
]

_TWO_PI = 2.0 * math.pi


def wrap_angle(a):
    """Wrap an angle (scalar or array, radians) to (-pi, pi]."""
    if type(a) is float or isinstance(a, (int, np.floating)):
        # Scalar fast path: this runs several times per filter update.
        w = math.remainder(float(a), _TWO_PI)
        return math.pi if w <= -math.pi else w
    w = np.mod(np.asarray(a, dtype=float) + np.pi, _TWO_PI) - np.pi
    # np.mod maps +pi to -pi; the convention here is (-pi, pi].
    w = np.where(w <= -np.pi, np.pi, w)
    return float(w) if np.ndim(w) == 0 else w


def rot2(yaw: float) -> np.ndarray:
    """2x2 rotation matrix of angle `yaw` (radians)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def compose(a, b) -> np.ndarray:
    """a * b: apply increment b (expressed in frame a) to pose a. Either may be a (..., 3) array."""
    if np.ndim(a) > 1 or np.ndim(b) > 1:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
        return np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1], a[..., 1] + s * b[..., 0] + c * b[..., 1],
                         wrap_angle(a[..., 2] + b[..., 2])], axis=-1)
    ax, ay, ath = float(a[0]), float(a[1]), float(a[2])
    c, s = math.cos(ath), math.sin(ath)
    return np.array([ax + c * b[0] - s * b[1], ay + s * b[0] + c * b[1], wrap_angle(ath + b[2])])


def inverse(a) -> np.ndarray:
    """inverse(a): the parent frame expressed in frame a."""
    x, y, th = float(a[0]), float(a[1]), float(a[2])
    c, s = math.cos(th), math.sin(th)
    return np.array([-c * x - s * y, s * x - c * y, wrap_angle(-th)])


def between(a, b) -> np.ndarray:
    """inverse(a) * b: pose b expressed in the frame of pose a. Either may be a (..., 3) array."""
    if np.ndim(a) > 1 or np.ndim(b) > 1:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
        dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
        return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])], axis=-1)
    dx, dy = float(b[0]) - float(a[0]), float(b[1]) - float(a[1])
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(float(b[2]) - float(a[2]))])


def transform_point(a, p) -> np.ndarray:
    """Point p given in frame a, expressed in the parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * p[0] - s * p[1], a[1] + s * p[0] + c * p[1]])


def inverse_transform_point(a, p) -> np.ndarray:
    """Point p given in the parent frame, expressed in frame a."""
    dx, dy = float(p[0]) - float(a[0]), float(p[1]) - float(a[1])
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy])


def _v_matrix_coeffs(th: float) -> tuple[float, float]:
    """(sin(th)/th, (1 - cos(th))/th), with series expansions near zero."""
    if abs(th) < 1e-6:
        return 1.0 - th * th / 6.0, th / 2.0 - th**3 / 24.0
    return math.sin(th) / th, 2.0 * math.sin(0.5 * th) ** 2 / th


def exp(xi) -> np.ndarray:
    """Exponential map: tangent (v_x, v_y, omega) -> pose (x, y, yaw)."""
    vx, vy, th = float(xi[0]), float(xi[1]), float(xi[2])
    a, b = _v_matrix_coeffs(th)
    return np.array([a * vx - b * vy, b * vx + a * vy, wrap_angle(th)])


def log(pose) -> np.ndarray:
    """Logarithm map: pose (x, y, yaw) -> tangent (v_x, v_y, omega), omega in (-pi, pi]."""
    x, y, th = float(pose[0]), float(pose[1]), wrap_angle(float(pose[2]))
    a, b = _v_matrix_coeffs(th)
    det = a * a + b * b
    return np.array([(a * x + b * y) / det, (-b * x + a * y) / det, th])


def adjoint(pose) -> np.ndarray:
    """3x3 adjoint of a pose acting on tangent vectors (v_x, v_y, omega)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s, y], [s, c, -x], [0.0, 0.0, 1.0]])


def compose_jacobians(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of compose(a, b) w.r.t. a and b, with poses perturbed additively in (x, y, yaw)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    ja = np.array([[1.0, 0.0, -s * b[0] - c * b[1]], [0.0, 1.0, c * b[0] - s * b[1]], [0.0, 0.0, 1.0]])
    jb = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return ja, jb


def between_jacobians(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of between(a, b) w.r.t. a and b, with poses perturbed additively in (x, y, yaw)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = float(b[0]) - float(a[0]), float(b[1]) - float(a[1])
    ja = np.array([[-c, -s, -s * dx + c * dy], [s, -c, -c * dx - s * dy], [0.0, 0.0, -1.0]])
    jb = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return ja, jb

"""Geometric refinement of a VO increment by dense RGB-D alignment (OpenCV ``cv2.Odometry``).

The learned VOT gives an increment good to a few centimetres; a dense alignment of the two frames
started close enough to the truth brings it to a few millimetres. ``RGBDRefiner.refine`` takes
frames t and t+1, a start guess (an SE(2) body increment, e.g. the VOT's translation with the
gyro's integrated yaw), and returns the refined increment, a 3x3 covariance and a failure check
that needs no ground truth.

Frames and units
----------------
- Body frame (REP-103): x forward, y left, z up; the origin on the floor below the camera. An
  increment is (dx, dy, dyaw): the body at t+1 in the body frame at t (metres, radians).
- Camera frame (OpenCV): x right, y down, z forward (along body x), `mount_height` metres above
  the body origin. ``BODY_FROM_CAMERA`` is the rotation that maps camera coordinates to body ones.
- Pixels: integer coordinates are pixel centres, so the principal point of a centred camera is
  ((width - 1) / 2, (height - 1) / 2); pybullet's TinyRenderer, which renders this project's
  frames, has its optical axis at (width / 2, height / 2 - 1) (``PrincipalPoint``). RGB is
  (H, W, 3) uint8; depth is (H, W) z-depth along the optical axis in metres, 0 = no reading.

Modes and method
----------------
- RGB-D (depth in both frames): OpenCV's RGB_DEPTH odometry (6-DoF, photometric + ICP) on frame
  t and frame t+1 pre-warped by the guess (``Odometry.compute`` takes no initial guess), then a
  few planar Gauss-Newton steps on the same photometric and depth residuals from its result.
- Depth only: the same with OpenCV's ICP (DEPTH) odometry and the depth residual.
- RGB only: the planar photometric Gauss-Newton alone, coarse to fine from the guess. Photometric
  alignment needs a depth for the source frame's points (OpenCV's RGB odometry too: it
  back-projects the source pixels); without a depth sensor they are put on the floor plane,
  which is right where the floor is seen and wrong where a wall or furniture stands below the
  horizon, so RGB only is much weaker and its check fires often. OpenCV 5.1's RGB odometry
  itself was not used: on noise-free renderings it moved a start 1 cm off by 3-4 cm.

The covariance is the Gauss-Newton covariance of the final residuals, each axis rescaled to the
curvature the robust cost really has along it, calibrated per mode on train-split data.

OpenCV is an optional dependency (extra ``refine``: ``pip install 'modality-invariant-vo[refine]'``);
it is imported when a refiner is made, so ``import vo_model`` works without it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from fusion import se2
from vo_model import planar_kernels
from vo_model.memo import FrameMemo

__all__ = [
    "BODY_FROM_CAMERA", "RGBDFrame", "PinholeIntrinsics", "PrincipalPoint", "RefineParams",
    "RefineResult", "RGBDRefiner",
    "se2_to_camera", "camera_to_se2", "reproject_frame", "floor_depth_prior", "require_cv2",
    "start_guess", "travel_from_wheels", "GYRO_YAW_STD", "DEPTH_SIGMA_FLOOR", "WHEEL_TRAVEL_BIAS",
    "WHEEL_TRAVEL_REL_STD",
]

# Std (rad) of the gyro's integrated yaw over one 1 s action: white noise of 0.002 rad/s/sqrt(Hz)
# and a bias of up to a few mrad/s in this world's IMU, with margin.
GYRO_YAW_STD = 0.005

# Columns: the camera's x (right), y (down) and z (forward) axes in body coordinates.
BODY_FROM_CAMERA = np.array([[0.0, 0.0, 1.0],
                             [-1.0, 0.0, 0.0],
                             [0.0, -1.0, 0.0]])

MODES = ("rgbd", "rgb", "depth")

# Floor (m) on the robust spread of the depth residuals, which weighs the depth term. A result
# whose diagnostics report sigma_depth at this floor fitted depth to better than a millimetre; in
# the navigation loop such results are far off several times more often
# (sims.localization.refined.depth_at_floor).
DEPTH_SIGMA_FLOOR = 1e-3
# Relative depth spread across a bilinear quad above which the depth is read at the nearest
# pixel instead (a blend of two surfaces is a depth that exists nowhere).
_DEPTH_REL_EDGE = 0.03


def require_cv2():
    """The cv2 module, or an ImportError that names the extra to install."""
    try:
        import cv2
    except ImportError as e:
        raise ImportError(
            "vo_model.refine needs OpenCV's contrib build (cv2.Odometry): install the 'refine' "
            "extra, pip install 'modality-invariant-vo[refine]' (opencv-contrib-python-headless)"
        ) from e
    if not hasattr(cv2, "Odometry"):
        raise ImportError("vo_model.refine: this cv2 has no Odometry (OpenCV >= 5 is needed); "
                          "install the 'refine' extra (opencv-contrib-python-headless)")
    return cv2


def start_guess(vot_mean: np.ndarray, vot_cov: np.ndarray, gyro_yaw: float | np.ndarray | None = None,
                gyro_std: float = GYRO_YAW_STD) -> tuple[np.ndarray, np.ndarray]:
    """The refinement's start and its covariance from the VOT's increment (..., 3) and
    covariance (..., 3, 3): the VOT's translation with the gyro's integrated yaw over the step
    (rad; the sum of the rate samples times their interval), or the VOT's yaw when `gyro_yaw` is
    None. The gyro's yaw error is independent of the VOT's, so the yaw row and column of the
    covariance become (0, 0, gyro_std^2)."""
    guess = np.array(vot_mean, dtype=float)
    cov = np.array(vot_cov, dtype=float)
    if guess.shape[-1:] != (3,) or cov.shape != guess.shape + (3,):
        raise ValueError(f"vot_mean / vot_cov: expected (..., 3) and (..., 3, 3), got {guess.shape} and {cov.shape}")
    if gyro_yaw is not None:
        if not (math.isfinite(gyro_std) and gyro_std > 0):
            raise ValueError(f"gyro_std must be > 0 rad, got {gyro_std}")
        guess[..., 2] = gyro_yaw
        cov[..., 2, :] = 0.0
        cov[..., :, 2] = 0.0
        cov[..., 2, 2] = gyro_std ** 2
    return guess, cov


# The wheels of this world over one straight drive (sims.world.config.WheelConfig): they
# over-report the distance rolled by 1 % on average, with a spread of 2 % slip per step and a 2 %
# calibration error per episode (in quadrature: 2.8 %). Measured on collected FORWARD pairs
# without a collision: reading minus the true translation's length 0.05 to 0.35 cm on average,
# spread 0.7-0.8 cm (2.5-2.9 %).
WHEEL_TRAVEL_BIAS = 0.01
WHEEL_TRAVEL_REL_STD = math.hypot(0.02, 0.02)


def travel_from_wheels(distance: float, bias: float = WHEEL_TRAVEL_BIAS, rel_std: float = WHEEL_TRAVEL_REL_STD,
                       floor: float = 1e-3) -> tuple[float, float]:
    """The `travel` of `RGBDRefiner.refine` (the length of the step's translation, m, and its
    std, m) from the distance (m) the wheels rolled over a straight drive: the reading less its
    mean over-report `bias` (a fraction), with `rel_std` of it plus `floor` m as the std.
    Meaningful for a straight drive without a collision only: a turn in place rolls the wheels
    against each other while the body slips a few centimetres, and blocked wheels keep turning."""
    d = float(distance)
    if not (math.isfinite(d) and d >= 0.0):
        raise ValueError(f"distance must be finite metres >= 0, got {distance!r}")
    if not (math.isfinite(bias) and bias > -1.0) or not (math.isfinite(rel_std) and rel_std >= 0.0) \
            or not (math.isfinite(floor) and floor > 0.0):
        raise ValueError(f"bias must be > -1, rel_std >= 0 and floor > 0, got {bias!r}, {rel_std!r}, {floor!r}")
    d = d / (1.0 + bias)
    return d, rel_std * d + floor


# --------------------------------------------------------------------------------------------
# Camera model and frame conversions
# --------------------------------------------------------------------------------------------

class PrincipalPoint(str, Enum):
    """Where a camera's optical axis meets its pixel array, in pixel-centre coordinates."""

    ARRAY_CENTRE = "array_centre"
    """((W - 1) / 2, (H - 1) / 2): an image symmetric about the axis."""
    TINY_RENDERER = "tiny_renderer"
    """(W / 2, H / 2 - 1): pybullet's TinyRenderer casts pixel column j through image coordinate
    j, which puts its axis half a pixel right of and half a pixel above the array's centre
    (tests/sims/test_world.py measures it on rendered boxes); the simulator's frames."""

    def of(self, width: int, height: int) -> tuple[float, float]:
        """(cx, cy) in pixels for a `width` x `height` image."""
        if self is PrincipalPoint.TINY_RENDERER:
            return width / 2.0, height / 2.0 - 1.0
        return (width - 1) / 2.0, (height - 1) / 2.0


@dataclass(frozen=True)
class PinholeIntrinsics:
    """Pinhole camera: image `width` x `height` pixels, focal lengths `fx`, `fy` and principal
    point (`cx`, `cy`) in pixels (integer coordinates are pixel centres)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if int(self.width) < 8 or int(self.height) < 8:
            raise ValueError(f"intrinsics: width and height must be >= 8 pixels, got "
                             f"{self.width}x{self.height}")
        for name in ("fx", "fy", "cx", "cy"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or (name in ("fx", "fy") and v <= 0):
                raise ValueError(f"intrinsics: {name} must be finite{' and > 0' if name[0] == 'f' else ''}, got {v}")

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float = 70.0,
                  principal_point: PrincipalPoint | str = PrincipalPoint.ARRAY_CENTRE) -> PinholeIntrinsics:
        """Square pixels, horizontal field of view `hfov_deg` degrees, the principal point where
        `principal_point` puts it (the array's centre by default; `PrincipalPoint.TINY_RENDERER`
        for frames of this project's simulator)."""
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"intrinsics: hfov_deg must be in (0, 180), got {hfov_deg}")
        try:
            axis = PrincipalPoint(principal_point)
        except ValueError:
            raise ValueError(f"intrinsics: principal_point must be one of "
                             f"{[m.value for m in PrincipalPoint]}, got {principal_point!r}") from None
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(int(width), int(height), f, f, *axis.of(int(width), int(height)))

    @classmethod
    def of(cls, obj: Any) -> PinholeIntrinsics:
        """From any object with width, height, fx, fy, cx, cy attributes (e.g. the simulator's
        camera intrinsics)."""
        if isinstance(obj, cls):
            return obj
        try:
            return cls(int(obj.width), int(obj.height), float(obj.fx), float(obj.fy),
                       float(obj.cx), float(obj.cy))
        except AttributeError:
            raise TypeError(f"intrinsics: expected PinholeIntrinsics or an object with width, height, "
                            f"fx, fy, cx, cy, got {type(obj).__name__}") from None

    def resized(self, width: int, height: int) -> PinholeIntrinsics:
        """The intrinsics of the image resized (the whole field of view) to `width` x `height`,
        with the pixel-centre mapping u' = (u + 0.5) * width' / width - 0.5 of area resampling."""
        sx, sy = width / self.width, height / self.height
        return PinholeIntrinsics(int(width), int(height), self.fx * sx, self.fy * sy,
                                 (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)

    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def _camera_in_body(mount_height: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = BODY_FROM_CAMERA
    t[2, 3] = mount_height
    return t


def se2_to_camera(increment: Sequence[float] | np.ndarray, mount_height: float = 0.88) -> np.ndarray:
    """The 4x4 transform of the camera at t+1 in the camera frame at t (maps camera-t+1
    coordinates to camera-t coordinates) for a planar body increment (dx, dy, dyaw)."""
    dx, dy, th = (float(v) for v in np.asarray(increment, dtype=float).reshape(3))
    tb = np.eye(4)
    c, s = math.cos(th), math.sin(th)
    tb[:2, :2] = [[c, -s], [s, c]]
    tb[:2, 3] = (dx, dy)
    m = _camera_in_body(mount_height)
    return _inv(m) @ tb @ m


def camera_to_se2(transform: np.ndarray, mount_height: float = 0.88) -> tuple[np.ndarray, dict[str, float]]:
    """The planar body increment (dx, dy, dyaw) of a 6-DoF camera transform (camera t+1 in
    camera t, as from `se2_to_camera`) and its departure from planar motion: 'dz' (m, the body's
    vertical translation) and 'tilt' (rad, the angle between the two bodies' z axes)."""
    t = np.asarray(transform, dtype=float)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise ValueError(f"transform: expected a finite 4x4 matrix, got shape {t.shape}")
    m = _camera_in_body(mount_height)
    tb = m @ t @ _inv(m)
    r = tb[:3, :3]
    yaw = math.atan2(r[1, 0] - r[0, 1], r[0, 0] + r[1, 1])
    tilt = math.acos(max(-1.0, min(1.0, r[2, 2])))
    return np.array([tb[0, 3], tb[1, 3], se2.wrap_angle(yaw)]), {"dz": float(tb[2, 3]), "tilt": tilt}


def _inv(t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    r = t[:3, :3]
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ t[:3, 3]
    return out


# --------------------------------------------------------------------------------------------
# Pre-warp of frame t+1 by the start guess
# --------------------------------------------------------------------------------------------

def _back_project(depth: np.ndarray, k: PinholeIntrinsics, stride: int, min_depth: float,
                  max_depth: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, points (N, 3)) of the pixels of `depth` on a grid of `stride` whose depth is
    in (min_depth, max_depth]."""
    vv, uu = np.mgrid[stride // 2:k.height:stride, stride // 2:k.width:stride]
    vv, uu = vv.ravel(), uu.ravel()
    z = depth[vv, uu].astype(np.float64)
    sel = (z > min_depth) & (z <= max_depth)
    vv, uu, z = vv[sel], uu[sel], z[sel]
    return vv, uu, np.stack([(uu - k.cx) / k.fx * z, (vv - k.cy) / k.fy * z, z], 1)


def _quad_extrema(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel (x, y), the min and max depth of the bilinear quad [x, x+1] x [y, y+1] (pixels
    outside the image count as 0): the depth samplers of `vo_model.planar_kernels` read depth
    bilinearly only where the quad lies on one surface."""
    cv2 = require_cv2()
    d = np.ascontiguousarray(depth, dtype=np.float32)
    # With anchor (0, 0), a 2x2 min/max filter at (x, y) covers the quad at corner (x, y).
    kernel = np.ones((2, 2), np.uint8)
    padded = cv2.copyMakeBorder(d, 0, 1, 0, 1, cv2.BORDER_CONSTANT, value=0.0)
    qmin = cv2.erode(padded, kernel, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=0.0)
    qmax = cv2.dilate(padded, kernel, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=0.0)
    return np.ascontiguousarray(qmin[:-1, :-1]), np.ascontiguousarray(qmax[:-1, :-1])


def reproject_frame(gray: np.ndarray, depth: np.ndarray, transform: np.ndarray,
                    intrinsics: PinholeIntrinsics, iterations: int = 2,
                    max_depth: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Render frame t+1 (`gray` (H, W) uint8 or float, `depth` (H, W) metres) as seen by a
    virtual camera V whose pose relative to t+1's camera is ``inverse(transform)``, i.e.
    `transform` maps camera-(t+1) coordinates to V coordinates. Returns (gray_v float32, depth_v
    float32 metres, 0 = nothing seen).

    With the start guess G (camera t+1 in camera t) as `transform`, V = P(t+1) G^-1 is where
    camera t is if the guess is right, and the alignment of frame t with the rendering gives the
    residual E = P(t)^-1 V, so camera t+1 in camera t is exactly E G. The rendering is a rigid view
    of the scene from V up to resampling: each target pixel's depth is first taken from a z-buffer
    splat of t+1's points, then made consistent by `iterations` fixed-point steps (back-project the
    target pixel at its depth, map it into t+1, re-read t+1's depth there), so the intensity is
    sampled at the exact sub-pixel position of the surface point, not at a rounded one. Target
    pixels no point of t+1 lands on get depth 0 and the intensity of the rotation-only homography
    (exact for the rotation), which keeps image gradients there free of artificial edges.
    """
    cv2 = require_cv2()
    k = intrinsics
    h, w = depth.shape
    if (h, w) != (k.height, k.width):
        raise ValueError(f"depth: shape {depth.shape} does not match the intrinsics {k.width}x{k.height}")
    r = np.ascontiguousarray(transform[:3, :3], dtype=np.float64)
    t = np.ascontiguousarray(transform[:3, 3], dtype=np.float64)
    d = np.ascontiguousarray(depth, dtype=np.float32)
    qmin, qmax = _quad_extrema(d)
    map_x, map_y, depth_v = planar_kernels.reproject_maps(d, qmin, qmax, _DEPTH_REL_EDGE, r, t, k.fx, k.fy,
                                                          k.cx, k.cy, int(iterations), float(max_depth))
    img = np.ascontiguousarray(gray, dtype=np.float32)
    out = cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out, depth_v


def floor_depth_prior(intrinsics: PinholeIntrinsics, mount_height: float = 0.88,
                      max_depth: float = 10.0) -> np.ndarray:
    """The z-depth (H, W) metres at which each pixel's ray meets the floor, `mount_height` m below
    a level camera (0 above the horizon and beyond `max_depth`)."""
    k = intrinsics
    v = np.arange(k.height, dtype=np.float64) - k.cy
    z = np.where(v > 0, mount_height * k.fy / np.maximum(v, 1e-9), 0.0)
    z[z > max_depth] = 0.0
    return np.repeat(z[:, None], k.width, 1).astype(np.float32)


class _Level:
    """One pyramid level of a pair: frame t's points (at depth0, camera k) and frame t+1's images,
    with the residuals of the planar alignment and their Jacobians with respect to the increment.

    Photometric residual: I1(pi(T^-1 X0)) - I0(p0) over frame t's points with an image gradient of
    at least `min_gradient` grey levels (Sobel / 8). Depth residual: D1(pi(T^-1 X0)) - z1 (the
    depth frame t+1 reads where the point lands minus the point's own depth there) over points
    whose depth neighbourhood in t+1 is smooth and that agree within `max_depth_diff`; the
    photometric term keeps only those points too when t+1 has depth (an occluded point would
    compare two different surfaces).
    """

    def __init__(self, k: PinholeIntrinsics, depth0: np.ndarray, gray0: np.ndarray | None,
                 gray1: np.ndarray | None, depth1: np.ndarray | None, stride: int,
                 min_gradient: float, min_depth: float, max_depth: float) -> None:
        cv2 = require_cv2()
        self.k = k
        vv, uu, self.x0 = _back_project(depth0, k, stride, min_depth, max_depth)
        self.x0 = np.ascontiguousarray(self.x0, dtype=np.float64)
        self.has_gray = gray0 is not None and gray1 is not None
        self.has_depth = depth1 is not None
        self.tex = np.zeros(len(self.x0), bool)
        self.i0 = np.zeros(len(self.x0))
        # The kernels take arrays for every input; an absent modality's are 1x1 zeros.
        none = np.zeros((1, 1), np.float32)
        self._g1 = self._gx1 = self._gy1 = none
        self._d1 = self._qmin = self._qmax = self._smooth = self._gxd = self._gyd = none
        if self.has_gray:
            g0 = gray0.astype(np.float32)
            mag = np.hypot(cv2.Sobel(g0, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(g0, cv2.CV_32F, 0, 1, ksize=3)) / 8.0
            self.tex = np.ascontiguousarray(mag[vv, uu] >= min_gradient)
            self.i0 = g0[vv, uu].astype(np.float64)
            self._g1 = np.ascontiguousarray(gray1, dtype=np.float32)
            self._gx1 = np.ascontiguousarray(cv2.Sobel(self._g1, cv2.CV_32F, 1, 0, ksize=3) / 8.0)
            self._gy1 = np.ascontiguousarray(cv2.Sobel(self._g1, cv2.CV_32F, 0, 1, ksize=3) / 8.0)
        if self.has_depth:
            d1 = self._d1 = np.ascontiguousarray(depth1, dtype=np.float32)
            self._qmin, self._qmax = _quad_extrema(d1)
            gy, gx = np.gradient(d1)
            self._gxd, self._gyd = np.ascontiguousarray(gx, np.float32), np.ascontiguousarray(gy, np.float32)
            # The central differences are a surface's slope only where the 3x3 neighbourhood
            # is valid and on one surface.
            kernel = np.ones((3, 3), np.uint8)
            lo = cv2.erode(d1, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0.0)
            hi = cv2.dilate(d1, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0.0)
            self._smooth = ((lo > 0) & (hi - lo <= 0.05 * lo)).astype(np.float32)

    def normal_equations(self, inc: np.ndarray, max_depth_diff: float) -> dict[str, Any]:
        """Huber-weighted Gauss-Newton terms at `inc`: 'hessian' (3x3, residuals scaled by their
        robust sigma), 'gradient' (3,), 'points' (points landing inside frame t+1),
        'inlier_fraction' (of those with a depth reading, the share within max_depth_diff),
        'sigma_i' (grey levels), 'sigma_d' (m), and the points each term used ('sel_d', 'sel_i',
        (N,) bool) for `robust_cost`. The loops are `vo_model.planar_kernels.planar_terms`."""
        k = self.k
        hess, grad, points, inlier, sig_i, sig_d, sel_d, sel_i = planar_kernels.planar_terms(
            self.x0, np.asarray(inc, dtype=np.float64), k.fx, k.fy, k.cx, k.cy, float(k.width), float(k.height),
            self.has_depth, self._d1, self._qmin, self._qmax, _DEPTH_REL_EDGE, self._smooth,
            self._gxd, self._gyd, float(max_depth_diff), DEPTH_SIGMA_FLOOR,
            self.has_gray, self._g1, self._gx1, self._gy1, self.i0, self.tex, 0.5)
        return {"hessian": hess, "gradient": grad, "points": int(points), "inlier_fraction": float(inlier),
                "sigma_i": float(sig_i), "sigma_d": float(sig_d), "sel_d": sel_d, "sel_i": sel_i}

    def robust_cost(self, inc: np.ndarray, terms: Mapping[str, Any], cap: float = math.inf) -> float:
        """The Huber cost at `inc` of the points and sigmas that `normal_equations` chose in
        `terms` (a point that leaves the image, or the depth image, costs what a 3-sigma residual
        costs); with a finite `cap` (sigmas) no point costs more than a residual of that size."""
        k = self.k
        return float(planar_kernels.planar_cost(
            self.x0, np.asarray(inc, dtype=np.float64), k.fx, k.fy, k.cx, k.cy, float(k.width), float(k.height),
            self._d1, self._qmin, self._qmax, _DEPTH_REL_EDGE, terms["sel_d"], max(terms["sigma_d"], 1e-12),
            self._g1, self.i0, terms["sel_i"], max(terms["sigma_i"], 1e-12), float(cap)))

    def in_view(self, inc: np.ndarray) -> np.ndarray:
        """(N,) bool: frame t's points that land inside frame t+1 (in front of the camera) if the
        increment is `inc`."""
        k = self.k
        return planar_kernels.in_view(self.x0, np.asarray(inc, dtype=np.float64), k.fx, k.fy, k.cx, k.cy,
                                      float(k.width), float(k.height))


def _pyramid(k: PinholeIntrinsics, levels: int, depth0: np.ndarray, gray0: np.ndarray | None,
             gray1: np.ndarray | None, depth1: np.ndarray | None
             ) -> list[tuple[PinholeIntrinsics, np.ndarray, Any, Any, Any]]:
    """(k, depth0, gray0, gray1, depth1) per level, finest first. Images go through pyrDown,
    which keeps every second pixel after smoothing (pixel u' is pixel 2u'), so the camera matrix
    halves exactly and depths (never blended across surfaces) are taken at the even pixels."""
    cv2 = require_cv2()
    out = [(k, depth0, gray0, gray1, depth1)]
    for _ in range(1, levels):
        kk, d0, i0, i1, d1 = out[-1]
        i0 = cv2.pyrDown(i0.astype(np.float32)) if i0 is not None else None
        i1 = cv2.pyrDown(i1.astype(np.float32)) if i1 is not None else None
        d0 = d0[::2, ::2]
        d1 = d1[::2, ::2] if d1 is not None else None
        out.append((_half(kk), d0, i0, i1, d1))
    return out


def _half(k: PinholeIntrinsics) -> PinholeIntrinsics:
    """The camera of the next pyramid level: every second pixel (pixel u' is pixel 2u')."""
    return PinholeIntrinsics((k.width + 1) // 2, (k.height + 1) // 2, k.fx / 2, k.fy / 2, k.cx / 2, k.cy / 2)


def _gray_u8(gray: np.ndarray | None) -> np.ndarray | None:
    """A pyramid level's grey image (uint8 at the working size, float below) as the uint8
    image OpenCV's odometry takes."""
    if gray is None or gray.dtype == np.uint8:
        return gray
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)


def _resize_gray(gray: np.ndarray, width: int, height: int) -> np.ndarray:
    cv2 = require_cv2()
    if gray.shape == (height, width):
        return gray
    return cv2.resize(gray, (width, height), interpolation=cv2.INTER_AREA)


def _resize_depth(depth: np.ndarray, width: int, height: int, rel_spread: float = 0.02) -> np.ndarray:
    """Area-average depth resize on the same pixel-centre mapping as the images, keeping only
    target pixels whose source pixels are all valid and lie on one surface (relative spread
    below `rel_spread`): a nearest-neighbour pick would sit up to half a source pixel off the
    position the intrinsics assume, and a plain average blends surfaces."""
    cv2 = require_cv2()
    if depth.shape == (height, width):
        return depth
    d = depth.astype(np.float32)
    valid = (d > 0).astype(np.float32)
    m = cv2.resize(d, (width, height), interpolation=cv2.INTER_AREA)
    m2 = cv2.resize(d * d, (width, height), interpolation=cv2.INTER_AREA)
    cover = cv2.resize(valid, (width, height), interpolation=cv2.INTER_AREA)
    spread = np.sqrt(np.maximum(m2 - m * m, 0.0))
    ok = (cover > 0.999) & (spread <= rel_spread * np.maximum(m, 1e-6))
    return np.where(ok, m, 0.0).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Refiner
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RGBDFrame:
    """One camera frame: `rgb` (H, W, 3) uint8 and/or `depth` (H, W) float metres (0 = no
    reading); None or an empty array means that modality is absent."""

    rgb: np.ndarray | None = None
    depth: np.ndarray | None = None


# Per-mode covariance calibration: variance factors (x, y, yaw) on the Gauss-Newton covariance
# per 1000 points, and a floor std (m, m, rad) added in quadrature. Fitted on the train split
# (600 pairs, `python -m vo_model.evaluate_refine --calibrate`, at 341x192 and 170x96, geometric
# mean of the two fits) so that 95 % of the errors of the pairs the check passes fall within
# 2 sigma on each axis. Errors are heavier-tailed than a Gaussian (turns in front of blank walls),
# so the mean NEES of such a covariance stays above 3.
DEFAULT_COV_CALIBRATION: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "rgbd": ((20.1, 12.5, 9.0), (0.0, 0.0, 0.0)),
    "rgb": ((281.8, 28.3, 22.9), (0.0, 0.0, 0.0)),
    "depth": ((35.7, 45.9, 11.2), (0.0, 0.0, 0.0)),
}


# The sideways std assumed for the restarts when the guess has no covariance (m).
RESTART_SIDEWAYS_STD = 0.05

# Why a result fails the check (`RefineResult.reason`), in the order the check tries them.
CHECK_REASONS = ("alignment failed", "few points", "low inlier fraction", "not planar", "correction too large",
                 "travel disagrees")


@dataclass(frozen=True)
class RefineParams:
    """Settings of `RGBDRefiner` (units: metres, degrees where the name says so, pixels).

    Alignment: `size` (width, height) to run at (None: the native size; smaller is faster);
    `iterations` per pyramid level (finest first; the number of levels is its length);
    `min_gradient` per level (grey levels of Sobel / 8: the textured-pixel threshold; lower on
    the coarse levels, where pyrDown has averaged the sensor noise away, so that the faint
    large-scale texture of plain walls can guide the first steps);
    `min_depth` / `max_depth` (depths outside are ignored; OpenCV divides depths above 10 by 5000,
    so `max_depth` may not exceed 10); `max_depth_diff` (points whose depths disagree by more
    after the alignment are outliers); `max_translation` / `max_rotation_deg` (OpenCV reports
    failure beyond these residual motions); `max_points_part` (share of pixels OpenCV samples);
    `warp_iterations` (fixed-point steps of the pre-warp); `mount_height` (camera above the body
    origin).

    `aligner`: 'opencv' runs ``cv2.Odometry`` (6-DoF, on frame t+1 pre-warped by the guess) and
    then the planar Gauss-Newton alignment from its result for `polish_iterations` iterations on
    the finest levels (finest first; empty: no polish); 'gauss-newton' runs only the planar Gauss-Newton, on every level, from the guess.
    `opencv_level`: the pyramid level of the working size at which OpenCV aligns (0: the working
    size; 1: half of it, with the iterations and gradient thresholds of levels 1 and up), leaving
    the finer levels to the polish; it must be below the number of polish levels.
    `planar_fallback`: where the 'opencv' alignment fails its check for one of
    `fallback_reasons`, align again with the planar Gauss-Newton alone (every level, from the
    guess) and use that result when it passes, with `fallback_floor` (m, m, rad) added in
    quadrature to its standard deviations (fitted on the train pairs it rescues, whose calibrated
    covariance alone covered 81 % of their errors within 2 sigma). The other reasons are left
    alone: where OpenCV's correction was implausibly large or its depths disagreed, the planar
    result that passes is as often a few centimetres off.
    `restarts`: where the result passes its check (RGB-D or depth only), the planar Gauss-Newton
    starts again from the guess moved sideways by each of these many stds of the guess's dy
    (`RESTART_SIDEWAYS_STD` m without a guess covariance), with `restart_iterations` per level
    (finest first; the coarsest only brings the start near a minimum); end points at least
    `restart_distance` m from the result and from each other are rivals, compared with the result
    by the robust cost per point over the points all of them keep in view, each residual capped at
    `restart_cap` sigmas. A rival cheaper by more than `restart_switch` capped and by more than
    `restart_switch_uncapped` uncapped replaces the result if it passes the check; rivals within
    `restart_tie` (capped) of the result make it their mixture, each weighted by its likelihood
    under the guess and its covariance (equally without one). Empty: no
    restarts. The thresholds were decided on train pairs (2000 of collection seed 1, 600 of seed 0).
    The restarts also run where the result fails its check for one of `restart_reasons`; a rival
    then replaces it by the same rule, and without one it stays refused.
    `travel_chi2`, `travel_switch_chi2`, `travel_window`: with a `travel` (the length of the
    translation measured by the wheels, and its std) given to `refine`, a result whose squared
    travel error in stds is at most `travel_chi2` passes the correction check however far it lies
    from the guess (the wheels agree with it; a VOT far off on a large side slip is what that
    check fires on most). A result that fails the check, or whose squared travel error exceeds
    `travel_switch_chi2`, is replaced by the restart rival that passes the check, agrees with the
    travel within `travel_switch_chi2`, costs at most `travel_window` (capped, per point) more
    than the result, and has the least squared Mahalanobis distance to the guess plus squared
    travel error, if that sum is below the result's (striped walls, whose sideways aliases cost
    the same, differ in the length of the translation); a result that is a mixture of ties is
    kept (see `RGBDRefiner._restart`). What then still disagrees with the travel by more than
    `travel_reject_chi2` fails the check ("travel disagrees"): on the train pairs such results
    were centimetres off under a covariance of millimetres. Decided on the train pairs at 341x192
    by a per-pair simulation of the rules over every minimum the restarts found: on the 2000 of
    seed 1, RGB-D FORWARD used MAE 0.18 / 0.34 -> 0.13 / 0.21 cm and 11 -> 1 pairs more than
    10 cm off on an axis (before the "travel disagrees" rule); nothing changed on the 600 of
    seed 0.
    RGB only always uses the planar Gauss-Newton, on frame t's pixels below the horizon placed on
    the floor plane up to `floor_prior_max_depth` m away. `point_stride`: pixel stride of frame t's
    points at the finest level of the Gauss-Newton and the covariance.

    Failure check (no ground truth): fewer than `min_points` points landing in frame t+1, an
    inlier fraction below `min_inlier_fraction` (points whose depths agree within
    `max_depth_diff`), a non-planar 6-DoF result (|dz| > `max_dz` m or tilt > `max_tilt_deg`), a
    correction of the guess with a squared Mahalanobis distance above `max_correction_chi2`
    under the guess covariance plus the refined one, OpenCV reporting failure, or a last
    Gauss-Newton step above `max_last_step` (m + m, and rad: the iteration had not settled).
    `step_tolerance` ends a level's iterations early.

    Covariance: `cov_calibration[mode]` = (variance factors, floor stds) on the Gauss-Newton
    covariance at the result.
    """

    size: tuple[int, int] | None = None
    iterations: tuple[int, ...] = (20, 10, 5)
    min_gradient: tuple[float, ...] = (10.0, 5.0, 3.0)
    min_depth: float = 0.1
    max_depth: float = 10.0
    max_depth_diff: float = 0.15
    max_translation: float = 0.6
    max_rotation_deg: float = 60.0
    max_points_part: float = 0.07
    warp_iterations: int = 2
    mount_height: float = 0.88
    min_points: int = 500
    min_inlier_fraction: float = 0.5
    max_dz: float = 0.02
    max_tilt_deg: float = 1.0
    max_correction_chi2: float = 16.27
    point_stride: int = 2
    floor_prior_max_depth: float = 4.0
    curvature_step: tuple[float, float, float] | None = (0.01, 0.01, 0.005)
    aligner: str = "opencv"
    polish_iterations: tuple[int, ...] = (4, 4)
    opencv_level: int = 0
    planar_fallback: bool = True
    fallback_reasons: tuple[str, ...] = ("not planar", "alignment failed")
    fallback_floor: tuple[float, float, float] = (0.005, 0.005, math.radians(0.1))
    restarts: tuple[float, ...] = (-3.0, -1.5, 1.5, 3.0)
    restart_iterations: tuple[int, ...] = (2, 2, 5)
    restart_distance: float = 0.02
    restart_cap: float = 3.0
    restart_switch: float = 0.02
    restart_switch_uncapped: float = 0.5
    restart_tie: float = 0.01
    restart_reasons: tuple[str, ...] = ("low inlier fraction", "correction too large")
    travel_chi2: float = 9.0
    travel_switch_chi2: float = 4.0
    travel_reject_chi2: float = 16.0
    travel_window: float = 0.05
    step_tolerance: float = 1e-4
    max_last_step: float = 0.005
    cov_calibration: Mapping[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = field(
        default_factory=lambda: dict(DEFAULT_COV_CALIBRATION))

    def __post_init__(self) -> None:
        if self.size is not None:
            if len(self.size) != 2 or min(int(v) for v in self.size) < 16:
                raise ValueError(f"params.size must be (width, height) >= 16 pixels, got {self.size!r}")
        if len(self.iterations) < 1 or any(int(v) < 1 for v in self.iterations):
            raise ValueError(f"params.iterations must be positive counts, one per level, got {self.iterations!r}")
        if len(self.min_gradient) != len(self.iterations):
            raise ValueError(f"params.min_gradient needs one value per level ({len(self.iterations)}), "
                             f"got {self.min_gradient!r}")
        if not 0.0 <= self.min_depth < self.max_depth <= 10.0:
            raise ValueError(f"params.max_depth must be <= 10 m and above params.min_depth >= 0, got "
                             f"{self.max_depth}, {self.min_depth}")
        for name in ("floor_prior_max_depth", "max_depth_diff", "max_translation", "max_rotation_deg", "max_points_part",
                     "max_dz", "max_tilt_deg", "max_correction_chi2"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"params.{name} must be finite and > 0, got {v}")
        if self.curvature_step is not None and (len(self.curvature_step) != 3 or min(self.curvature_step) <= 0):
            raise ValueError(f"params.curvature_step must be None or 3 steps > 0 (m, m, rad), got {self.curvature_step!r}")
        if not 0.0 <= self.min_inlier_fraction <= 1.0:
            raise ValueError(f"params.min_inlier_fraction must be in [0, 1], got {self.min_inlier_fraction}")
        if self.point_stride < 1 or self.warp_iterations < 1 or self.min_points < 1:
            raise ValueError("params.point_stride, warp_iterations and min_points must be >= 1")
        if self.aligner not in ("opencv", "gauss-newton"):
            raise ValueError(f"params.aligner must be 'opencv' or 'gauss-newton', got {self.aligner!r}")
        if len(self.polish_iterations) > len(self.iterations) or any(int(v) < 1 for v in self.polish_iterations):
            raise ValueError(f"params.polish_iterations must be at most {len(self.iterations)} counts >= 1, "
                             f"got {self.polish_iterations!r}")
        if not 0 <= int(self.opencv_level) < max(1, len(self.polish_iterations)) or \
                int(self.opencv_level) >= len(self.iterations):
            raise ValueError(f"params.opencv_level must be in 0..{max(0, len(self.polish_iterations) - 1)} "
                             f"(below the polish levels and the iteration levels), got {self.opencv_level!r}")
        if any(r not in CHECK_REASONS for r in self.fallback_reasons):
            raise ValueError(f"params.fallback_reasons must be among {', '.join(CHECK_REASONS)}, "
                             f"got {self.fallback_reasons!r}")
        if len(self.fallback_floor) != 3 or not all(math.isfinite(v) and v >= 0 for v in self.fallback_floor):
            raise ValueError(f"params.fallback_floor must be 3 stds >= 0 (m, m, rad), got {self.fallback_floor!r}")
        if not all(math.isfinite(float(v)) for v in self.restarts):
            raise ValueError(f"params.restarts must be finite offsets (sideways stds), got {self.restarts!r}")
        if not 2 <= len(self.restart_iterations) <= len(self.iterations) or \
                any(int(v) < 1 for v in self.restart_iterations):
            raise ValueError(f"params.restart_iterations must be 2 to {len(self.iterations)} counts >= 1 (finest "
                             f"level first), got {self.restart_iterations!r}")
        for name in ("restart_distance", "restart_cap"):
            v = float(getattr(self, name))
            if not v > 0:
                raise ValueError(f"params.{name} must be > 0, got {v}")
        if any(r not in CHECK_REASONS for r in self.restart_reasons):
            raise ValueError(f"params.restart_reasons must be among {', '.join(CHECK_REASONS)}, "
                             f"got {self.restart_reasons!r}")
        for name in ("restart_switch", "restart_switch_uncapped", "restart_tie", "travel_chi2", "travel_switch_chi2",
                     "travel_reject_chi2", "travel_window"):
            v = float(getattr(self, name))
            if not (v >= 0 and not math.isnan(v)):
                raise ValueError(f"params.{name} must be >= 0 (math.inf: never), got {v}")
        if not (math.isfinite(self.step_tolerance) and self.step_tolerance > 0):
            raise ValueError(f"params.step_tolerance must be > 0, got {self.step_tolerance}")
        if not (math.isfinite(self.max_last_step) and self.max_last_step > 0):
            raise ValueError(f"params.max_last_step must be > 0, got {self.max_last_step}")
        for mode in MODES:
            if mode not in self.cov_calibration:
                raise ValueError(f"params.cov_calibration lacks mode {mode!r}")
            scale, floor = self.cov_calibration[mode]
            if len(scale) != 3 or len(floor) != 3 or min(scale) <= 0 or min(floor) < 0:
                raise ValueError(f"params.cov_calibration[{mode!r}] must be (3 factors > 0, 3 stds >= 0)")


@dataclass
class RefineResult:
    """What `RGBDRefiner.refine` returns.

    increment: (3,) float64, (dx m, dy m, dyaw rad), the body at t+1 in the body frame at t.
    cov: (3, 3) symmetric positive definite covariance of `increment` (m^2, m*rad, rad^2).
    ok: the failure check passed; when False, use the start guess (or the VOT) instead.
    reason: '' when ok, else why not: 'no image pair', 'alignment failed', 'few points',
    'low inlier fraction', 'not planar', 'correction too large' or (with a travel) 'travel disagrees'.
    mode: 'rgbd', 'rgb', 'depth', or '' when nothing could be aligned.
    diagnostics: numbers behind the check (points, inlier_fraction, dz, tilt_deg, correction_chi2,
    photometric / depth residual sigmas, seconds; planar_fallback 1 where the planar second
    opinion gave the result; with restarts: restart_rivals (how many distinct minima the restarts
    found), restart_gain (the best rival's capped cost per point minus the result's; negative:
    cheaper), restart_switched (1 where a rival replaced the result), restart_ties (rivals mixed
    into the result)); with a travel: travel_chi2 (the result's squared travel error in stds),
    travel_overruled (1 where the travel let a correction the guess found too large pass),
    travel_switched (1 where a rival that agrees with the travel replaced the result)).
    """

    increment: np.ndarray
    cov: np.ndarray
    ok: bool
    reason: str
    mode: str
    diagnostics: dict[str, float] = field(default_factory=dict)


def _correction(inc: np.ndarray, g: np.ndarray) -> np.ndarray:
    """`inc` minus the guess `g`, the yaw wrapped to (-pi, pi]."""
    corr = np.asarray(inc, dtype=float) - g
    corr[2] = se2.wrap_angle(float(corr[2]))
    return corr


def _travel_chi2(inc: np.ndarray, travel: tuple[float, float]) -> float:
    """Squared error, in stds, of the length of the increment's translation against `travel`."""
    return float(((math.hypot(float(inc[0]), float(inc[1])) - travel[0]) / travel[1]) ** 2)


def _image(frame: Any, name: str, attr: str) -> np.ndarray | None:
    if isinstance(frame, Mapping):
        x = frame.get(attr)
    elif hasattr(frame, "rgb") or hasattr(frame, "depth"):
        x = getattr(frame, attr, None)
    else:
        raise TypeError(f"{name}: expected an RGBDFrame, an object with rgb/depth attributes or a mapping, "
                        f"got {type(frame).__name__}")
    if x is None:
        return None
    if not isinstance(x, np.ndarray):
        raise TypeError(f"{name}.{attr}: expected a numpy array or None, got {type(x).__name__}")
    return None if x.size == 0 else x


class RGBDRefiner:
    """Refines SE(2) increments by dense alignment of consecutive RGB-D frames.

    ``RGBDRefiner(intrinsics, params).refine(frame_t, frame_t1, guess, guess_cov=None, travel=None)``:
    `intrinsics` describe the frames as given (PinholeIntrinsics, or any object with width,
    height, fx, fy, cx, cy); frames at another size are refused. Single-threaded OpenCV is the
    caller's choice (``cv2.setNumThreads``); the refiner does not change it.
    """

    def __init__(self, intrinsics: Any, params: RefineParams | None = None) -> None:
        self._cv2 = require_cv2()
        planar_kernels.require_numba()
        self.intrinsics = PinholeIntrinsics.of(intrinsics)
        self.params = params if params is not None else RefineParams()
        if not isinstance(self.params, RefineParams):
            raise TypeError(f"params: expected RefineParams, got {type(self.params).__name__}")
        p = self.params
        w, h = p.size if p.size is not None else (self.intrinsics.width, self.intrinsics.height)
        self.work = self.intrinsics.resized(int(w), int(h))
        self._prior = floor_depth_prior(self.work, p.mount_height, p.floor_prior_max_depth)
        self._opencv_k = self.work
        for _ in range(int(p.opencv_level)):
            self._opencv_k = _half(self._opencv_k)
        self._odometry: dict[str, Any] = {}
        # In a stream, frame t+1 of one pair is frame t of the next: each is resized once.
        self._frames = FrameMemo(4)

    def _odo(self, mode: str):
        if mode not in self._odometry:
            cv2, p = self._cv2, self.params
            s = cv2.OdometrySettings()
            lvl = int(p.opencv_level)
            s.setCameraMatrix(self._opencv_k.matrix().astype(np.float32))
            n = len(p.iterations) - lvl
            # OpenCV 5.1's Python binding reads these two settings from the first column of an
            # n x n matrix; a plain vector is misread (a single level, or a crash).
            it = np.zeros((n, n), np.int32)
            it[:, 0] = p.iterations[lvl:]
            s.setIterCounts(it)
            gm = np.zeros((n, n), np.float32)
            gm[:, 0] = p.min_gradient[lvl:]
            s.setMinGradientMagnitudes(gm)
            s.setMinDepth(p.min_depth)
            s.setMaxDepth(p.max_depth)
            s.setMaxDepthDiff(p.max_depth_diff)
            s.setMaxTranslation(p.max_translation)
            s.setMaxRotation(p.max_rotation_deg)
            s.setMaxPointsPart(p.max_points_part)
            kind = {"rgbd": cv2.OdometryType_RGB_DEPTH, "rgb": cv2.OdometryType_RGB,
                    "depth": cv2.OdometryType_DEPTH}[mode]
            self._odometry[mode] = cv2.Odometry(kind, s, cv2.OdometryAlgoType_COMMON)
        return self._odometry[mode]

    # ------------------------------------------------------------------ input handling
    def _check_frame(self, frame: Any, name: str) -> tuple[np.ndarray | None, np.ndarray | None]:
        k = self.intrinsics
        rgb, depth = _image(frame, name, "rgb"), _image(frame, name, "depth")
        if rgb is not None:
            if rgb.shape != (k.height, k.width, 3):
                raise ValueError(f"{name}.rgb: expected shape ({k.height}, {k.width}, 3) to match the "
                                 f"intrinsics, got {rgb.shape}")
            if rgb.dtype != np.uint8:
                raise TypeError(f"{name}.rgb: expected uint8, got {rgb.dtype}")
        if depth is not None:
            if depth.shape != (k.height, k.width):
                raise ValueError(f"{name}.depth: expected shape ({k.height}, {k.width}) to match the "
                                 f"intrinsics, got {depth.shape}")
            if not np.issubdtype(depth.dtype, np.floating):
                raise TypeError(f"{name}.depth: expected float metres, got {depth.dtype}")
            if not np.all(np.isfinite(depth)) or depth.min() < 0:
                raise ValueError(f"{name}.depth: values must be finite metres >= 0 (0 = no reading)")
        return rgb, depth

    @staticmethod
    def _check_guess(guess: Any, guess_cov: Any) -> tuple[np.ndarray, np.ndarray | None]:
        g = np.asarray(guess, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"guess: expected a finite (dx, dy, dyaw) increment, got {guess!r}")
        if guess_cov is None:
            return g, None
        c = np.asarray(guess_cov, dtype=float)
        if c.shape != (3, 3) or not np.all(np.isfinite(c)):
            raise ValueError(f"guess_cov: expected a finite 3x3 matrix, got shape {c.shape}")
        if not np.allclose(c, c.T, rtol=1e-6, atol=1e-12):
            raise ValueError("guess_cov: must be symmetric")
        if np.linalg.eigvalsh(c).min() <= 0:
            raise ValueError("guess_cov: must be positive definite")
        return g, c

    @staticmethod
    def _check_travel(travel: Any) -> tuple[float, float] | None:
        if travel is None:
            return None
        t = np.asarray(travel, dtype=float)
        if t.shape != (2,) or not np.all(np.isfinite(t)) or t[0] < 0 or t[1] <= 0:
            raise ValueError(f"travel: expected (length m >= 0, std m > 0), got {travel!r}")
        return float(t[0]), float(t[1])

    # ------------------------------------------------------------------ the alignment
    def refine(self, frame_t: Any, frame_t1: Any, guess: Sequence[float] | np.ndarray,
               guess_cov: np.ndarray | None = None, travel: Sequence[float] | None = None) -> RefineResult:
        """Refine the increment from frame t to frame t+1, starting at `guess` (dx m, dy m,
        dyaw rad; body at t+1 in body at t). `guess_cov` (3x3), when given, is the guess's
        covariance, used by the failure check to judge the size of the correction. `travel`,
        when given, is (length m, std m) of the translation as an independent sensor measured
        it (`travel_from_wheels` on a straight drive): it overrules the correction check where it
        agrees with the result and picks among the restarts' minima where it does not (see
        `RefineParams`). Uses RGB-D when both frames have RGB and depth, else RGB only, else
        depth only."""
        import time

        start, cpu_start = time.perf_counter(), time.process_time()
        rgb0, dep0 = self._check_frame(frame_t, "frame_t")
        rgb1, dep1 = self._check_frame(frame_t1, "frame_t1")
        g, gcov = self._check_guess(guess, guess_cov)
        trv = self._check_travel(travel)
        p = self.params
        has_rgb = rgb0 is not None and rgb1 is not None
        has_depth = (dep0 is not None and dep1 is not None
                     and min(np.count_nonzero(dep0), np.count_nonzero(dep1)) >= p.min_points)
        mode = "rgbd" if has_rgb and has_depth else "rgb" if has_rgb else "depth" if has_depth else ""
        if not mode:
            return self._unusable(g, gcov, "no image pair", "", {})
        gray0, d0, gray1, d1 = self._working_images(mode, rgb0, dep0, rgb1, dep1)
        opencv = mode != "rgb" and p.aligner == "opencv"
        result, levels = self._align(mode, gray0, d0, gray1, d1, g, gcov, opencv, trv)
        if opencv and not result.ok and p.planar_fallback and result.reason in p.fallback_reasons:
            # OpenCV's 6-DoF alignment flags a few per cent of pairs (most often a result off
            # the plane of motion) whose planar alignment from the same start is fine: the
            # planar Gauss-Newton on every level, with the same checks, is the second opinion.
            second, second_levels = self._align(mode, gray0, d0, gray1, d1, g, gcov, False, trv)
            if second.ok:
                second.diagnostics["planar_fallback"] = 1.0
                cov = second.cov + np.diag(np.square(np.asarray(p.fallback_floor, dtype=float)))
                result = RefineResult(second.increment, cov, True, "", mode, second.diagnostics)
                levels = second_levels
        if (result.ok or result.reason in p.restart_reasons) and levels and mode != "rgb" and p.restarts:
            result = self._restart(mode, gray0, d0, gray1, d1, levels, result, g, gcov, trv)
        if result.ok and result.diagnostics.get("travel_chi2", 0.0) > p.travel_reject_chi2:
            result = RefineResult(result.increment, result.cov, False, "travel disagrees", mode, result.diagnostics)
        result.diagnostics["seconds"] = time.perf_counter() - start
        result.diagnostics["cpu_seconds"] = time.process_time() - cpu_start
        return result

    def _align(self, mode: str, gray0: np.ndarray | None, d0: np.ndarray, gray1: np.ndarray | None,
               d1: np.ndarray, g: np.ndarray, gcov: np.ndarray | None, opencv: bool,
               travel: tuple[float, float] | None = None) -> tuple[RefineResult, list[_Level]]:
        """One alignment of the working images from the guess `g`, with its covariance and its
        failure check: OpenCV's 6-DoF alignment polished by the planar Gauss-Newton on the finest
        levels when `opencv`, else the planar Gauss-Newton on every level. Also returns the
        pyramid levels it built (finest first)."""
        p = self.params
        gn_iters = tuple(p.polish_iterations) if opencv else tuple(p.iterations)
        n_gn = len(gn_iters)
        pyr = self._pyramid(mode, gray0, d0, gray1, d1, max(1, n_gn))
        planar = {"dz": 0.0, "tilt": 0.0}
        inc, aligned = g, True
        if opencv:
            lk, ld0, lg0, lg1, ld1 = pyr[p.opencv_level]
            tcam, aligned = self._opencv(mode, _gray_u8(lg0), ld0, _gray_u8(lg1), ld1, g, lk)
            if tcam is None:
                return self._unusable(g, gcov, "alignment failed", mode, {"planar_fallback": 0.0}), []
            inc, planar = camera_to_se2(tcam, p.mount_height)
        levels = self._levels(pyr)
        if n_gn > 0:
            inc, converged = self._gauss_newton(levels, inc, gn_iters)
            aligned = aligned and converged
        return self._finish(mode, levels[0], inc, aligned, planar, g, gcov, travel), levels

    def _pyramid(self, mode: str, gray0: np.ndarray | None, d0: np.ndarray, gray1: np.ndarray | None,
                 d1: np.ndarray, n: int) -> list[tuple[PinholeIntrinsics, np.ndarray, Any, Any, Any]]:
        use_rgb = mode != "depth"
        return _pyramid(self.work, n, d0, gray0 if use_rgb else None, gray1 if use_rgb else None,
                        d1 if mode != "rgb" else None)

    def _levels(self, pyr: Sequence[tuple[PinholeIntrinsics, np.ndarray, Any, Any, Any]], first: int = 0
                ) -> list[_Level]:
        """The Gauss-Newton levels of pyramid entries (level `first` onwards)."""
        p = self.params
        return [_Level(kk, dd0, i0, i1, dd1, p.point_stride if lvl == 0 else 1, p.min_gradient[lvl],
                       p.min_depth, p.max_depth) for lvl, (kk, dd0, i0, i1, dd1) in enumerate(pyr) if lvl >= first]

    def _finish(self, mode: str, level: _Level, inc: np.ndarray, aligned: bool, planar: Mapping[str, float],
                g: np.ndarray, gcov: np.ndarray | None, travel: tuple[float, float] | None = None) -> RefineResult:
        """The covariance and the failure check of the increment `inc` found on the finest level."""
        p = self.params
        stats = level.normal_equations(inc, p.max_depth_diff)
        hess = stats["hessian"]
        if p.curvature_step is not None and stats["points"] >= 10:
            hess = self._profile_hessian(level, inc, stats)
        cov = self._covariance(mode, hess, stats["points"])
        diag: dict[str, float] = {
            "points": float(stats["points"]), "inlier_fraction": float(stats["inlier_fraction"]),
            "sigma_photometric": float(stats["sigma_i"]), "sigma_depth": float(stats["sigma_d"]),
            "dz": planar["dz"], "tilt_deg": math.degrees(planar["tilt"]),
            "aligned": float(bool(aligned)), "planar_fallback": 0.0,
        }
        corr = _correction(inc, g)
        if gcov is not None:
            diag["correction_chi2"] = float(corr @ np.linalg.solve(gcov + cov, corr))
        if travel is not None:
            diag["travel_chi2"] = _travel_chi2(inc, travel)
        reason = ""
        if not aligned:
            reason = "alignment failed"
        elif stats["points"] < p.min_points:
            reason = "few points"
        elif mode != "rgb" and stats["inlier_fraction"] < p.min_inlier_fraction:
            reason = "low inlier fraction"
        elif abs(planar["dz"]) > p.max_dz or math.degrees(planar["tilt"]) > p.max_tilt_deg:
            reason = "not planar"
        elif diag.get("correction_chi2", 0.0) > p.max_correction_chi2:
            if diag.get("travel_chi2", math.inf) <= p.travel_chi2:
                diag["travel_overruled"] = 1.0
            else:
                reason = "correction too large"
        return RefineResult(np.asarray(inc, dtype=float), cov, not reason, reason, mode, diag)

    def _restart(self, mode: str, gray0: np.ndarray | None, d0: np.ndarray, gray1: np.ndarray | None,
                 d1: np.ndarray, levels: list[_Level], result: RefineResult, g: np.ndarray,
                 gcov: np.ndarray | None, travel: tuple[float, float] | None = None) -> RefineResult:
        """Looks for other minima along the sideways axis: the planar Gauss-Newton starts again
        at the guess moved sideways by each of `restarts` (in the guess's sideways stds), on the
        coarsest level and then the finest two. End points at least `restart_distance` from the
        result and from each other are rivals. The result and its rivals are compared by the
        robust cost, residuals capped at `restart_cap` sigmas, of the points that all of them
        keep in view, per point: a rival cheaper by more than `restart_switch` (and by more than
        `restart_switch_uncapped` without the cap) that passes the failure check replaces the
        result; rivals within `restart_tie` of the (new) result are ties, and the result becomes
        their mixture (mean and the covariance that covers the spread), weighted by the guess.
        A result that failed its check is never mixed: a rival replaces it or it stays refused.
        With a `travel`, a result that fails the check or disagrees with the travel may be
        replaced by a rival that agrees with it (`RefineParams`, travel_switch_chi2).

        Striped or blank walls that fill the view leave the sideways motion ambiguous: the
        alignment then settles in the minimum next to its start, which can be a stripe or two
        away from the truth, with a covariance of millimetres."""
        p = self.params
        if len(levels) < 2:
            return result
        n_levels = len(p.restart_iterations)
        coarse = levels[:n_levels]
        if len(coarse) < n_levels:
            pyr = self._pyramid(mode, gray0, d0, gray1, d1, n_levels)
            coarse = coarse + self._levels(pyr, first=len(coarse))
        sy = math.sqrt(gcov[1, 1]) if gcov is not None else RESTART_SIDEWAYS_STD
        found = [result.increment]
        iters = tuple(p.restart_iterations)

        def distinct(inc: np.ndarray) -> bool:
            return min(float(np.hypot(*(inc - f)[:2])) for f in found) >= p.restart_distance

        for offset in p.restarts:
            start = g.copy()
            start[1] += offset * sy
            inc, ok = self._gauss_newton(coarse[-1:], start, iters[-1:])
            if not ok or not distinct(inc):
                continue
            inc, ok = self._gauss_newton(coarse[:-1], inc, iters[:-1])
            if ok and distinct(inc):
                found.append(inc)
        diag = result.diagnostics
        diag.update(restart_rivals=float(len(found) - 1), restart_gain=0.0, restart_switched=0.0,
                    restart_ties=0.0)
        if len(found) == 1:
            return result
        level = levels[0]
        terms = [level.normal_equations(f, p.max_depth_diff) for f in found]
        seen = np.logical_and.reduce([level.in_view(f) for f in found])
        common = dict(terms[0])
        common["sel_d"] = np.logical_or.reduce([t["sel_d"] for t in terms]) & seen
        common["sel_i"] = np.logical_or.reduce([t["sel_i"] for t in terms]) & seen
        n = max(1, int(np.count_nonzero(common["sel_d"] | common["sel_i"])))
        capped = np.array([level.robust_cost(f, common, p.restart_cap) for f in found]) / n
        plain = np.array([level.robust_cost(f, common) for f in found]) / n
        gain = capped[1:] - capped[0]
        best = 1 + int(np.argmin(gain))
        diag["restart_gain"] = float(gain.min())
        base = 0
        planar = {"dz": 0.0, "tilt": 0.0}
        if gain[best - 1] < -p.restart_switch and plain[best] - plain[0] < -p.restart_switch_uncapped:
            rival = self._finish(mode, level, found[best], True, planar, g, gcov, travel)
            if rival.ok:
                rival.diagnostics.update({k: v for k, v in diag.items() if k.startswith("restart_")},
                                         restart_switched=1.0)
                result, diag, base = rival, rival.diagnostics, best
        ties = [j for j in range(len(found)) if abs(capped[j] - capped[base]) <= p.restart_tie]
        diag["restart_ties"] = float(len(ties) - 1)
        if result.ok and len(ties) > 1:
            # Ties are a valley of equal cost (a blank wall), not separate aliases: the length
            # of the translation would pick one of the two points where the valley crosses it, and
            # the mixture's covariance already spans the valley; the travel does not choose here.
            result = self._mixture(result, found, ties, base, g, gcov)
            if travel is not None:
                result.diagnostics["travel_chi2"] = _travel_chi2(result.increment, travel)
            return result
        if travel is None or (result.ok and diag.get("travel_chi2", 0.0) <= p.travel_switch_chi2):
            return result
        # The images cannot tell the sideways aliases of a striped wall apart; the length of the
        # translation can, where the wheels measured it. Among the minima the images leave
        # (within travel_window of the result's cost) that agree with the travel, the guess and
        # the travel together choose.
        ref = capped[base] if result.ok else math.inf
        agree = [j for j in range(len(found)) if j != base and capped[j] - ref <= p.travel_window
                 and _travel_chi2(found[j], travel) <= p.travel_switch_chi2]
        rivals = [r for r in (self._finish(mode, level, found[j], True, planar, g, gcov, travel) for j in agree) if r.ok]
        if not rivals:
            return result

        def score(r: RefineResult) -> float:
            corr = _correction(r.increment, g)
            prior = float(corr @ np.linalg.solve(gcov + r.cov, corr)) if gcov is not None else 0.0
            return prior + _travel_chi2(r.increment, travel)

        pick = min(rivals, key=score)
        if result.ok and score(pick) >= score(result):
            return result
        pick.diagnostics.update({k: v for k, v in diag.items() if k.startswith("restart_")}, travel_switched=1.0)
        return pick

    @staticmethod
    def _mixture(result: RefineResult, found: Sequence[np.ndarray], ties: Sequence[int], base: int,
                 g: np.ndarray, gcov: np.ndarray | None) -> RefineResult:
        """The mixture of the tied minima `found[ties]` around `found[base]` (the result):
        mean and the covariance that covers their spread, each weighted by its likelihood under
        the guess (equally without a guess covariance)."""
        diag = result.diagnostics
        offsets = np.array([found[j] - found[base] for j in ties])
        offsets[:, 2] = [se2.wrap_angle(float(a)) for a in offsets[:, 2]]
        # The images cannot tell the ties apart; the guess can, a little: each is weighted by its
        # likelihood under the guess (equally without a guess covariance).
        weights = np.ones(len(ties))
        if gcov is not None:
            spread_cov = gcov + result.cov
            chi2 = np.array([d @ np.linalg.solve(spread_cov, d) for d in (found[base] + offsets - g)])
            weights = np.exp(-0.5 * (chi2 - chi2.min()))
        weights = weights / weights.sum()
        mean_offset = weights @ offsets
        spread = offsets - mean_offset
        inc = found[base] + mean_offset
        inc[2] = se2.wrap_angle(float(inc[2]))
        cov = result.cov + (spread * weights[:, None]).T @ spread
        return RefineResult(inc, 0.5 * (cov + cov.T), True, "", result.mode, diag)

    def _working_images(self, mode: str, rgb0: np.ndarray | None, dep0: np.ndarray | None,
                        rgb1: np.ndarray | None, dep1: np.ndarray | None
                        ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None, np.ndarray]:
        """(grey t, depth t, grey t+1, depth t+1) at the working size for `mode`: grey uint8 (None
        without RGB), depth float32 metres with 0 beyond max_depth (RGB only: the floor prior)."""
        gray0 = gray1 = None
        if mode != "depth":
            gray0, gray1 = (self._frames.get("gray", x, self._working_gray) for x in (rgb0, rgb1))
        if mode == "rgb":
            return gray0, self._prior, gray1, self._prior
        d0, d1 = (self._frames.get("depth", x, self._working_depth) for x in (dep0, dep1))
        return gray0, d0, gray1, d1

    def _working_gray(self, rgb: np.ndarray) -> np.ndarray:
        g = _resize_gray(self._cv2.cvtColor(rgb, self._cv2.COLOR_RGB2GRAY), self.work.width, self.work.height)
        g.setflags(write=False)  # shared by the pairs the frame belongs to
        return g

    def _working_depth(self, depth: np.ndarray) -> np.ndarray:
        p = self.params
        d = _resize_depth(np.minimum(depth, p.max_depth + 1.0), self.work.width, self.work.height)
        d = np.where(d <= p.max_depth, d, 0.0).astype(np.float32)
        d.setflags(write=False)
        return d

    def _opencv(self, mode: str, gray0: np.ndarray | None, d0: np.ndarray, gray1: np.ndarray | None,
                d1: np.ndarray, guess: np.ndarray, k: PinholeIntrinsics) -> tuple[np.ndarray | None, bool]:
        """OpenCV's 6-DoF alignment of frame t with frame t+1 pre-warped by the guess, on images
        of camera `k` (pyramid level `opencv_level` of the working size); returns (camera t+1 in
        camera t (4x4) or None, OpenCV's success flag)."""
        cv2 = self._cv2
        (img0, dep0, img1, dep1, mask1), gcam = self.prewarped_frames(gray0, d0, gray1, d1, guess, k)
        src = cv2.OdometryFrame(image=img0, depth=dep0)
        dst = cv2.OdometryFrame(image=img1, depth=dep1, mask=mask1)
        odo = self._odo(mode)
        try:
            odo.prepareFrames(src, dst)
            cv_ok, rt = odo.compute(src, dst)
        except cv2.error:
            return None, False
        if rt is None or not np.all(np.isfinite(rt)):
            return None, False
        # OpenCV's Rt maps points of the source (frame t) into the destination (the rendering from
        # V), so the rendering's pose in camera t is Rt^-1, and camera t+1 in camera t is Rt^-1 G.
        return _inv(np.asarray(rt, dtype=float)) @ gcam, bool(cv_ok)

    def prewarped_frames(self, gray0: np.ndarray | None, d0: np.ndarray, gray1: np.ndarray | None,
                         d1: np.ndarray, guess: np.ndarray, k: PinholeIntrinsics | None = None
                         ) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """What OpenCV aligns, at the working size (or that of camera `k`): ((grey t uint8,
        depth t float32 m, grey of frame t+1 re-rendered from where camera t is if `guess` is
        right, its depth, its mask of pixels seen (uint8 255)), the guess as a camera transform
        (4x4))."""
        k, p = (self.work if k is None else k), self.params
        h, w = k.height, k.width
        gcam = se2_to_camera(guess, p.mount_height)
        src_img = gray1 if gray1 is not None else np.zeros((h, w), np.uint8)
        warped, dwarp = reproject_frame(src_img, d1, gcam, k, p.warp_iterations, p.max_depth)
        # Where the rendering has no depth (outside t+1's view, disocclusions) the pixels are
        # masked out, but OpenCV still estimates the normals of their neighbours from the depth
        # image, and zeros there bend those normals and bias the ICP term by millimetres. Frame
        # t's depth is close to the rendering's (the two views differ by the guess's error), so
        # it fills the holes for the normals while the mask keeps them out of the alignment.
        seen = dwarp > 0
        dfill = np.where(seen, dwarp, d0).astype(np.float32)
        mask = np.where(seen, 255, 0).astype(np.uint8)
        img0 = gray0 if gray0 is not None else np.zeros((h, w), np.uint8)
        img1 = np.clip(np.rint(warped), 0, 255).astype(np.uint8)
        return (img0, np.ascontiguousarray(d0, np.float32), img1, dfill, mask), gcam

    def _unusable(self, g: np.ndarray, gcov: np.ndarray | None, reason: str, mode: str,
                  diag: dict[str, float]) -> RefineResult:
        cov = gcov.copy() if gcov is not None else np.diag([1.0, 1.0, (math.pi / 2) ** 2])
        return RefineResult(g.copy(), cov, False, reason, mode, diag)

    # ------------------------------------------------------------------ residuals and covariance
    def _gauss_newton(self, levels: list[_Level], inc: np.ndarray, iterations: Sequence[int]
                      ) -> tuple[np.ndarray, bool]:
        """Planar Gauss-Newton on the given levels, coarsest first, from `inc`; returns the
        increment and whether the last step at the finest level was at most `max_last_step` (m
        and rad; a larger one means divergence or oscillation)."""
        p = self.params
        inc = np.asarray(inc, dtype=float).copy()
        delta = np.full(3, np.inf)
        for lvl in reversed(range(len(iterations))):
            for _ in range(int(iterations[lvl])):
                t = levels[lvl].normal_equations(inc, p.max_depth_diff)
                hm = t["hessian"]
                if t["points"] < 30 or not np.trace(hm) > 0:
                    return inc, False
                try:
                    delta = -np.linalg.solve(hm + 1e-9 * np.trace(hm) * np.eye(3), t["gradient"])
                except np.linalg.LinAlgError:
                    return inc, False
                inc = inc + delta
                inc[2] = se2.wrap_angle(float(inc[2]))
                if abs(delta[0]) + abs(delta[1]) < p.step_tolerance and abs(delta[2]) < p.step_tolerance:
                    break
        ok = bool(np.all(np.isfinite(inc)) and np.abs(delta[:2]).sum() <= p.max_last_step
                  and abs(delta[2]) <= p.max_last_step)
        return inc, ok

    def _profile_hessian(self, level: _Level, inc: np.ndarray, terms: Mapping[str, Any]) -> np.ndarray:
        """The Gauss-Newton Hessian with each axis rescaled to the curvature the robust cost
        really has along it, measured by central differences over steps of 1-2 pixels.

        J^T J counts the image gradients of sensor noise as information: in front of a blank
        wall the noise's gradients make the sideways direction look as well determined as any,
        and the result stays near the start, centimetres off, with a covariance of millimetres.
        A shift of a pixel or more gives the noise a fresh, independent sample, so the cost along
        an unobserved direction stays flat, and the measured curvature says so."""
        p = self.params
        hess = terms["hessian"]
        # Steps are given at the native focal length; the same image motion at the working size.
        steps = np.asarray(p.curvature_step, dtype=float) * (self.intrinsics.fx / self.work.fx)
        c0 = level.robust_cost(inc, terms)
        scale = np.ones(3)
        for j in range(3):
            e = np.zeros(3)
            e[j] = steps[j]
            curv = (level.robust_cost(inc + e, terms)
                    + level.robust_cost(inc - e, terms) - 2.0 * c0) / steps[j] ** 2
            hjj = max(float(hess[j, j]), 1e-12)
            # A flat or concave profile (an unobserved direction) keeps 1e-4 of the information.
            scale[j] = math.sqrt(max(curv, 1e-4 * hjj) / hjj)
        return hess * np.outer(scale, scale)

    def _covariance(self, mode: str, hess: np.ndarray, points: int) -> np.ndarray:
        scale, floor = self.params.cov_calibration[mode]
        w, v = np.linalg.eigh(0.5 * (hess + hess.T))
        # An unobserved direction (a blank wall for ICP, say) has a near-zero eigenvalue; capping
        # its variance at that of a 1 m / 1 rad error keeps the matrix finite for the gate.
        w = np.maximum(w, 1.0)
        cov = (v / w) @ v.T
        # Neighbouring pixels' residuals are correlated, so the information does not grow with
        # the number of points as the Hessian's sum says: the covariance is the Hessian's per
        # 1000 points, scaled by the calibration (which then holds across frame sizes).
        cov = cov * (max(points, 1) / 1000.0)
        sq = np.sqrt(np.asarray(scale, dtype=float))
        cov = cov * np.outer(sq, sq) + np.diag(np.square(np.asarray(floor, dtype=float)))
        return 0.5 * (cov + cov.T)

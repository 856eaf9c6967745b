"""A Manhattan-world compass: the camera's heading modulo 90 degrees from the straight edges of an
indoor scene, for a level camera (optical axis horizontal, image rows parallel to the floor).

Indoor scenes are mostly built along two horizontal axes at right angles: walls, floor tiles,
door frames, furniture. A horizontal scene line whose direction makes the angle psi with the
optical axis (positive towards the image's right) images as a segment whose plane through the
camera centre has the normal n = r1 x r2 (r1, r2: the rays of the segment's end points,
K^-1 (u, v, 1) in the camera frame x right, y down, z forward); the line's direction
(sin psi, 0, cos psi) lies in that plane, so n_x sin psi + n_z cos psi = 0. Every segment that is
not image-vertical (vertical scene lines carry no heading) gives one psi; the segments of the
scene's two axes agree on psi modulo 90 degrees, which is the camera's heading in the scene's
axes modulo 90 degrees (a body at yaw theta in a frame whose axes are the scene's sees psi =
theta mod 90 deg). The estimate is the weighted circular mode of 4 psi, refined by the weighted
mean of the segments within `inlier_deg` of it.

It is a reference without drift, unlike every relative one: the heading error it leaves does
not grow with the path (the README's "The Manhattan-world compass" has the measurements). What it
assumes: a level camera, and a scene whose straight edges mostly follow two orthogonal horizontal
axes; a view of a blank wall gives no reading (`CompassReading.ok` False), and a view dominated by
edges off those axes gives a wrong one, which a filter's Mahalanobis gate must catch.

Angles in radians; the reading's yaw lies in [-pi/4, pi/4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["CompassParams", "CompassReading", "ManhattanCompass", "wrap_quarter"]

QUARTER = math.pi / 2.0


def wrap_quarter(angle):
    """`angle` (rad; a float or an array) modulo 90 degrees, in [-pi/4, pi/4); a float for a float."""
    out = (np.asarray(angle, dtype=float) + QUARTER / 2.0) % QUARTER - QUARTER / 2.0
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class CompassParams:
    """Settings of `ManhattanCompass`; lengths in pixels of the image given.

    The covariance model: sigma = max(`sigma_floor`, `sigma_scale` / sqrt(W)), W the inliers'
    summed weight (length x conditioning)^2, fitted on 600 train-split frames at 341x192 (the
    median of |error| sqrt(W) is 0.30, so sigma_scale = 0.30 / 0.674)."""

    blur_sigma: float = 1.0  # px: Gaussian blur before the line detector (the camera's noise)
    min_length: float = 12.0  # px: shorter segments are mostly noise
    vertical_deg: float = 15.0  # segments within this of image-vertical are scene verticals
    min_conditioning: float = 0.2  # sin of the angle between a segment's plane normal and vertical
    inlier_deg: float = 2.0  # half-width of the mode's window
    min_inliers: int = 3
    min_weight: float = 1000.0  # px^2: the inliers' summed weight a reading needs
    sigma_scale: float = 0.445  # rad px
    sigma_floor: float = math.radians(0.15)  # rad

    def __post_init__(self) -> None:
        for name in ("blur_sigma", "min_length", "min_weight"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"CompassParams: {name} must be finite and >= 0, got {getattr(self, name)!r}")
        for name in ("vertical_deg", "inlier_deg"):
            if not 0.0 < getattr(self, name) < 45.0:
                raise ValueError(f"CompassParams: {name} must be in (0, 45) degrees, got {getattr(self, name)!r}")
        if not 0.0 <= self.min_conditioning < 1.0:
            raise ValueError(f"CompassParams: min_conditioning must be in [0, 1), got {self.min_conditioning!r}")
        if int(self.min_inliers) < 1:
            raise ValueError(f"CompassParams: min_inliers must be >= 1, got {self.min_inliers!r}")
        for name in ("sigma_scale", "sigma_floor"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"CompassParams: {name} must be finite and > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class CompassReading:
    """One frame's reading: `yaw` the camera's heading modulo 90 degrees in the scene's axes (rad,
    [-pi/4, pi/4); NaN without a reading), `sigma` its standard deviation (rad), `inliers` the
    segments that agree with it, `weight` their summed weight (px^2), `ok` whether it is a
    reading, `reason` why not ("" when ok)."""

    yaw: float
    sigma: float
    inliers: int
    weight: float
    ok: bool
    reason: str = ""


class ManhattanCompass:
    """The heading modulo 90 degrees of a level camera from one RGB frame (module docstring).

    `intrinsics`: the camera (`vo_model.refine.PinholeIntrinsics` or any object with width,
    height, fx, fy, cx, cy); frames must have its size."""

    def __init__(self, intrinsics: Any, params: CompassParams | None = None) -> None:
        from .refine import PinholeIntrinsics, require_cv2  # OpenCV only when a compass is built

        self._cv2 = require_cv2()
        self.intrinsics = PinholeIntrinsics.of(intrinsics)
        self.params = params if params is not None else CompassParams()
        if not isinstance(self.params, CompassParams):
            raise TypeError(f"params: expected CompassParams, got {type(self.params).__name__}")
        self._lsd = self._cv2.createLineSegmentDetector(self._cv2.LSD_REFINE_STD)
        self._grid = np.linspace(0.0, 2.0 * math.pi, 720, endpoint=False)

    def segments(self, rgb: np.ndarray) -> np.ndarray:
        """Line segments (N, 4) as (u1, v1, u2, v2) pixels of an (H, W, 3) uint8 RGB frame."""
        cv2 = self._cv2
        k = self.intrinsics
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[:2] != (k.height, k.width):
            raise ValueError(f"rgb: expected a ({k.height}, {k.width}, 3) frame, got shape {rgb.shape}")
        gray = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2GRAY)
        if self.params.blur_sigma > 0.0:
            gray = cv2.GaussianBlur(gray, (0, 0), self.params.blur_sigma)
        lines = self._lsd.detect(gray)[0]
        return np.zeros((0, 4), np.float64) if lines is None else lines.reshape(-1, 4).astype(np.float64)

    def line_angles(self, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per segment: psi (rad), the direction of the horizontal scene line it would image, its
        weight (length x conditioning)^2 (px^2), and whether it is usable (not image-vertical,
        long enough, well conditioned)."""
        k, p = self.intrinsics, self.params
        x1, y1 = (seg[:, 0] - k.cx) / k.fx, (seg[:, 1] - k.cy) / k.fy
        x2, y2 = (seg[:, 2] - k.cx) / k.fx, (seg[:, 3] - k.cy) / k.fy
        nx, ny, nz = y1 - y2, x2 - x1, x1 * y2 - y1 * x2  # (x1, y1, 1) x (x2, y2, 1)
        du, dv = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
        length = np.hypot(du, dv)
        # A horizontal line at the camera's height images on the horizon whatever its direction:
        # its plane's normal is vertical, and psi is ill-conditioned.
        cond = np.hypot(nx, nz) / np.maximum(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-12)
        vertical = np.abs(du) < np.abs(dv) * math.tan(math.radians(p.vertical_deg))
        usable = ~vertical & (length >= p.min_length) & (cond > p.min_conditioning)
        return np.arctan2(-nz, nx), (length * cond) ** 2, usable

    def read(self, rgb: np.ndarray) -> CompassReading:
        """The reading of one (H, W, 3) uint8 RGB frame."""
        p = self.params
        seg = self.segments(rgb)
        if len(seg) == 0:
            return CompassReading(math.nan, math.nan, 0, 0.0, False, "no segments")
        psi, weight, usable = self.line_angles(seg)
        if int(usable.sum()) < p.min_inliers:
            return CompassReading(math.nan, math.nan, int(usable.sum()), 0.0, False, "too few segments")
        a = np.mod(4.0 * psi[usable], 2.0 * math.pi)
        w = weight[usable]
        width = math.radians(4.0 * p.inlier_deg)
        # Kernel density on the circle of 4 psi: both axes of the scene fold onto one mode.
        density = np.exp((np.cos(self._grid[:, None] - a[None, :]) - 1.0) / width ** 2) @ w
        mode = float(self._grid[int(np.argmax(density))])
        for _ in range(3):
            d = np.angle(np.exp(1j * (a - mode)))
            inl = np.abs(d) < width
            mode += float(np.sum(w[inl] * d[inl]) / max(float(np.sum(w[inl])), 1e-12))
        d = np.angle(np.exp(1j * (a - mode)))
        inl = np.abs(d) < width
        n, total = int(inl.sum()), float(np.sum(w[inl]))
        yaw = wrap_quarter(mode / 4.0)
        if n < p.min_inliers or total < p.min_weight:
            return CompassReading(yaw, math.nan, n, total, False, "too little edge support")
        sigma = max(p.sigma_floor, p.sigma_scale / math.sqrt(total))
        return CompassReading(yaw, sigma, n, total, True)

"""Pre-alignment of frame t+1 by a known motion of the camera: a pure yaw, or (with the depth of
frame t) a planar SE(2) motion.

For a turn the image moves by ~34 px of 80 (30 deg of 70 deg HFOV), more than local filters see,
so frame t+1 is warped back by the action's nominal yaw and the network only has to read the
few-pixel residual. For a pure yaw `theta` (CCW positive, REP-103) of a pinhole camera with focal
length f (pixels) and principal point c, the aligned image at pixel (u, v) samples frame t+1 at

    u' = c_u - f tan(b - theta),   v' = c_v + (v - c_v) cos(b) / cos(b - theta),
    b = atan((c_u - u) / f)   (the bearing of the pixel column, left positive),

which is exact for any scene depth. The z-depth of a point also changes with its bearing, by
cos(b) / cos(b - theta); ``rescale_depth`` applies that to depth images so the aligned depth is
the z-depth in the frame at t. Pixel coordinates are pixel-centre indices (0 .. W-1), principal
point at the image centre. Samples outside frame t+1 are 0.

With the z-depth of frame t, any planar motion (dx, dy, dyaw) of the body (REP-103, the camera on
the body's vertical axis looking along x) is a known warp too: each pixel of frame t is
back-projected, moved into the frame at t+1 and projected there (``motion_align``). Pixels without
depth (0) are treated as points at infinity, for which only the yaw matters, so the warp falls
back to the pure-yaw one there. Camera axes: X right, Y down, Z forward (optical axis); body axes:
x = Z, y = -X.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = ["yaw_align_grid", "yaw_align", "motion_align_grid", "motion_align", "focal_from_hfov"]


def focal_from_hfov(width: int, hfov_deg: float) -> float:
    """Focal length in pixels of an image `width` pixels wide with horizontal FOV `hfov_deg`."""
    return (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)


def yaw_align_grid(theta: torch.Tensor, height: int, width: int, focal: float
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Sampling grid (B, H, W, 2) for ``grid_sample(align_corners=True)`` and the depth scale
    cos(b) / cos(b - theta) (B, H, W) for yaws `theta` (B,) in radians."""
    dev, dt = theta.device, theta.dtype
    cu, cv = (width - 1) / 2.0, (height - 1) / 2.0
    u = torch.arange(width, device=dev, dtype=dt)
    v = torch.arange(height, device=dev, dtype=dt)
    b = torch.atan((cu - u) / focal)  # (W,)
    bt = b[None, :] - theta[:, None]  # (B, W)
    # Beyond +-90 deg of the optical axis nothing is visible; keep the cosine away from 0 so the
    # sample lands far outside the image (and reads 0) instead of producing inf.
    cos_bt = torch.cos(bt).clamp_min(1e-3)
    up = cu - focal * torch.tan(bt)  # (B, W)
    ratio = torch.cos(b)[None, :] / cos_bt  # (B, W)
    vp = cv + (v[None, :, None] - cv) * ratio[:, None, :]  # (B, H, W)
    gx = (2.0 * up / (width - 1) - 1.0)[:, None, :].expand(-1, height, -1)
    gy = 2.0 * vp / (height - 1) - 1.0
    scale = ratio[:, None, :].expand(-1, height, -1)
    return torch.stack([gx, gy], -1), scale


def yaw_align(image: torch.Tensor, theta: torch.Tensor, focal: float,
              rescale_depth: bool = False) -> torch.Tensor:
    """Warp images (B, C, H, W) of frame t+1 into the orientation of frame t, given the yaw
    `theta` (B,) of t+1 relative to t (radians, CCW positive). Returns a new tensor."""
    if image.dim() != 4 or theta.shape != image.shape[:1]:
        raise ValueError(f"yaw_align: expected image (B, C, H, W) and theta (B,), got "
                         f"{tuple(image.shape)} and {tuple(theta.shape)}")
    _, _, h, w = image.shape
    grid, scale = yaw_align_grid(theta.to(image.dtype), h, w, focal)
    out = F.grid_sample(image, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    if rescale_depth:
        out = out * scale[:, None]
    return out


def motion_align_grid(motion: torch.Tensor, depth_t: torch.Tensor, focal: float
                      ) -> torch.Tensor:
    """Sampling grid (B, H, W, 2) for ``grid_sample(align_corners=True)`` that reads frame t+1 at
    the projection of each pixel of frame t after the body moved by `motion` (B, 3) = (dx m,
    dy m, dyaw rad) of t+1 in the body frame at t. `depth_t` (B, H, W): z-depth of frame t in
    metres, 0 = no reading (treated as infinitely far)."""
    if depth_t.dim() != 3 or motion.shape != (depth_t.shape[0], 3):
        raise ValueError(f"motion_align_grid: expected depth (B, H, W) and motion (B, 3), got "
                         f"{tuple(depth_t.shape)} and {tuple(motion.shape)}")
    _, height, width = depth_t.shape
    dev, dt = depth_t.device, depth_t.dtype
    cu, cv = (width - 1) / 2.0, (height - 1) / 2.0
    u = torch.arange(width, device=dev, dtype=dt)[None, None, :]
    v = torch.arange(height, device=dev, dtype=dt)[None, :, None]
    valid = depth_t > 0
    # A point at infinity: any positive depth with the translation switched off gives its ray.
    z = torch.where(valid, depth_t, torch.ones_like(depth_t))
    keep = valid.to(dt)
    tx = motion[:, 0, None, None].to(dt) * keep
    ty = motion[:, 1, None, None].to(dt) * keep
    yaw = motion[:, 2, None, None].to(dt)
    c, s = torch.cos(yaw), torch.sin(yaw)
    bx = z  # body frame at t: forward
    by = -(u - cu) * z / focal  # body frame at t: left
    # Into the body frame at t+1: R(-yaw) (p - t).
    qx = c * (bx - tx) + s * (by - ty)
    qy = -s * (bx - tx) + c * (by - ty)
    # Points behind (or at) the camera at t+1 are not visible there: keep the divisor away from 0
    # and send them far outside the image, where grid_sample reads 0.
    ahead = qx > 1e-3
    zq = torch.where(ahead, qx, torch.ones_like(qx))
    up = torch.where(ahead, cu - focal * qy / zq, torch.full_like(qx, -10.0 * width))
    vp = cv + (v - cv) * z / zq
    gx = 2.0 * up / (width - 1) - 1.0
    gy = 2.0 * vp / (height - 1) - 1.0
    return torch.stack([gx, gy], -1)


def motion_align(image: torch.Tensor, motion: torch.Tensor, depth_t: torch.Tensor, focal: float,
                 is_depth: bool = False) -> torch.Tensor:
    """Warp images (B, C, H, W) of frame t+1 into the view of frame t, given the body motion
    `motion` (B, 3) (dx m, dy m, dyaw rad; t+1 in the body frame at t) and the z-depth of frame t
    `depth_t` (B, H, W) in metres (0 = none). With `is_depth`, `image` is the z-depth of frame t+1
    (B, 1, H, W), and each sampled depth is re-expressed as the z-depth of the same 3-D point in
    the camera at t (0 stays 0), so an exact motion makes it equal to `depth_t` where both see the
    same surface. Returns a new tensor."""
    if image.dim() != 4 or tuple(depth_t.shape) != (image.shape[0], *image.shape[2:]):
        raise ValueError(f"motion_align: expected image (B, C, H, W) and depth (B, H, W), got "
                         f"{tuple(image.shape)} and {tuple(depth_t.shape)}")
    grid = motion_align_grid(motion.to(image.dtype), depth_t.to(image.dtype), focal)
    out = F.grid_sample(image, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    if not is_depth:
        return out
    _, _, h, w = image.shape
    cu = (w - 1) / 2.0
    up = (grid[..., 0] + 1.0) * (w - 1) / 2.0  # sampled column in frame t+1
    d1 = out[:, 0]
    yaw = motion[:, 2, None, None].to(image.dtype)
    # The point seen at (up, d1) in the camera at t+1, in the body frame at t+1 ...
    px, py = d1, -(up - cu) * d1 / focal
    # ... and its forward coordinate in the body frame at t (= z-depth in the camera at t).
    z0 = torch.cos(yaw) * px - torch.sin(yaw) * py + motion[:, 0, None, None].to(image.dtype)
    return torch.where(d1 > 0, z0, torch.zeros_like(z0))[:, None]

"""Pre-alignment of frame t+1 by a known yaw of the camera about its vertical axis.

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
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = ["yaw_align_grid", "yaw_align", "focal_from_hfov"]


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

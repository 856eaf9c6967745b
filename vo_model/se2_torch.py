"""SE(2) operations on torch tensors of shape (..., 3) = (x, y, yaw), differentiable.

The twin of ``fusion.se2`` for losses: same conventions (REP-103, yaw CCW, wrapped to (-pi, pi]).
"""

from __future__ import annotations

import math

import torch

__all__ = ["wrap_angle", "compose", "inverse", "between", "rot2"]


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles (radians) to (-pi, pi]."""
    w = torch.remainder(a + math.pi, 2.0 * math.pi) - math.pi
    return torch.where(w <= -math.pi, w + 2.0 * math.pi, w)


def rot2(yaw: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 2, 2) of angles `yaw` (radians)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)


def compose(a: torch.Tensor, b: torch.Tensor, wrap: bool = True) -> torch.Tensor:
    """a * b: increment b (in frame a) applied to pose a."""
    c, s = torch.cos(a[..., 2]), torch.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    th = a[..., 2] + b[..., 2]
    return torch.stack([x, y, wrap_angle(th) if wrap else th], -1)


def inverse(a: torch.Tensor, wrap: bool = True) -> torch.Tensor:
    """inverse(a): the parent frame expressed in frame a."""
    c, s = torch.cos(a[..., 2]), torch.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    th = -a[..., 2]
    return torch.stack([x, y, wrap_angle(th) if wrap else th], -1)


def between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """inverse(a) * b: pose b in the frame of pose a."""
    return compose(inverse(a, wrap=False), b)

"""Iterated pre-warp at inference: warp frame t+1 by the current estimate and read the residual
again.

The VOT with a pre-warp learns to read the misalignment left after warping frame t+1 by the
action's nominal motion N, and outputs the motion M = N * r for a residual r. Warped by an
estimate E instead, the same network sees the residual r' = E^-1 * M_true and outputs N * r', so
the corrected estimate is E * (N^-1 * output). Each pass costs one forward. The covariance is
the last pass's (the uncertainty of the residual read there). SE(2) increments (dx m, dy m,
dyaw rad), body frame at t.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch

from . import se2_torch
from .config import NOMINAL_MOTION
from .model import VOT, VOOutput

__all__ = ["iterate"]


@torch.no_grad()
def iterate(model: VOT, batch: Mapping[str, torch.Tensor], modalities: Sequence[str] | None,
            iterations: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean (B, 3) and covariance (B, 3, 3) after `iterations` passes (1 = the plain forward)."""
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    out: VOOutput = model(batch, modalities)
    est, cov = out.mean, out.cov
    if iterations == 1 or not model.config.prealign:
        return est, cov
    action = torch.as_tensor(batch["action"]).long().to(est.device)
    nominal = torch.tensor(NOMINAL_MOTION, device=est.device, dtype=est.dtype)[action]
    for _ in range(iterations - 1):
        out = model(batch, modalities, warp_motion=est)
        est = se2_torch.compose(est, se2_torch.between(nominal, out.mean))
        cov = out.cov
    return est, cov

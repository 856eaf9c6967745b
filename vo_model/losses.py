"""Training losses: the paper's L2, a Gaussian NLL with the full covariance (optionally beta-NLL),
and the geometric inverse-consistency loss of Zhao et al. (2021).

Normalised target units: z = (delta - mu_a) / s_a with the per-action mean mu_a and std s_a of the
training targets (identity when the model has no residual target). Physical units: m, m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from . import se2_torch
from .model import VOT, VOOutput

__all__ = ["normalize_target", "l2_loss", "gaussian_nll", "invariance_loss", "LossWeights"]


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms; `axis` scales the L2 per axis (dx, dy, dyaw)."""

    l2: float = 1.0
    nll: float = 1.0
    beta: float = 0.5  # beta-NLL exponent (Seitzer et al. 2022); 0 = plain NLL
    invariance: float = 1.0
    axis: tuple[float, float, float] = (1.0, 1.0, 1.0)
    l2_units: str = "normalized"  # "normalized" (per-action std units) | "physical" (m, m, rad)


def normalize_target(model: VOT, delta: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Targets (B, 3) in physical units -> normalised target units of `model`."""
    if not model.config.residual_target:
        return delta
    a = action.long()
    return (delta - model.target_mean[a]) / model.target_std[a]


def l2_loss(out: VOOutput, delta: torch.Tensor, z: torch.Tensor,
            axis: tuple[float, float, float] = (1.0, 1.0, 1.0), units: str = "normalized"
            ) -> torch.Tensor:
    """Mean over the batch of the per-axis weighted squared error, summed over the 3 axes."""
    w = torch.tensor(axis, dtype=out.mean.dtype, device=out.mean.device)
    if units == "physical":
        err = out.mean - delta
        err = torch.cat([err[:, :2], se2_torch.wrap_angle(err[:, 2:])], 1)
    elif units == "normalized":
        err = out.residual - z
    else:
        raise ValueError(f"l2 units must be 'normalized' or 'physical', got {units!r}")
    return (w * err ** 2).sum(1).mean()


def gaussian_nll(residual: torch.Tensor, chol: torch.Tensor, target: torch.Tensor,
                 beta: float = 0.0) -> torch.Tensor:
    """Mean negative log-likelihood of `target` (B, 3) under N(residual, chol chol^T).

    beta > 0 weights each sample by det(cov)^(beta / 3) (detached): the beta-NLL of Seitzer et
    al., which keeps the mean from being neglected where the predicted variance is large.
    """
    r = (target - residual).unsqueeze(-1)
    y = torch.linalg.solve_triangular(chol, r, upper=False).squeeze(-1)
    logdet_half = torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    nll = 0.5 * (y ** 2).sum(-1) + logdet_half + 1.5 * math.log(2.0 * math.pi)
    if beta > 0.0:
        nll = nll * torch.exp(2.0 * beta / 3.0 * logdet_half).detach()
    return nll.mean()


def invariance_loss(pred: torch.Tensor, pred_swapped: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """(L_rot, L_pos) for predictions of pairs (B, 3) and of their time-swapped pairs (B, 3):
    L_rot = mean((yaw1 + yaw2)^2), L_pos = mean(|t2 + R(yaw2) t1|^2). Both are zero exactly when
    pred_swapped is the SE(2) inverse of pred."""
    yaw_sum = se2_torch.wrap_angle(pred[:, 2] + pred_swapped[:, 2])
    l_rot = (yaw_sum ** 2).mean()
    t_res = pred_swapped[:, :2] + (se2_torch.rot2(pred_swapped[:, 2]) @ pred[:, :2, None])[..., 0]
    l_pos = (t_res ** 2).sum(-1).mean()
    return l_rot, l_pos

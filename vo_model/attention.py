"""Where the action token looks: attention weights of the VOT's action token over the image
patches, per layer (the paper's Figure 5).

The head of the VOT reads only the action token, so the action token's attention row in each
block says which patches the prediction draws on. The weights are recomputed from the model's own
layers (the encoder does not keep them), averaged over heads.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import torch

from .config import IMAGE_MODALITIES
from .model import VOT

__all__ = ["action_attention"]


@torch.no_grad()
def action_attention(model: VOT, batch: Mapping[str, torch.Tensor],
                     modalities: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """Attention of the action token, averaged over heads, for every layer.

    Returns {modality: (layers, B, rows, cols)} for each image modality in use (its patch grid,
    `model.config.token_grid`), plus "action" and any vector modality as (layers, B) (the weight
    on those tokens). In each layer and sample the weights over all tokens sum to 1.
    """
    model.eval()
    mods = model.resolve_modalities(batch, modalities)
    x = model.tokens(batch, mods)
    rows, cols = model.config.token_grid
    layers = []
    for layer in model.encoder.layers:
        # norm_first blocks: attention reads the normalised input, the residual adds to x.
        h = layer.norm1(x) if layer.norm_first else x
        _, w = layer.self_attn(h, h, h, need_weights=True, average_attn_weights=True)
        layers.append(w[:, 0].float().cpu().numpy())  # (B, N): the action token's row
        x = layer(x)
    att = np.stack(layers)  # (L, B, N)
    out: dict[str, np.ndarray] = {"action": att[:, :, 0]}
    i = 1
    for m in mods:
        if m in IMAGE_MODALITIES:
            n = rows * cols
            out[m] = att[:, :, i:i + n].reshape(att.shape[0], att.shape[1], rows, cols)
            i += n
        else:
            out[m] = att[:, :, i]
            i += 1
    if i != att.shape[2]:
        raise RuntimeError(f"token count mismatch: {i} mapped of {att.shape[2]}")
    return out

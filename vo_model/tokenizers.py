"""Tokenizers: image pairs -> patch tokens, vectors (IMU, wheel) -> one token, and the fixed 2-D
sine-cosine positional embedding."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["sincos_pos_embed_2d", "ImagePairTokenizer", "VectorTokenizer"]


def sincos_pos_embed_2d(dim: int, rows: int, cols: int) -> torch.Tensor:
    """Fixed 2-D sine-cosine embedding (rows * cols, dim), row-major (MAE / MultiMAE layout:
    the first half of the channels encodes the column, the second half the row)."""
    if dim % 4:
        raise ValueError(f"sincos_pos_embed_2d: dim {dim} must be divisible by 4")
    quarter = dim // 4
    omega = 1.0 / 10000.0 ** (torch.arange(quarter, dtype=torch.float64) / quarter)
    r, c = torch.meshgrid(torch.arange(rows, dtype=torch.float64),
                          torch.arange(cols, dtype=torch.float64), indexing="ij")

    def emb(p: torch.Tensor) -> torch.Tensor:
        a = p.reshape(-1, 1) * omega[None]
        return torch.cat([torch.sin(a), torch.cos(a)], 1)

    return torch.cat([emb(c), emb(r)], 1).to(torch.float32)


class ImagePairTokenizer(nn.Module):
    """Stacked image pair (B, C_in, H, W) -> tokens (B, N, dim).

    ``kind="linear"``: non-overlapping `patch` x `patch` linear projection (the ViT patch embedding).
    ``kind="conv"``: `layers` stride-2 3x3 convolutions with GELU; widths grow to `dim`, so the token
    stride is 2**layers and each token sees a receptive field larger than its cell.
    """

    def __init__(self, in_channels: int, dim: int, kind: str, patch: int, layers: int) -> None:
        super().__init__()
        self.kind = kind
        if kind == "linear":
            self.proj = nn.Conv2d(in_channels, dim, kernel_size=patch, stride=patch)
        elif kind == "conv":
            widths = [max(dim // 2 ** (layers - 1 - i), 16) for i in range(layers)]
            widths[-1] = dim
            mods: list[nn.Module] = []
            c = in_channels
            for i, wd in enumerate(widths):
                mods.append(nn.Conv2d(c, wd, kernel_size=3, stride=2, padding=1))
                if i < layers - 1:
                    mods.append(nn.GELU())
                c = wd
            self.proj = nn.Sequential(*mods)
        else:
            raise ValueError(f"unknown tokenizer kind {kind!r}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class VectorTokenizer(nn.Module):
    """A small MLP from a measurement vector (B, k) to one token (B, 1, dim)."""

    def __init__(self, in_dim: int, dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, dim), nn.GELU(), nn.Linear(dim, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)[:, None, :]

"""Running mean / variance normalisation of model inputs, stored as buffers (saved with checkpoints).

Statistics are merged batch by batch with Chan's parallel algorithm, so they are exact over all
samples seen, independent of batch size. ``update`` is explicit (the trainer calls it); ``forward``
only reads the statistics and never changes them.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["RunningNorm"]


class RunningNorm(nn.Module):
    """Per-channel standardisation ``(x - mean) / sqrt(var + eps)`` over a channel axis.

    `channels` is the size of the channel axis; `dim` is its position in the input (negative
    counts from the end, e.g. -1 for (..., C) vectors, -3 for (B, C, H, W) images).
    """

    def __init__(self, channels: int, dim: int = -1, eps: float = 1e-6) -> None:
        super().__init__()
        self.channels = channels
        self.dim = dim
        self.eps = eps
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(channels, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(channels, dtype=torch.float64))

    def _channel_last(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[self.dim] != self.channels:
            raise ValueError(f"RunningNorm: expected {self.channels} channels on axis {self.dim}, "
                             f"got shape {tuple(x.shape)}")
        return x.movedim(self.dim, -1).reshape(-1, self.channels)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the statistics of `x` (any float dtype) into the running ones."""
        v = self._channel_last(x.detach()).to(torch.float64)
        n = float(v.shape[0])
        if n == 0:
            return
        bm = v.mean(0)
        bm2 = ((v - bm) ** 2).sum(0)
        tot = self.count + n
        delta = bm - self.mean
        self.mean += delta * (n / tot)
        self.m2 += bm2 + delta ** 2 * (self.count * n / tot)
        self.count.fill_(tot)

    @property
    def var(self) -> torch.Tensor:
        if float(self.count) < 2:
            return torch.ones_like(self.mean)
        return self.m2 / (self.count - 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = [1] * x.dim()
        shape[self.dim] = self.channels
        mean = self.mean.to(x.dtype).reshape(shape)
        std = torch.sqrt(self.var + self.eps).to(x.dtype).reshape(shape)
        return (x - mean) / std

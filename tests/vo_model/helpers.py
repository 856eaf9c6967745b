"""Small configs and fabricated batches for the vo_model tests."""

from __future__ import annotations

import torch

from vo_model import VOConfig

W, H = 32, 16


def micro_config(**kw) -> VOConfig:
    base = dict(name="micro", frame_width=W, frame_height=H, dim=32, depth=1, heads=2,
                stem_layers=2, modalities=("rgb", "depth", "imu", "wheel"))
    base.update(kw)
    return VOConfig(**base)


def fake_batch(b: int = 6, seed: int = 0, w: int = W, h: int = H) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "rgb_t": torch.randint(0, 256, (b, h, w, 3), dtype=torch.uint8, generator=g),
        "rgb_t1": torch.randint(0, 256, (b, h, w, 3), dtype=torch.uint8, generator=g),
        "depth_t": torch.rand(b, h, w, generator=g) * 4 + 0.2,
        "depth_t1": torch.rand(b, h, w, generator=g) * 4 + 0.2,
        "action": torch.arange(b) % 3 + 1,
        "imu": torch.randn(b, 5, generator=g),
        "wheel": torch.randn(b, 2, generator=g),
        "delta": torch.randn(b, 3, generator=g) * 0.05,
    }

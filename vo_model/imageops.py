"""Conversion and resizing of raw frames into the model's input units.

RGB: (..., H, W, 3) uint8 in 0..255, or float in [0, 1]. Depth: (..., H, W) uint16 millimetres, or
float metres (0 = invalid). Outputs are float32 tensors: RGB (..., 3, H, W) in [0, 1] and depth
(..., 1, H, W) in metres.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["FrameMemo", "rgb_to_tensor", "depth_to_tensor", "resize_rgb", "resize_depth"]


def _as_tensor(x) -> torch.Tensor:
    if isinstance(x, np.ndarray):
        if x.dtype == np.uint16:  # torch has limited uint16 support; millimetres fit in int32
            x = x.astype(np.int32)
        return torch.from_numpy(np.ascontiguousarray(x))
    if isinstance(x, torch.Tensor):
        return x
    raise TypeError(f"expected a numpy array or torch tensor, got {type(x).__name__}")


def rgb_to_tensor(rgb, name: str = "rgb") -> torch.Tensor:
    """(..., H, W, 3) uint8 or float [0, 1] -> float32 (..., 3, H, W) in [0, 1]."""
    t = _as_tensor(rgb)
    if t.dim() < 3 or t.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., H, W, 3), got {tuple(t.shape)}")
    if t.dtype == torch.uint8:
        t = t.to(torch.float32) / 255.0
    elif t.is_floating_point():
        t = t.to(torch.float32)
    else:
        raise TypeError(f"{name}: expected uint8 or float, got {t.dtype}")
    return t.movedim(-1, -3)


def depth_to_tensor(depth, name: str = "depth") -> torch.Tensor:
    """(..., H, W) uint16 millimetres or float metres -> float32 (..., 1, H, W) metres."""
    t = _as_tensor(depth)
    if t.dim() < 2:
        raise ValueError(f"{name}: expected shape (..., H, W), got {tuple(t.shape)}")
    if t.dtype in (torch.uint16, torch.int32, torch.int64, torch.int16):
        t = t.to(torch.float32) / 1000.0
    elif t.is_floating_point():
        t = t.to(torch.float32)
    else:
        raise TypeError(f"{name}: expected uint16 millimetres or float metres, got {t.dtype}")
    return t.unsqueeze(-3)


def _resize(x: torch.Tensor, height: int, width: int, mode: str) -> torch.Tensor:
    if tuple(x.shape[-2:]) == (height, width):
        return x
    lead = x.shape[:-3]
    y = x.reshape(-1, *x.shape[-3:])
    y = F.interpolate(y, size=(height, width), mode=mode)
    return y.reshape(*lead, *y.shape[-3:])


def resize_rgb(x: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Area-average resize of (..., C, H, W) images (anti-aliased when shrinking)."""
    return _resize(x, height, width, "area")


def resize_depth(x: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Nearest-neighbour resize of (..., 1, H, W) depth: averaging would blend foreground with
    background and invalid zeros into depths that exist nowhere."""
    return _resize(x, height, width, "nearest")


class FrameMemo:
    """The results of a per-frame conversion for the last `size` frames it saw.

    In a stream of steps, frame t+1 of one step is frame t of the next, so a front end that
    converts both frames of every pair (resizing, colour conversion) does half its work twice.
    ``memo.get(key, frame, convert)`` returns ``convert(frame)``, computed once per frame: an
    entry is reused only for an array with the same `key`, shape, dtype and bytes as the one it
    was computed from (a copy is kept, so a frame changed in place is converted afresh). Results
    are shared: callers must not modify them.
    """

    def __init__(self, size: int = 2) -> None:
        if int(size) < 1:
            raise ValueError(f"size: expected >= 1, got {size!r}")
        self.size = int(size)
        self.hits = 0
        self.misses = 0
        self._entries: list[tuple[object, np.ndarray, object]] = []

    def get(self, key: object, frame: np.ndarray, convert):
        for k, seen, result in self._entries:
            if k != key or seen.shape != frame.shape or seen.dtype != frame.dtype:
                continue
            # A sparse sample first: a different frame almost always differs there already.
            if np.array_equal(seen.reshape(-1)[::97], frame.reshape(-1)[::97]) and np.array_equal(seen, frame):
                self.hits += 1
                return result
        self.misses += 1
        result = convert(frame)
        self._entries.append((key, np.array(frame, copy=True), result))
        if len(self._entries) > self.size:
            self._entries.pop(0)
        return result

    def clear(self) -> None:
        self._entries.clear()

"""Conversion and resizing of raw frames into the model's input units.

RGB: (..., H, W, 3) uint8 in 0..255, or float in [0, 1]. Depth: (..., H, W) uint16 millimetres, or
float metres (0 = invalid). Outputs are float32 tensors: RGB (..., 3, H, W) in [0, 1] and depth
(..., 1, H, W) in metres.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

__all__ = [
    "rgb_to_tensor", "depth_to_tensor", "resize_rgb", "resize_depth", "model_input", "crop_to_aspect",
]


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


def crop_to_aspect(frames, width: int, height: int, axis: int = 0):
    """The centre rows of `frames` (rows along `axis`, columns along `axis + 1`: 0 for one
    (H, W, ...) frame, 1 for a batch (N, H, W, ...)) such that columns / rows = `width` / `height`,
    the model's frame size in pixels. A frame already at least that wide (columns / rows >= `width` /
    `height`: nothing to crop) is returned as it is.

    Cropping, not squashing, is what keeps a resize to (height, width) at the focal length of the
    training frames: those were rendered at (height, width) with the same horizontal field of view.
    With an odd number of surplus rows the extra one is cut from the bottom. Works on numpy arrays
    and torch tensors alike (a view, no copy)."""
    if width <= 0 or height <= 0:
        raise ValueError(f"width, height: expected positive sizes, got {width} x {height}")
    h, w = frames.shape[axis], frames.shape[axis + 1]
    rows = int(round(w * height / width))
    if rows >= h:
        return frames
    top = (h - rows) // 2
    index = (slice(None),) * axis + (slice(top, top + rows),)
    return frames[index]


def model_input(modality: str, frame, size: tuple[int, int] | None, name: str | None = None) -> torch.Tensor:
    """One raw frame as the VOT takes it, without the batch dimension: RGB ((H, W, 3) uint8, or
    float in [0, 1]) -> (h, w, 3) float32 in [0, 1], area-resized; depth ((H, W) uint16
    millimetres or float metres) -> (h, w) float32 metres, nearest-resized. `size` is (h, w), or
    None to keep the frame's own size; `name` (default `modality`) names the argument in errors."""
    name = modality if name is None else name
    if modality == "rgb":
        t = rgb_to_tensor(frame, name)
        return (t if size is None else resize_rgb(t, *size)).movedim(-3, -1)
    if modality == "depth":
        t = depth_to_tensor(frame, name)
        return (t if size is None else resize_depth(t, *size))[0]
    raise ValueError(f"modality: expected 'rgb' or 'depth', got {modality!r}")

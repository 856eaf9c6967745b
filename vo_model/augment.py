"""Label-exact augmentations on batch dicts (see ``vo_model.model`` for the keys and units).

- Time swap (Zhao et al. 2021): the pair (t1, t) with the opposite turn has the SE(2) inverse label.
  Only for turns: the reverse of FORWARD is not an action.
- Horizontal mirror: flipping the images left-right about the column of the optical axis mirrors
  the world about the x-z plane: y -> -y, yaw -> -yaw, LEFT <-> RIGHT; a covariance transforms as
  M C M, M = diag(1, -1, -1). The axis is where the renderer puts it (`MirrorAxis`): pybullet's
  TinyRenderer casts pixel column j through image coordinate j, not j + 0.5, so its optical axis
  is at column W/2 (row H/2 - 1), half a pixel off the array's centre (W - 1)/2. A plain array
  flip moves the mirrored image's optical axis a whole pixel away from the real images'; a
  model trained on both then reads the difference as motion (turns' dx biased by +-0.4 cm at
  80x40, opposite for LEFT and RIGHT).
All functions return new tensors and leave their inputs unchanged.

A mirror is exact for the geometry but not for the robot: it mirrors the actuation noise too. Where
that noise is asymmetric (this robot's FORWARD step drifts right, mean dy -1.8 cm, and yaws left,
+0.8 deg), a model trained on mirrored FORWARD steps learns the symmetric average, and its estimate
is biased wherever the images leave the drift open (MirrorMode.TURNS keeps FORWARD unmirrored).
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum

import torch

from . import se2_torch

__all__ = ["swap_pairs", "mirror", "mirror_increment", "mirror_mask", "MirrorMode", "MirrorAxis",
           "OPPOSITE_ACTION", "turn_mask"]

# STOP and FORWARD map to themselves, LEFT <-> RIGHT.
OPPOSITE_ACTION = torch.tensor([0, 1, 3, 2])
_MIRROR = torch.tensor([1.0, -1.0, -1.0])


def swap_pairs(batch: Mapping[str, torch.Tensor], index: torch.Tensor) -> dict[str, torch.Tensor]:
    """Time-swapped copies of the samples `index`: frames t <-> t1, action LEFT <-> RIGHT,
    delta -> inverse(delta). IMU: the integrated gyro changes sign; accelerometer statistics are
    unchanged (acceleration is even under time reversal). Wheel: distance and dyaw change sign."""
    out: dict[str, torch.Tensor] = {}
    for key, v in batch.items():
        if v is None:
            continue
        v = v[index]
        if key.endswith("_t1"):
            out[key[:-3] + "_t"] = v
        elif key.endswith("_t"):
            out[key + "1"] = v
        elif key == "action":
            out[key] = OPPOSITE_ACTION.to(v.device)[v.long()].to(v.dtype)
        elif key == "delta":
            out[key] = se2_torch.inverse(v)
        elif key == "imu":
            out[key] = torch.cat([-v[:, :1], v[:, 1:]], 1)
        elif key == "wheel":
            out[key] = -v
        else:
            out[key] = v
    return out


class MirrorAxis(str, Enum):
    """The image column a horizontal mirror reflects about."""

    PRINCIPAL_POINT = "principal_point"  # column W/2, this simulator's optical axis: exact
    IMAGE_CENTRE = "image_centre"  # column (W - 1)/2, a plain array flip (the sittings before it)


def _flip_columns(v: torch.Tensor, axis: MirrorAxis) -> torch.Tensor:
    """Images (B, H, W, ...) reflected left-right about `axis`: column j reads column 2c - j."""
    flipped = v.flip(2)
    if axis is MirrorAxis.IMAGE_CENTRE:
        return flipped
    # c = W/2: column j reads W - j, i.e. the flipped array moved right by one column; column 0
    # would read column W, outside the image, and repeats its neighbour instead.
    return torch.cat([flipped[:, :, :1], flipped[:, :, :-1]], 2)


def mirror(batch: Mapping[str, torch.Tensor], mask: torch.Tensor,
           axis: MirrorAxis | str = MirrorAxis.PRINCIPAL_POINT) -> dict[str, torch.Tensor]:
    """Mirror the samples where `mask` (B,) bool is true, the images about the column `axis`
    (see the module docstring); the others are copied unchanged."""
    axis = MirrorAxis(axis)
    out: dict[str, torch.Tensor] = {}
    for key, v in batch.items():
        if v is None:
            out[key] = v
            continue
        m = mask.to(v.device)
        if key.startswith("rgb_"):  # (B, H, W, 3)
            out[key] = torch.where(m[:, None, None, None], _flip_columns(v, axis), v)
        elif key.startswith("depth_"):  # (B, H, W)
            out[key] = torch.where(m[:, None, None], _flip_columns(v, axis), v)
        elif key == "action":
            out[key] = torch.where(m, OPPOSITE_ACTION.to(v.device)[v.long()].to(v.dtype), v)
        elif key == "delta":
            out[key] = torch.where(m[:, None], v * _MIRROR.to(v), v)
        elif key == "imu":  # gyro integral and mean lateral acceleration change sign
            sign = torch.tensor([-1.0, 1.0, -1.0, 1.0, 1.0]).to(v)
            out[key] = torch.where(m[:, None], v * sign, v)
        elif key == "wheel":
            out[key] = torch.where(m[:, None], v * torch.tensor([1.0, -1.0]).to(v), v)
        else:
            out[key] = v
    return out


class MirrorMode(str, Enum):
    """Which samples the training's horizontal mirror may flip."""

    ALL = "all"  # every action
    TURNS = "turns"  # LEFT and RIGHT only: FORWARD keeps the robot's own, asymmetric noise
    NONE = "none"


def turn_mask(action: torch.Tensor) -> torch.Tensor:
    """(B,) bool: the samples whose action is a turn, the actions a left-right mirror or a time
    swap changes (LEFT <-> RIGHT; STOP and FORWARD stay themselves)."""
    a = action.long()
    return OPPOSITE_ACTION.to(a.device)[a] != a


def mirror_mask(draw: torch.Tensor, action: torch.Tensor, mode: MirrorMode) -> torch.Tensor:
    """The samples to mirror: `draw` (B,) bool, the random half, restricted to what `mode` allows
    for each sample's `action` (B,) (STOP=0, FORWARD=1, LEFT=2, RIGHT=3)."""
    mode = MirrorMode(mode)
    if mode is MirrorMode.NONE:
        return torch.zeros_like(draw)
    if mode is MirrorMode.TURNS:
        return draw & turn_mask(action.to(draw.device))
    return draw


def mirror_increment(mean: torch.Tensor, cov: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror increments (..., 3) and covariances (..., 3, 3): y, yaw -> -y, -yaw."""
    m = _MIRROR.to(mean)
    return mean * m, cov * m[:, None] * m[None, :]

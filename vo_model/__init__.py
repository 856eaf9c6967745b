"""vo_model: the Visual Odometry Transformer (VOT) of Memmel et al. (CVPR 2023) with a learned
full covariance, its losses, data reader, checkpoints and the train / evaluate CLIs.

An increment is (dx, dy, dyaw): the body pose at t1 in the body frame at t0 (REP-103; metres,
radians), with a 3x3 covariance in that order.

Names are imported on first use, so `vo_model.schema` and `vo_model.files` (the collection format
and the file helpers the simulator's writers share) load without torch.
"""

from __future__ import annotations

import importlib
from typing import Any

# public name -> the submodule that defines it
_EXPORTS = {
    "se2_torch": None,
    "yaw_align": "align",
    "action_attention": "attention",
    "MirrorAxis": "augment", "MirrorMode": "augment", "mirror": "augment", "mirror_increment": "augment",
    "swap_pairs": "augment",
    "load_checkpoint": "checkpoint", "load_training_state": "checkpoint", "save_checkpoint": "checkpoint",
    "shipped_checkpoint": "checkpoint",
    "ACTIONS": "config", "CONFIG_NAMES": "config", "VOConfig": "config", "named_config": "config",
    "VODataset": "data", "imu_features": "data", "write_synthetic_collection": "data",
    "LossWeights": "losses", "gaussian_nll": "losses", "invariance_loss": "losses", "l2_loss": "losses",
    "normalize_target": "losses",
    "VOT": "model", "VOOutput": "model",
    "RunningNorm": "normalization",
    "load_pretrained": "pretrained",
    "PairCollection": "schema",
    "atomic_write": "files", "file_sha256": "files",
    "RGBDRefiner": "refine", "RefineParams": "refine", "RefineResult": "refine", "RGBDFrame": "refine",
    "PinholeIntrinsics": "refine", "PrincipalPoint": "refine", "start_guess": "refine",
    "CompassParams": "manhattan", "CompassReading": "manhattan", "ManhattanCompass": "manhattan",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'vo_model' has no attribute {name!r}")
    module = _EXPORTS[name]
    if module is None:
        return importlib.import_module(f".{name}", __name__)
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

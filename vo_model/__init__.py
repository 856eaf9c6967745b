"""vo_model: the Visual Odometry Transformer (VOT) of Memmel et al. (CVPR 2023) with a learned
full covariance, its losses, data reader, checkpoints and the train / evaluate CLIs.

An increment is (dx, dy, dyaw): the body pose at t1 in the body frame at t0 (REP-103; metres,
radians), with a 3x3 covariance in that order.
"""

from . import se2_torch
from .align import yaw_align
from .attention import action_attention
from .augment import mirror, mirror_increment, swap_pairs
from .checkpoint import load_checkpoint, load_training_state, save_checkpoint, shipped_checkpoint
from .config import ACTIONS, CONFIG_NAMES, VOConfig, named_config
from .data import VODataset, imu_features, write_synthetic_collection
from .losses import LossWeights, gaussian_nll, invariance_loss, l2_loss, normalize_target
from .model import VOT, VOOutput
from .normalization import RunningNorm
from .pretrained import load_pretrained

__all__ = [
    "ACTIONS", "CONFIG_NAMES", "action_attention", "LossWeights", "RunningNorm", "VODataset", "VOConfig", "VOOutput",
    "VOT", "gaussian_nll", "imu_features", "invariance_loss", "l2_loss", "load_checkpoint",
    "load_pretrained", "load_training_state", "mirror", "mirror_increment", "named_config",
    "normalize_target", "save_checkpoint", "se2_torch", "shipped_checkpoint", "swap_pairs", "write_synthetic_collection",
    "yaw_align",
]

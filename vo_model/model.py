"""The Visual Odometry Transformer (VOT) with a learned full covariance.

Input per sample (a batch dict; the leading axis B is the batch):
- ``rgb_t``, ``rgb_t1``: (B, H, W, 3) uint8 0..255 or float in [0, 1];
- ``depth_t``, ``depth_t1``: (B, H, W) uint16 millimetres or float metres (0 = invalid);
- ``action``: (B,) int, STOP=0, FORWARD=1, LEFT=2, RIGHT=3;
- ``imu``: (B, 5) float: integrated gyro over the step (rad), accelerometer mean x, y and std x, y
  over the step (m/s^2), body frame;
- ``wheel``: (B, 2) float: wheel distance (m) and heading change (rad) over the step.
H, W are the config's frame size. Output: the increment (dx, dy, dyaw) = pose of the body at t1 in
the body frame at t0 (REP-103: x forward, y left, yaw CCW; metres, radians) and its 3x3 covariance.

Each modality present adds its tokens; an absent modality adds none, so a model trained with all
modalities runs with any subset (and, as a last resort, on the action token alone).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from .align import motion_align, yaw_align
from .config import (ALL_MODALITIES, IMAGE_MODALITIES, IMU_DIM, NOMINAL_MOTION, NOMINAL_YAW,
                     NUM_ACTIONS, WHEEL_DIM, VOConfig)
from .imageops import depth_to_tensor, model_input, rgb_to_tensor
from .normalization import RunningNorm
from .tokenizers import ImagePairTokenizer, VectorTokenizer, sincos_pos_embed_2d

__all__ = ["VOT", "VOOutput", "TYPE_INDEX"]

# Fixed token-type indices (independent of the config, so weights map across configs).
TYPE_INDEX = {"action": 0, "rgb": 1, "depth": 2, "imu": 3, "wheel": 4}
_CHANNELS = {"rgb": 3, "depth": 1}


class VOOutput(NamedTuple):
    """Model output. Physical units: metres and radians, body frame at t0."""

    mean: torch.Tensor  # (B, 3) dx, dy, dyaw
    cov: torch.Tensor  # (B, 3, 3) covariance of the increment
    chol: torch.Tensor  # (B, 3, 3) lower Cholesky factor of cov
    residual: torch.Tensor  # (B, 3) raw head output in normalised target units
    chol_norm: torch.Tensor  # (B, 3, 3) Cholesky factor in normalised target units


class VOT(nn.Module):
    """Visual Odometry Transformer. See the module docstring for inputs and outputs."""

    def __init__(self, config: VOConfig) -> None:
        super().__init__()
        self.config = config
        d = config.dim
        rows, cols = config.token_grid
        mult = 2 if config.layout == "channels" else 1
        self.tokenizers = nn.ModuleDict()
        self.norms = nn.ModuleDict()
        for m in config.modalities:
            if m in IMAGE_MODALITIES:
                self.tokenizers[m] = ImagePairTokenizer(_CHANNELS[m] * mult, d, config.tokenizer,
                                                        config.patch_size, config.stem_layers)
                self.norms[m] = RunningNorm(_CHANNELS[m], dim=-3)
            else:
                k = IMU_DIM if m == "imu" else WHEEL_DIM
                self.tokenizers[m] = VectorTokenizer(k, d)
                self.norms[m] = RunningNorm(k, dim=-1)
        self.register_buffer("pos_embed", sincos_pos_embed_2d(d, rows, cols), persistent=False)
        self.type_embed = nn.Embedding(len(TYPE_INDEX), d)
        nn.init.normal_(self.type_embed.weight, std=0.02)
        if config.action_input:
            self.action_embed = nn.Embedding(NUM_ACTIONS, d)
            nn.init.normal_(self.action_embed.weight, std=0.02)
        layer = nn.TransformerEncoderLayer(
            d, config.heads, dim_feedforward=int(round(d * config.mlp_ratio)),
            dropout=config.dropout, activation="gelu", batch_first=True, norm_first=True,
            layer_norm_eps=1e-6)
        self.encoder = nn.TransformerEncoder(layer, config.depth, norm=nn.LayerNorm(d, eps=1e-6),
                                             enable_nested_tensor=False)
        self.head = nn.Sequential(nn.Linear(d, d // 2), nn.GELU(), nn.Linear(d // 2, 9))
        # Zero output layer: training starts from the per-action prior mean and std.
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)
        # Per-action target statistics (m, m, rad); identity until set from training data.
        self.register_buffer("target_mean", torch.zeros(NUM_ACTIONS, 3))
        self.register_buffer("target_std", torch.ones(NUM_ACTIONS, 3))

    # ----------------------------------------------------------------------------- inputs
    def set_target_stats(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Set per-action target mean and std, (4, 3) each (m, m, rad)."""
        mean = torch.as_tensor(mean, dtype=torch.float32)
        std = torch.as_tensor(std, dtype=torch.float32)
        if mean.shape != (NUM_ACTIONS, 3) or std.shape != (NUM_ACTIONS, 3):
            raise ValueError(f"target stats must be ({NUM_ACTIONS}, 3), got {tuple(mean.shape)} "
                             f"and {tuple(std.shape)}")
        if not torch.all(std > 0) or not torch.isfinite(mean).all():
            raise ValueError("target std must be positive and mean finite")
        with torch.no_grad():
            self.target_mean.copy_(mean)
            self.target_std.copy_(std)

    def resolve_modalities(self, batch: Mapping[str, torch.Tensor],
                           modalities: Iterable[str] | None, allow_action_only: bool = False
                           ) -> tuple[str, ...]:
        """The modalities to use, in canonical order; validated against config and batch."""
        if modalities is None:
            mods = [m for m in self.config.modalities if _has(batch, m)]
        else:
            mods = list(dict.fromkeys(modalities))
            unknown = [m for m in mods if m not in ALL_MODALITIES]
            if unknown:
                raise ValueError(f"unknown modalities {unknown}; known: {ALL_MODALITIES}")
            missing = [m for m in mods if m not in self.config.modalities]
            if missing:
                raise ValueError(f"the model has no tokenizer for {missing}; it was built for "
                                 f"{self.config.modalities}")
            absent = [m for m in mods if not _has(batch, m)]
            if absent:
                raise ValueError(f"modalities {absent} requested but their inputs are not in the "
                                 f"batch (keys: {sorted(batch)})")
        if not mods and not allow_action_only:
            raise ValueError("empty modality set: give at least one of "
                             f"{self.config.modalities}, or allow_action_only=True for the "
                             "action-token-only prediction")
        return tuple(m for m in ALL_MODALITIES if m in mods)

    def _frames(self, batch: Mapping[str, torch.Tensor], m: str, bsz: int
                ) -> tuple[torch.Tensor, torch.Tensor]:
        conv = rgb_to_tensor if m == "rgb" else depth_to_tensor
        out = []
        for key in (f"{m}_t", f"{m}_t1"):
            x = batch[key]
            if not isinstance(x, torch.Tensor):
                raise TypeError(f"{key}: expected a torch tensor, got {type(x).__name__}")
            want = (bsz, self.config.frame_height, self.config.frame_width)
            if m == "rgb":
                if x.dim() != 4 or x.shape[-1] != 3:
                    raise ValueError(f"{key}: expected (B, H, W, 3) RGB, got {tuple(x.shape)}")
            elif x.dim() != 3:
                raise ValueError(f"{key}: expected (B, H, W) depth, got {tuple(x.shape)}")
            if tuple(x.shape[:3]) != want:
                raise ValueError(f"{key}: expected batch {bsz} of {want[2]}x{want[1]} (WxH) "
                                 f"frames, got shape {tuple(x.shape)}")
            out.append(conv(x.to(self.target_mean.device), key))
        return out[0], out[1]

    def _vector(self, batch: Mapping[str, torch.Tensor], m: str, bsz: int) -> torch.Tensor:
        x = batch[m]
        k = IMU_DIM if m == "imu" else WHEEL_DIM
        if not isinstance(x, torch.Tensor) or not x.is_floating_point():
            raise TypeError(f"{m}: expected a float tensor, got "
                            f"{getattr(x, 'dtype', type(x).__name__)}")
        if tuple(x.shape) != (bsz, k):
            raise ValueError(f"{m}: expected shape ({bsz}, {k}), got {tuple(x.shape)}")
        return x.to(self.target_mean.device, torch.float32)

    @torch.no_grad()
    def update_normalization(self, batch: Mapping[str, torch.Tensor]) -> None:
        """Merge the statistics of the raw inputs in `batch` into the running normalisers."""
        action = self._action(batch)
        bsz = action.shape[0]
        for m in self.config.modalities:
            if not _has(batch, m):
                continue
            if m in IMAGE_MODALITIES:
                a, b = self._frames(batch, m, bsz)
                self.norms[m].update(torch.cat([a, b], 0))
            else:
                self.norms[m].update(self._vector(batch, m, bsz))

    def _action(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        if "action" not in batch:
            raise ValueError("batch has no 'action'")
        a = torch.as_tensor(batch["action"])
        if a.dim() != 1 or a.is_floating_point() or a.dtype == torch.bool:
            raise ValueError(f"action: expected a (B,) integer tensor, got {a.dtype} "
                             f"{tuple(a.shape)}")
        if a.numel() and (int(a.min()) < 0 or int(a.max()) >= NUM_ACTIONS):
            raise ValueError(f"action: values must be in 0..{NUM_ACTIONS - 1}")
        return a.to(self.target_mean.device, torch.long)

    # ----------------------------------------------------------------------------- forward
    def tokens(self, batch: Mapping[str, torch.Tensor], modalities: tuple[str, ...],
               warp_motion: torch.Tensor | None = None) -> torch.Tensor:
        """Token sequence (B, N, dim): the action token first, then one block per modality.
        `warp_motion`: see ``forward``."""
        action = self._action(batch)
        bsz = action.shape[0]
        cfg = self.config
        # The first token is the read-out token: the action's embedding, or without action input
        # the same learned token for every sample.
        readout = self.type_embed.weight[TYPE_INDEX["action"]].expand(bsz, -1)
        if cfg.action_input:
            readout = readout + self.action_embed(action)
        seq = [readout[:, None]]
        frames = {m: self._frames(batch, m, bsz) for m in modalities if m in IMAGE_MODALITIES}
        for m in modalities:
            type_emb = self.type_embed.weight[TYPE_INDEX[m]]
            if m in IMAGE_MODALITIES:
                a, b = frames[m]
                if cfg.prealign:
                    b = self._prealign(m, b, action, frames.get("depth"), warp_motion)
                a, b = self.norms[m](a), self.norms[m](b)
                x = torch.cat([a, b], dim=-2 if cfg.layout == "height" else -3)
                tok = self.tokenizers[m](x) + self.pos_embed + type_emb
            else:
                tok = self.tokenizers[m](self.norms[m](self._vector(batch, m, bsz))) + type_emb
            seq.append(tok)
        return torch.cat(seq, 1)

    def _prealign(self, m: str, frame_t1: torch.Tensor, action: torch.Tensor,
                  depth: tuple[torch.Tensor, torch.Tensor] | None,
                  warp_motion: torch.Tensor | None = None) -> torch.Tensor:
        """Frame t+1 of modality `m` (B, C, H, W) warped into the view of frame t by the action's
        nominal motion (or `warp_motion`): through the depth of frame t when the config asks for
        it and depth is among the inputs, else by the yaw alone."""
        cfg = self.config
        is_depth = m == "depth"
        if warp_motion is None:
            motion = torch.tensor(NOMINAL_MOTION, device=action.device)[action]
        else:
            motion = warp_motion.to(action.device, torch.float32)
        if cfg.prealign_depth and depth is not None:
            return motion_align(frame_t1, motion, depth[0][:, 0], cfg.focal_px,
                                is_depth=is_depth and cfg.prealign_depth_values)
        if warp_motion is not None:
            return yaw_align(frame_t1, motion[:, 2], cfg.focal_px,
                             rescale_depth=is_depth and cfg.prealign_depth_values)
        theta = torch.tensor(NOMINAL_YAW, device=action.device)[action]
        turn = theta != 0
        if not bool(turn.any()):
            return frame_t1
        idx = turn.nonzero().squeeze(1)
        warped = yaw_align(frame_t1[idx], theta[idx], cfg.focal_px,
                           rescale_depth=is_depth and cfg.prealign_depth_values)
        return frame_t1.index_copy(0, idx, warped)

    def forward(self, batch: Mapping[str, torch.Tensor], modalities: Iterable[str] | None = None,
                allow_action_only: bool = False, warp_motion: torch.Tensor | None = None
                ) -> VOOutput:
        """Predict the increment and its covariance. `modalities`: which inputs to use (default:
        every modality of the config present in the batch). `warp_motion` (B, 3) (dx m, dy m,
        dyaw rad): pre-warp frame t+1 by this motion instead of the action's nominal one (with
        config prealign); the output then reads as if the warp had been the nominal one (see
        ``vo_model.iterative``). Inputs are not modified."""
        mods = self.resolve_modalities(batch, modalities, allow_action_only)
        action = self._action(batch)
        if warp_motion is not None and tuple(warp_motion.shape) != (action.shape[0], 3):
            raise ValueError(f"warp_motion: expected ({action.shape[0]}, 3), got "
                             f"{tuple(warp_motion.shape)}")
        h = self.encoder(self.tokens(batch, mods, warp_motion))
        out = self.head(h[:, 0]).float()
        # The covariance algebra runs in float32 even under mixed precision.
        with torch.autocast(device_type=out.device.type, enabled=False):
            return self.decode(out, action)

    def decode(self, out: torch.Tensor, action: torch.Tensor) -> VOOutput:
        """Head output (B, 9) -> mean and covariance in physical units."""
        cfg = self.config
        if cfg.residual_target:
            mu, s = self.target_mean[action], self.target_std[action]
        else:
            mu, s = torch.zeros_like(out[:, :3]), torch.ones_like(out[:, :3])
        residual = out[:, :3]
        mean = mu + s * residual
        # Covariance = D C D: marginal stds D (clamped to [std_min, std_max] in physical units;
        # raw 0 gives the per-action std) and a correlation matrix C = Lc Lc^T whose Cholesky
        # factor has unit rows. Bounded off-diagonals keep |correlation| below ~0.97.
        log_std = torch.clamp(torch.log(s) + out[:, 3:6], math.log(cfg.std_min),
                              math.log(cfg.std_max))
        std_norm = torch.exp(log_std) / s
        off = 3.0 * torch.tanh(out[:, 6:9] / 3.0)
        one = torch.ones_like(off[:, 0])
        zero = torch.zeros_like(off[:, 0])
        lc = torch.stack([torch.stack([one, zero, zero], -1),
                          torch.stack([off[:, 0], one, zero], -1),
                          torch.stack([off[:, 1], off[:, 2], one], -1)], -2)
        lc = lc / torch.linalg.vector_norm(lc, dim=-1, keepdim=True)
        chol_norm = std_norm[:, :, None] * lc
        chol = s[:, :, None] * chol_norm
        cov = chol @ chol.transpose(1, 2)
        return VOOutput(mean, cov, chol, residual, chol_norm)

    # ----------------------------------------------------------------------------- convenience
    @torch.no_grad()
    def predict(self, action: int, rgb_t=None, rgb_t1=None, depth_t=None, depth_t1=None,
                imu=None, wheel=None, resize: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """One increment from raw numpy frames of any size (resized to the config's frame size
        when `resize`). Returns (mean (3,), cov (3, 3)) as float64 numpy arrays; the modalities
        used are those given (pairs must be complete); none given -> the action-token prediction."""
        batch: dict[str, torch.Tensor] = {"action": torch.tensor([int(action)])}
        for m, pair in (("rgb", (rgb_t, rgb_t1)), ("depth", (depth_t, depth_t1))):
            if (pair[0] is None) != (pair[1] is None):
                raise ValueError(f"{m}: give both frames t and t1, or neither")
            if pair[0] is None or m not in self.config.modalities:
                continue
            for key, x in zip((f"{m}_t", f"{m}_t1"), pair):
                size = (self.config.frame_height, self.config.frame_width) if resize else None
                batch[key] = model_input(m, x, size, key)[None]
        for m, v in (("imu", imu), ("wheel", wheel)):
            if v is not None and m in self.config.modalities:
                batch[m] = torch.as_tensor(np.asarray(v, dtype=np.float32))[None]
        # Switching modes walks every submodule; an eval-mode model (the usual case) skips it.
        was_training = self.training
        if was_training:
            self.eval()
        try:
            out = self(batch, allow_action_only=True)
        finally:
            if was_training:
                self.train()
        return out.mean[0].double().cpu().numpy(), out.cov[0].double().cpu().numpy()

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def _has(batch: Mapping[str, torch.Tensor], m: str) -> bool:
    if m in IMAGE_MODALITIES:
        return batch.get(f"{m}_t") is not None and batch.get(f"{m}_t1") is not None
    return batch.get(m) is not None

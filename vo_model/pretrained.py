"""Initialise a VOT from ViT (timm naming) or MultiMAE weights in a LOCAL file.

Supported files: ``.safetensors``, or a torch state dict read with ``torch.load(weights_only=True)``
(optionally wrapped in {"model": ...} or {"state_dict": ...}). Nothing is downloaded.

Mapping (source -> VOT):
- ``blocks.{i}.`` (timm) or ``encoder.{i}.`` (MultiMAE): ``norm1``, ``attn.qkv`` (rows q, k, v, the
  layout of ``nn.MultiheadAttention.in_proj_*``), ``attn.proj``, ``norm2``, ``mlp.fc1``, ``mlp.fc2``
  -> ``encoder.layers.{i}.{norm1, self_attn.in_proj_*, self_attn.out_proj, norm2, linear1, linear2}``;
- ``norm`` -> ``encoder.norm``;
- patch embedding (linear tokenizer with the same patch size only): ``input_adapters.{rgb,depth}
  .proj`` (MultiMAE) or ``patch_embed.proj`` (timm, RGB). A 1-channel depth projection is made
  from an RGB one by summing over its colour channels (a grey image gives the same response); with
  the channel layout the frame-t and frame-t+1 halves each get half of the kernel.
Positional embeddings and class tokens are not used (the VOT's are fixed sine-cosine); the action
token, vector tokenizers and head stay at their initialisation.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import torch

from .model import VOT

__all__ = ["load_pretrained", "read_state_dict"]

_BLOCK_MAP = {
    "norm1.weight": "norm1.weight", "norm1.bias": "norm1.bias",
    "attn.qkv.weight": "self_attn.in_proj_weight", "attn.qkv.bias": "self_attn.in_proj_bias",
    "attn.proj.weight": "self_attn.out_proj.weight", "attn.proj.bias": "self_attn.out_proj.bias",
    "norm2.weight": "norm2.weight", "norm2.bias": "norm2.bias",
    "mlp.fc1.weight": "linear1.weight", "mlp.fc1.bias": "linear1.bias",
    "mlp.fc2.weight": "linear2.weight", "mlp.fc2.bias": "linear2.bias",
}
_BLOCK_RE = re.compile(r"^(?:blocks|encoder)\.(\d+)\.(.+)$")


def read_state_dict(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Tensors of a local weight file (safetensors, or torch with weights_only=True)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"pretrained weights: no such file {p}")
    if p.suffix == ".safetensors":
        from safetensors.torch import load_file
        sd: Any = load_file(str(p))
    else:
        try:
            sd = torch.load(p, map_location="cpu", weights_only=True)
        except Exception as e:  # unpickling refused or corrupt file
            raise ValueError(f"pretrained weights {p}: not a weights-only torch file: {e}") from None
    for key in ("model", "state_dict"):
        if isinstance(sd, dict) and key in sd and isinstance(sd[key], dict):
            sd = sd[key]
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise ValueError(f"pretrained weights {p}: expected a flat dict of tensors")
    return {k[len("module."):] if k.startswith("module.") else k: v for k, v in sd.items()}


def _patch_kernel(src: torch.Tensor, channels: int, layout: str) -> torch.Tensor:
    """Adapt a (d, C_src, p, p) patch kernel to the VOT's input channels."""
    per_frame = channels // 2 if layout == "channels" else channels
    if src.shape[1] == per_frame:
        k = src
    elif per_frame == 1:
        k = src.sum(1, keepdim=True)
    else:
        raise ValueError(f"cannot adapt a {src.shape[1]}-channel patch kernel to {per_frame}")
    if layout == "channels":
        k = torch.cat([k, k], 1) * 0.5
    return k


def load_pretrained(model: VOT, path: str | os.PathLike, strict: bool = False) -> dict[str, list[str]]:
    """Copy matching weights from `path` into `model` (in place). Returns {"loaded": VOT keys,
    "skipped": source keys not used, with the reason}. With `strict`, a missing block raises."""
    sd = read_state_dict(path)
    own = model.state_dict()
    cfg = model.config
    new: dict[str, torch.Tensor] = {}
    skipped: list[str] = []
    for k, v in sd.items():
        m = _BLOCK_RE.match(k)
        if m:
            i, rest = int(m.group(1)), m.group(2)
            if rest not in _BLOCK_MAP:
                skipped.append(f"{k} (not mapped)")
            elif i >= cfg.depth:
                skipped.append(f"{k} (model has {cfg.depth} blocks)")
            else:
                new[f"encoder.layers.{i}.{_BLOCK_MAP[rest]}"] = v
        elif k in ("norm.weight", "norm.bias"):
            new[f"encoder.{k}"] = v
        elif k.startswith("input_adapters.") or k.startswith("patch_embed.proj."):
            parts = k.split(".")
            mod = parts[1] if parts[0] == "input_adapters" else "rgb"
            leaf = parts[-1]
            if parts[0] == "patch_embed" and mod not in cfg.modalities and "depth" in cfg.modalities:
                mod = "depth"
            if parts[-2] != "proj" or mod not in cfg.modalities:
                skipped.append(f"{k} (no matching tokenizer)")
                continue
            if cfg.tokenizer != "linear":
                skipped.append(f"{k} (the model has a conv stem)")
                continue
            targets = [mod] if parts[0] == "input_adapters" else [
                m2 for m2 in ("rgb", "depth") if m2 in cfg.modalities]
            for t in targets:
                tk = f"tokenizers.{t}.proj.{leaf}"
                if f"input_adapters.{t}.proj.{leaf}" in sd and parts[0] == "patch_embed":
                    continue  # a modality-specific adapter wins over the generic patch embed
                if leaf == "weight":
                    if v.shape[-1] != cfg.patch_size or v.dim() != 4:
                        skipped.append(f"{k} (patch {tuple(v.shape[-2:])} vs {cfg.patch_size})")
                        continue
                    new[tk] = _patch_kernel(v, own[tk].shape[1], cfg.layout)
                else:
                    new[tk] = v
        else:
            skipped.append(f"{k} (not used)")
    bad = [f"{k}: {tuple(v.shape)} vs {tuple(own[k].shape)}" for k, v in new.items()
           if k not in own or own[k].shape != v.shape]
    if bad:
        raise ValueError(f"pretrained weights {path} do not fit the model (dim {cfg.dim}): "
                         f"{bad[:4]}")
    if strict:
        blocks = {k for k in own if k.startswith("encoder.layers.")}
        miss = sorted(blocks - set(new))
        if miss:
            raise ValueError(f"pretrained weights {path}: no weights for {miss[:4]}")
    with torch.no_grad():
        for k, v in new.items():
            own[k].copy_(v.to(own[k].dtype))
    return {"loaded": sorted(new), "skipped": skipped}

"""Evaluate a VOT checkpoint: ``python -m vo_model.evaluate --checkpoint PATH --data DIR``.

Per modality subset and per action (FORWARD, LEFT, RIGHT): mean absolute error of dx, dy (cm)
and dyaw (deg) and the mean signed error (the bias, which integrating the increments turns into
drift) of the model, the mean absolute error of the action prior (the per-action mean motion of
the training data, stored in the checkpoint, with the per-action std as its covariance), and the
calibration of the predicted covariance: mean Gaussian NLL (physical units), per-axis fraction of
errors within 1 and 2 sigma (ideal 0.683 / 0.954), the fraction of (dx, dy) errors inside the 1-
and 2-sigma ellipse (ideal 0.393 / 0.865) and the average NEES (ideal 3).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from enum import Enum

import numpy as np
import torch

from .augment import MirrorAxis, MirrorMode, mirror, mirror_increment, mirror_mask
from .checkpoint import load_checkpoint
from .config import ACTION_NAMES, IMAGE_MODALITIES
from .data import VODataset
from .iterative import iterate
from .model import VOT

__all__ = ["evaluate", "calibration_metrics", "markdown_table", "shift_columns", "predict_all",
           "TestTimeMirror", "main"]

# Name of the empty modality subset: the action token alone (the paper's "blind + act").
NO_IMAGES = "none"
IDEAL = {"frac1": 0.6827, "frac2": 0.9545, "ell1": 1 - math.exp(-0.5), "ell2": 1 - math.exp(-2.0),
         "nees": 3.0}


def calibration_metrics(err: np.ndarray, cov: np.ndarray) -> dict[str, Any]:
    """Calibration of errors (N, 3) = prediction - truth under covariances (N, 3, 3)."""
    std = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    z = np.abs(err) / std
    nees = np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])
    c2 = cov[:, :2, :2]
    m2 = np.einsum("ni,ni->n", err[:, :2], np.linalg.solve(c2, err[:, :2, None])[..., 0])
    _, logdet = np.linalg.slogdet(cov)
    nll = 0.5 * (nees + logdet + 3 * math.log(2 * math.pi))
    return {"nll": float(nll.mean()), "frac1": (z <= 1).mean(0).tolist(),
            "frac2": (z <= 2).mean(0).tolist(), "ell1": float((m2 <= 1).mean()),
            "ell2": float((m2 <= 4).mean()), "nees": float(nees.mean())}


def _in_cm_deg(v: np.ndarray) -> list[float]:
    return [100 * float(v[0]), 100 * float(v[1]), math.degrees(float(v[2]))]


def _mae(err: np.ndarray) -> list[float]:
    return _in_cm_deg(np.abs(err).mean(0))


def _bias(err: np.ndarray) -> list[float]:
    """Mean signed error (prediction - truth) of dx, dy (cm) and dyaw (deg)."""
    return _in_cm_deg(err.mean(0))


class TestTimeMirror(str, Enum):
    """Which pairs the evaluation also predicts mirrored, averaging the two estimates."""

    NONE = "none"
    MIRROR = "mirror"  # every action
    MIRROR_TURNS = "mirror_turns"  # LEFT and RIGHT only: FORWARD's noise is not mirror-symmetric


def _predict(model: VOT, batch: dict[str, torch.Tensor], modalities: Sequence[str],
             iterations: int) -> tuple[torch.Tensor, torch.Tensor]:
    if iterations > 1 and modalities:
        return iterate(model, batch, modalities, iterations)
    out = model(batch, modalities, allow_action_only=not modalities)
    return out.mean, out.cov


def _predict_mirror_averaged(model: VOT, batch: dict[str, torch.Tensor], modalities: Sequence[str],
                             iterations: int, mode: MirrorMode) -> tuple[torch.Tensor, torch.Tensor]:
    """The mean of the plain estimate and the un-mirrored estimate of the mirrored pair, where
    `mode` allows a mirror; the covariance is the mean of the two, which takes the estimates as
    fully correlated (conservative: their errors are only partly shared)."""
    mean, cov = _predict(model, batch, modalities, iterations)
    mask = mirror_mask(torch.ones_like(batch["action"], dtype=torch.bool), batch["action"], mode)
    if not mask.any():
        return mean, cov
    m_mean, m_cov = _predict(model, mirror(batch, mask, MirrorAxis.PRINCIPAL_POINT), modalities,
                             iterations)
    u_mean, u_cov = mirror_increment(m_mean, m_cov)
    u_mean = torch.where(mask[:, None], u_mean, mean)
    u_cov = torch.where(mask[:, None, None], u_cov, cov)
    return 0.5 * (mean + u_mean), 0.5 * (cov + u_cov)


@torch.no_grad()
def predict_all(model: VOT, data: VODataset, modalities: Sequence[str], batch_size: int = 256,
                device: str = "cpu", iterations: int = 1,
                tta: TestTimeMirror | str = TestTimeMirror.NONE) -> tuple[np.ndarray, np.ndarray]:
    """Means (N, 3) and covariances (N, 3, 3) of `model` on `data` with `modalities`;
    `iterations` > 1: the iterated pre-warp of vo_model.iterative (image modalities only);
    `tta`: which pairs are also predicted mirrored (see the module docstring)."""
    tta = TestTimeMirror(tta)
    model.eval().to(device)
    means, covs = [], []
    for s in range(0, len(data), batch_size):
        b = data.batch(np.arange(s, min(len(data), s + batch_size)), device)
        if tta is TestTimeMirror.NONE:
            mean, cov = _predict(model, b, modalities, iterations)
        else:
            mode = MirrorMode.ALL if tta is TestTimeMirror.MIRROR else MirrorMode.TURNS
            mean, cov = _predict_mirror_averaged(model, b, modalities, iterations, mode)
        means.append(mean.double().cpu().numpy())
        covs.append(cov.double().cpu().numpy())
    return np.concatenate(means), np.concatenate(covs)


def evaluate(model: VOT, data: VODataset, subsets: Sequence[Sequence[str]] | None = None,
             batch_size: int = 256, device: str = "cpu", iterations: int = 1,
             tta: TestTimeMirror | str = TestTimeMirror.NONE) -> dict[str, Any]:
    """Metrics per modality subset ("rgb", "depth", "rgb+depth", ...) and action, plus the prior."""
    if subsets is None:
        img = [m for m in model.config.modalities if m in IMAGE_MODALITIES]
        subsets = [(m,) for m in img] + ([tuple(img)] if len(img) > 1 else [])
    delta = data.arrays["delta"].astype(np.float64)
    action = data.arrays["action"]
    mu = model.target_mean.double().cpu().numpy()[action]
    sd = model.target_std.double().cpu().numpy()[action]
    prior_cov = np.einsum("ni,ij->nij", sd ** 2, np.eye(3))
    tta = TestTimeMirror(tta)
    res: dict[str, Any] = {"samples": len(data), "ideal": IDEAL, "iterations": iterations,
                           "tta": tta.value, "subsets": {}}
    prior_err = mu - delta
    for sub in subsets:
        mean, cov = predict_all(model, data, tuple(sub), batch_size, device, iterations, tta)
        err = mean - delta
        err[:, 2] = (err[:, 2] + math.pi) % (2 * math.pi) - math.pi
        per: dict[str, Any] = {}
        for a in (1, 2, 3):
            sel = action == a
            if not sel.any():
                continue
            per[ACTION_NAMES[a]] = {
                "n": int(sel.sum()), "mae": _mae(err[sel]), "bias": _bias(err[sel]),
                "prior_mae": _mae(prior_err[sel]),
                **calibration_metrics(err[sel], cov[sel]),
                "prior_nll": calibration_metrics(prior_err[sel], prior_cov[sel])["nll"]}
        res["subsets"]["+".join(sub) or NO_IMAGES] = {"per_action": per,
                                                      "all": calibration_metrics(err, cov)}
    return res


def markdown_table(res: dict[str, Any]) -> str:
    """The results of `evaluate` as a Markdown table."""
    lines = ["| modalities | action | n | MAE dx / dy cm, dyaw deg | bias | prior MAE | "
             "NLL (prior) | 1-sigma x/y/yaw | 2-sigma x/y/yaw | ellipse 1/2-sigma | NEES |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for sub, r in res["subsets"].items():
        for act, m in r["per_action"].items():
            f1 = "/".join(f"{v:.2f}" for v in m["frac1"])
            f2 = "/".join(f"{v:.2f}" for v in m["frac2"])
            # Results written before the bias was measured have no "bias".
            bias = " / ".join(f"{v:+.2f}" for v in m["bias"]) if "bias" in m else "-"
            lines.append(
                f"| {sub} | {act} | {m['n']} | {' / '.join(f'{v:.2f}' for v in m['mae'])} | "
                f"{bias} | {' / '.join(f'{v:.2f}' for v in m['prior_mae'])} | {m['nll']:.2f} "
                f"({m['prior_nll']:.2f}) | {f1} | {f2} | {m['ell1']:.2f} / {m['ell2']:.2f} | "
                f"{m['nees']:.2f} |")
    i = res["ideal"]
    lines.append(f"\nIdeal: 1-sigma {i['frac1']:.2f}, 2-sigma {i['frac2']:.2f}, ellipse "
                 f"{i['ell1']:.2f} / {i['ell2']:.2f}, NEES {i['nees']:.0f}. "
                 f"{res['samples']} samples.")
    return "\n".join(lines)


def shift_columns(images: np.ndarray, columns: float) -> np.ndarray:
    """Images (N, H, W, ...) with their content moved left by `columns` (fractional: linear
    interpolation; columns beyond the edge repeat it): column j reads column j + `columns`. A
    diagnostic: it moves the optical axis of every frame to another column (see
    vo_model.augment.MirrorAxis). uint8 images stay uint8 (rounded)."""
    width = images.shape[2]
    src = np.clip(np.arange(width, dtype=np.float64) + columns, 0, width - 1)
    j0 = np.floor(src).astype(int)
    j1 = np.minimum(j0 + 1, width - 1)
    w = (src - j0).reshape((1, 1, width) + (1,) * (images.ndim - 3))
    x = images.astype(np.float64)
    out = x[:, :, j0] * (1 - w) + x[:, :, j1] * w
    if images.dtype == np.uint8:
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return out.astype(images.dtype)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vo_model.evaluate", description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", required=True, help="checkpoint path (with or without suffix)")
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--modalities", nargs="+", default=None, metavar="SUBSET",
                    help="one or more subsets: rgb,depth (both together) | rgb | depth | ... | none "
                         "(the action token alone); default: each image modality alone and all "
                         "together")
    ap.add_argument("--json", default=None, help="write the metrics to this JSON file")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--iterations", type=int, default=1,
                    help="passes of the iterated pre-warp (vo_model.iterative); 1: plain forward")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    ap.add_argument("--tta", choices=[t.value for t in TestTimeMirror], default="none",
                    help="also predict each pair mirrored about the optical axis and average the "
                         "two estimates: mirror (every action), mirror_turns (LEFT and RIGHT "
                         "only), none (default)")
    ap.add_argument("--shift-columns", type=float, default=0.0, metavar="S",
                    help="diagnostic: move every frame's content left by S columns (fractional: "
                         "interpolated) before the model sees it, i.e. its optical axis from column W/2 "
                         "to W/2 - S; 0.5 puts it at the array's centre (vo_model.augment.MirrorAxis)")
    args = ap.parse_args(argv)
    if not math.isfinite(args.shift_columns) or abs(args.shift_columns) > 4:
        ap.error("--shift-columns must be within [-4, 4]")
    if args.iterations < 1:
        ap.error("--iterations must be >= 1")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    model, _ = load_checkpoint(args.checkpoint, map_location=args.device)
    data = VODataset.load(args.data, model.config.frame_width, model.config.frame_height,
                          limit=args.limit)
    if args.shift_columns:
        for key in [k for k in data.arrays if k.startswith(("rgb_", "depth_"))]:
            data.arrays[key] = shift_columns(data.arrays[key], args.shift_columns)
    subsets = None if args.modalities is None else [
        () if sub == NO_IMAGES else tuple(sub.split(",")) for sub in args.modalities]
    try:
        res = evaluate(model, data, subsets, args.batch_size, args.device, args.iterations,
                       args.tta)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res["shift_columns"] = args.shift_columns
    print(markdown_table(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

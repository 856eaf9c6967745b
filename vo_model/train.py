"""Train the VOT: ``python -m vo_model.train --data DIR --out DIR [--config tiny] ...``.

AdamW with linear warm-up then cosine decay (per optimisation step), grad-norm clip 1.0, bf16
autocast on CUDA, per-batch modality subsets drawn from a multinomial (modality invariance),
horizontal mirrors and time-swapped turn pairs with the inverse-consistency loss (geometric
invariance). Randomness is a function of (seed, epoch) for the sample order and (seed, step) for
the per-step draws, so a resumed run continues exactly where it stopped. ``OUT/last.*`` is the
resumable checkpoint (written atomically at every epoch end and at a stop), ``OUT/best.*`` the
model with the lowest validation loss, ``OUT/log.csv`` the losses per epoch.

``torchrun --nproc-per-node N -m vo_model.train ...`` trains with DistributedDataParallel (gloo on
the CPU, nccl on GPUs): each rank takes its part of every global batch of ``--batch-size``
samples, rank 0 logs and saves (see vo_model.distributed).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .augment import MirrorAxis, MirrorMode, mirror, mirror_mask, swap_pairs, turn_mask
from .checkpoint import checkpoint_paths, load_checkpoint, load_training_state, save_checkpoint
from .config import CONFIG_NAMES, IMAGE_MODALITIES, VECTOR_MODALITIES, VOConfig, named_config
from .data import VODataset, pooled_target_stats
from .distributed import (DistContext, context_from_env, decision_of_rank0, init_from_env, mean_over_ranks,
                          rank_part, shutdown)
from .losses import LossWeights, gaussian_nll, invariance_loss, l2_loss, normalize_target
from .model import VOT
from .stream import ShardDataset

__all__ = ["TrainConfig", "RunOptions", "compute_loss", "draw_modalities", "train", "main", "lr_at"]

# Anything with len(), target_stats() and batch(index, device) as VODataset has them.
TrainData = VODataset | ShardDataset

PAPER_MODALITY_PROBS = {"rgb": 0.2, "depth": 0.3, "rgb+depth": 0.5}


@dataclass
class TrainConfig:
    """Optimisation settings (JSON-serialisable)."""

    epochs: int = 10
    batch_size: int = 64
    lr: float = 2e-4
    weight_decay: float = 0.05
    warmup_frac: float = 0.05  # fraction of all steps spent in the linear warm-up
    clip: float = 1.0
    seed: int = 0
    modality_probs: dict[str, float] = field(default_factory=lambda: dict(PAPER_MODALITY_PROBS))
    vector_prob: float = 0.5  # each vector modality (imu, wheel) of the model is present w.p. this
    invariance: bool = True  # time-swapped turn pairs + inverse-consistency loss
    # Horizontal mirror of half of the samples: of turns only ("turns"), of every action ("all",
    # the shipped checkpoints' recipe) or none. A mirror also mirrors the actuation noise, so "all"
    # trains FORWARD on a noise distribution symmetric in dy and dyaw, which the robot's is not.
    mirror: MirrorMode | bool = MirrorMode.TURNS
    # The column the mirror reflects about (vo_model.augment.MirrorAxis): the renderer's optical
    # axis; configs written before the choice existed flipped the array about its centre.
    mirror_axis: MirrorAxis | str = MirrorAxis.PRINCIPAL_POINT
    norm_batches: int = 50  # batches that set the input normalisation before training
    time_budget_min: float | None = None
    checkpoint_every_min: float = 5.0  # mid-epoch resumable checkpoints, so a kill loses little
    device: str = "cpu"
    val_batch_size: int = 256
    loss: dict[str, Any] = field(default_factory=lambda: asdict(LossWeights()))

    def __post_init__(self) -> None:
        # Configs written before the modes were a bool: True mirrored every action.
        if isinstance(self.mirror, bool):
            self.mirror = MirrorMode.ALL if self.mirror else MirrorMode.NONE
        for name, kind in (("mirror", MirrorMode), ("mirror_axis", MirrorAxis)):
            try:
                setattr(self, name, kind(getattr(self, name)))
            except ValueError:
                raise ValueError(f"{name}: expected one of {[m.value for m in kind]}, got "
                                 f"{getattr(self, name)!r}") from None

    def weights(self) -> LossWeights:
        d = dict(self.loss)
        d["axis"] = tuple(d["axis"])
        return LossWeights(**d)


def lr_at(step: int, total: int, base: float, warmup_frac: float) -> float:
    """Linear warm-up over the first `warmup_frac` of `total` steps, then cosine to 0."""
    warm = max(1, int(round(warmup_frac * total)))
    if step < warm:
        return base * (step + 1) / warm
    p = min(1.0, (step - warm) / max(1, total - warm))
    return base * 0.5 * (1.0 + math.cos(math.pi * p))


def draw_modalities(rng: np.random.Generator, config: VOConfig, probs: Mapping[str, float],
                    vector_prob: float) -> tuple[str, ...]:
    """One modality subset for a batch: an image subset from `probs` (keys like "rgb",
    "depth", "rgb+depth"; subsets with a modality the model lacks are dropped), plus each vector
    modality of the model independently with probability `vector_prob`."""
    options = [(tuple(k.split("+")), p) for k, p in probs.items()
               if p > 0 and all(m in config.modalities for m in k.split("+"))]
    mods: list[str] = []
    if options:
        p = np.array([o[1] for o in options], float)
        mods += list(options[int(rng.choice(len(options), p=p / p.sum()))][0])
    mods += [m for m in VECTOR_MODALITIES if m in config.modalities and rng.random() < vector_prob]
    if not mods:  # never an empty set: fall back to every image modality of the model
        mods = [m for m in config.modalities if m in IMAGE_MODALITIES] or list(config.modalities)
    return tuple(mods)


def _cat(a: Mapping[str, torch.Tensor], b: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: torch.cat([a[k], b[k]], 0) for k in a if k in b}


def compute_loss(model: VOT, batch: Mapping[str, torch.Tensor], modalities: Sequence[str],
                 weights: LossWeights, invariance: bool = True,
                 net: torch.nn.Module | None = None) -> dict[str, torch.Tensor]:
    """Loss terms on `batch` (needs "delta"): l2, nll, inv (inverse consistency of time-swapped
    turn pairs, in units of the turn target std) and their weighted sum "loss". `net` is the
    module to run forward, when it is not `model` itself (its DistributedDataParallel wrapper)."""
    action = batch["action"].long()
    n = action.shape[0]
    turn_idx = torch.nonzero(turn_mask(action)).squeeze(1)
    full: Mapping[str, torch.Tensor] = batch
    if invariance and turn_idx.numel():
        full = _cat(batch, swap_pairs(batch, turn_idx))
    out = (net or model)(full, modalities)
    with torch.autocast(device_type=out.mean.device.type, enabled=False):
        return _loss_terms(model, out, full, n, turn_idx, weights, invariance)


def _loss_terms(model: VOT, out, full: Mapping[str, torch.Tensor], n: int,
                turn_idx: torch.Tensor, weights: LossWeights, invariance: bool
                ) -> dict[str, torch.Tensor]:
    delta, act = full["delta"].float(), full["action"].long()
    z = normalize_target(model, delta, act)
    l2 = l2_loss(out, delta, z, weights.axis, weights.l2_units)
    nll = gaussian_nll(out.residual, out.chol_norm, z, weights.beta)
    inv = torch.zeros((), device=l2.device)
    if invariance and turn_idx.numel():
        l_rot, l_pos = invariance_loss(out.mean[turn_idx], out.mean[n:])
        s = model.target_std[2:4]
        inv = l_rot / (s[:, 2] ** 2).mean() + l_pos / (s[:, :2] ** 2).mean()
    loss = weights.l2 * l2 + weights.nll * nll + weights.invariance * inv
    return {"loss": loss, "l2": l2.detach(), "nll": nll.detach(), "inv": inv.detach()}


@torch.no_grad()
def validate(model: VOT, data: VODataset, tcfg: TrainConfig) -> dict[str, float]:
    """Validation losses and mean absolute errors with every image modality of the model."""
    model.eval()
    mods = tuple(m for m in model.config.modalities if m in IMAGE_MODALITIES) or None
    w = tcfg.weights()
    sums = {"l2": 0.0, "nll": 0.0, "ae_dx": 0.0, "ae_dy": 0.0, "ae_dyaw": 0.0}
    n = len(data)
    for s in range(0, n, tcfg.val_batch_size):
        b = data.batch(np.arange(s, min(n, s + tcfg.val_batch_size)), tcfg.device)
        with _autocast(tcfg.device):
            out = model(b, mods)
        z = normalize_target(model, b["delta"], b["action"])
        k = b["action"].shape[0]
        sums["l2"] += float(l2_loss(out, b["delta"], z, w.axis, w.l2_units)) * k
        sums["nll"] += float(gaussian_nll(out.residual, out.chol_norm, z, 0.0)) * k
        ae = (out.mean - b["delta"]).abs().sum(0)
        sums["ae_dx"] += float(ae[0])
        sums["ae_dy"] += float(ae[1])
        sums["ae_dyaw"] += float(ae[2])
    model.train()
    res = {"val_l2": sums["l2"] / n, "val_nll": sums["nll"] / n,
           "val_mae_dx_cm": 100 * sums["ae_dx"] / n, "val_mae_dy_cm": 100 * sums["ae_dy"] / n,
           "val_mae_dyaw_deg": math.degrees(sums["ae_dyaw"] / n)}
    res["val_loss"] = w.l2 * res["val_l2"] + w.nll * res["val_nll"]
    return res


def _autocast(device: str):
    if str(device).startswith("cuda"):
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return torch.autocast("cpu", enabled=False)


LOG_FIELDS = ["epoch", "step", "lr", "train_loss", "train_l2", "train_nll", "train_inv", "val_loss",
              "val_l2", "val_nll", "val_mae_dx_cm", "val_mae_dy_cm", "val_mae_dyaw_deg",
              "elapsed_s", "stopped"]


@dataclass
class RunOptions:
    """Where and how a training run is driven (what it optimises is TrainConfig)."""

    out: Path  # run directory: last.*, best.*, log.csv
    resume: bool = False  # continue from out/last (optimizer, counters, RNG positions)
    progress: bool = True  # progress bar and per-epoch lines on stderr (rank 0 only)
    metadata: dict[str, Any] = field(default_factory=dict)  # extra sidecar entries of checkpoints
    dist_ctx: DistContext = field(default_factory=DistContext)  # process group, if any
    # A new run normally sets the per-action target statistics and the input normalisation from
    # the training data; a model initialised from a checkpoint keeps its own.
    keep_stats: bool = False


@dataclass
class _Run:
    """The live objects and counters of one training run, shared by its steps."""

    model: VOT
    net: torch.nn.Module  # what runs forward: the model or its DistributedDataParallel wrapper
    opt: torch.optim.Optimizer
    tcfg: TrainConfig
    opts: RunOptions
    device: torch.device
    n: int  # training samples
    bsz: int  # global batch size
    steps_per_epoch: int
    total_steps: int
    weights: LossWeights
    budget_s: float | None
    meta: dict[str, Any]
    start_time: float  # time.monotonic() at the start of this process's run
    state: dict[str, Any]  # epoch, step_in_epoch, global_step, best_val, elapsed_s (resumable)
    last_save: float = 0.0

    @property
    def ctx(self) -> DistContext:
        return self.opts.dist_ctx

    def save(self, path: Path, with_state: bool, extra: dict[str, Any] | None = None) -> None:
        """Checkpoint on rank 0: weights (+ optimizer and counters when `with_state`)."""
        if not self.ctx.is_main:
            return
        ts = dict(self.state, elapsed_s=self.state["elapsed_s"] + time.monotonic() - self.start_time)
        save_checkpoint(path, self.model, metadata={**self.meta, **(extra or {}), "train_state": ts},
                        optimizer=self.opt if with_state else None,
                        train_state=ts if with_state else None)


def _setup(model: VOT, train_data: TrainData, tcfg: TrainConfig, opts: RunOptions) -> _Run:
    """Seed, optimizer, counters; the resumed state, or the target statistics and the input
    normalisation from the training data for a new run; the DDP wrapper under a process group."""
    ctx = opts.dist_ctx
    opts.out.mkdir(parents=True, exist_ok=True)
    start_time = time.monotonic()
    device = torch.device(tcfg.device)
    torch.manual_seed(tcfg.seed)
    model.to(device)
    n = len(train_data)
    bsz = min(tcfg.batch_size, n)
    if bsz % ctx.world_size:
        raise ValueError(f"batch size {bsz} does not split evenly over {ctx.world_size} processes")
    steps_per_epoch = max(1, n // bsz)
    opt = torch.optim.AdamW(model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    state: dict[str, Any] = {"epoch": 0, "step_in_epoch": 0, "global_step": 0, "best_val": None,
                             "elapsed_s": 0.0}
    last = opts.out / "last"
    if opts.resume:
        if not checkpoint_paths(last)[0].is_file():
            raise ValueError(f"--resume: no checkpoint {checkpoint_paths(last)[0]}")
        state.update(load_training_state(last, model, opt))
        model.to(device)
    elif not opts.keep_stats:
        if model.config.action_input:
            mean, std = train_data.target_stats()
        else:
            mean, std = pooled_target_stats(train_data.arrays["delta"])
        model.set_target_stats(torch.from_numpy(mean), torch.from_numpy(std))
        order = np.random.default_rng([tcfg.seed, 7]).permutation(n)
        for i in range(min(tcfg.norm_batches, steps_per_epoch)):
            model.update_normalization(train_data.batch(order[i * bsz:(i + 1) * bsz], device))
    net: torch.nn.Module = model
    if ctx.enabled:
        from torch.nn.parallel import DistributedDataParallel

        # find_unused_parameters: a step with one modality leaves the other's tokenizer unused
        # (torch warns once that the first step had none; later steps do).
        net = DistributedDataParallel(model, device_ids=[device] if device.type == "cuda" else None,
                                      find_unused_parameters=True)
    meta = {"train_config": asdict(tcfg), **opts.metadata}
    if ctx.enabled:
        meta["distributed"] = {"world_size": ctx.world_size, "backend": ctx.backend}
    budget_s = None if tcfg.time_budget_min is None else 60.0 * tcfg.time_budget_min
    return _Run(model=model, net=net, opt=opt, tcfg=tcfg, opts=opts, device=device, n=n, bsz=bsz,
                steps_per_epoch=steps_per_epoch, total_steps=steps_per_epoch * tcfg.epochs,
                weights=tcfg.weights(), budget_s=budget_s, meta=meta, start_time=start_time,
                state=state, last_save=time.monotonic())


def _train_epoch(run: _Run, train_data: TrainData) -> tuple[dict[str, float], int, bool]:
    """The remaining steps of the current epoch. Returns the summed loss terms, the number of
    steps taken and whether the time budget stopped it (then the epoch is unfinished)."""
    tcfg, ctx, state, device = run.tcfg, run.ctx, run.state, run.device
    epoch, bsz = state["epoch"], run.bsz
    perm = np.random.default_rng([tcfg.seed, epoch]).permutation(run.n)
    sums = {"loss": 0.0, "l2": 0.0, "nll": 0.0, "inv": 0.0}
    count = 0
    stopped = False
    bar = None
    if run.opts.progress and ctx.is_main:
        from tqdm import tqdm
        bar = tqdm(total=run.steps_per_epoch, initial=state["step_in_epoch"],
                   desc=f"epoch {epoch + 1}/{tcfg.epochs}", unit="batch", leave=False,
                   file=sys.stderr)
    for s in range(state["step_in_epoch"], run.steps_per_epoch):
        gstep = epoch * run.steps_per_epoch + s
        rng = np.random.default_rng([tcfg.seed, 1, gstep])
        mods = draw_modalities(rng, run.model.config, tcfg.modality_probs, tcfg.vector_prob)
        batch = train_data.batch(rank_part(perm[s * bsz:(s + 1) * bsz], ctx), device)
        if tcfg.mirror is not MirrorMode.NONE:
            # drawn for the whole global batch, so every rank's part is what one process would draw
            flip = torch.from_numpy(rank_part(rng.random(bsz) < 0.5, ctx)).to(device)
            batch = mirror(batch, mirror_mask(flip, batch["action"], tcfg.mirror), tcfg.mirror_axis)
        lr = lr_at(gstep, run.total_steps, tcfg.lr, tcfg.warmup_frac)
        for g in run.opt.param_groups:
            g["lr"] = lr
        with _autocast(tcfg.device):
            terms = compute_loss(run.model, batch, mods, run.weights, tcfg.invariance, net=run.net)
        run.opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        torch.nn.utils.clip_grad_norm_(run.model.parameters(), tcfg.clip)  # of the rank-averaged gradient
        run.opt.step()
        for k in sums:
            sums[k] += float(terms[k].detach())
        count += 1
        state.update(step_in_epoch=s + 1, global_step=gstep + 1)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{sums['loss'] / count:.3f}", lr=f"{lr:.1e}")
        if run.budget_s is not None and decision_of_rank0(
                time.monotonic() - run.start_time >= run.budget_s, ctx, device):
            stopped = True
            break
        if time.monotonic() - run.last_save >= 60.0 * tcfg.checkpoint_every_min:
            run.save(run.opts.out / "last", with_state=True)
            run.last_save = time.monotonic()
    if bar is not None:
        bar.close()
    if count:  # every rank ran the same number of steps
        sums = mean_over_ranks(sums, ctx, device)
    return sums, count, stopped


def _end_epoch(run: _Run, val_data: VODataset | None, sums: dict[str, float], count: int,
               stopped: bool) -> dict[str, Any]:
    """Close an epoch (or a stop inside one): advance the counters, validate and keep the best
    model (rank 0), save the resumable checkpoint. Returns the log row."""
    tcfg, state = run.tcfg, run.state
    epoch = state["epoch"]
    last_lr = lr_at(max(0, state["global_step"] - 1), run.total_steps, tcfg.lr, tcfg.warmup_frac)
    row: dict[str, Any] = {"epoch": epoch + 1, "step": state["global_step"],
                           "lr": f"{last_lr:.3e}", "stopped": int(stopped)}
    row.update({f"train_{k}": f"{v / max(count, 1):.5f}" for k, v in sums.items()})
    if not stopped:
        state.update(epoch=epoch + 1, step_in_epoch=0)
        if val_data is not None and len(val_data) and run.ctx.is_main:
            v = validate(run.model, val_data, tcfg)
            row.update({k: f"{x:.5f}" for k, x in v.items()})
            if state["best_val"] is None or v["val_loss"] < state["best_val"]:
                state["best_val"] = v["val_loss"]
                run.save(run.opts.out / "best", with_state=False, extra={"val": v})
            if run.opts.progress:
                print(f"epoch {epoch + 1}: train {sums['loss'] / max(count, 1):.4f} val "
                      f"{v['val_loss']:.4f} MAE dx {v['val_mae_dx_cm']:.2f} cm dy "
                      f"{v['val_mae_dy_cm']:.2f} cm dyaw {v['val_mae_dyaw_deg']:.2f} deg",
                      file=sys.stderr)
        elif state["best_val"] is None:
            run.save(run.opts.out / "best", with_state=False)
    row["elapsed_s"] = f"{state['elapsed_s'] + time.monotonic() - run.start_time:.1f}"
    run.save(run.opts.out / "last", with_state=True)
    return row


def train(model: VOT, train_data: TrainData, val_data: VODataset | None, tcfg: TrainConfig,
          opts: RunOptions) -> dict[str, Any]:
    """Run (or resume) training; returns a summary (epochs done, best validation loss, stop).

    With `opts.dist_ctx` of a joined process group (vo_model.distributed.init_from_env), this
    process trains its part of every global batch of `tcfg.batch_size` under
    DistributedDataParallel; only rank 0 logs, validates and saves, and the summary's best_val
    is rank 0's."""
    run = _setup(model, train_data, tcfg, opts)
    main_rank = run.ctx.is_main
    log_path = opts.out / "log.csv"
    new_log = not log_path.is_file() or not opts.resume
    mode = "w" if new_log else "a"
    with (open(log_path, mode, newline="") if main_rank else open(os.devnull, "w")) as logf:
        writer = csv.DictWriter(logf, fieldnames=LOG_FIELDS)
        if new_log:
            writer.writeheader()
        stopped = False
        model.train()
        while run.state["epoch"] < tcfg.epochs and not stopped:
            sums, count, stopped = _train_epoch(run, train_data)
            writer.writerow(_end_epoch(run, val_data, sums, count, stopped))
            logf.flush()
    return {"epochs_done": run.state["epoch"], "global_step": run.state["global_step"],
            "best_val": run.state["best_val"], "stopped_by_budget": stopped,
            "steps_per_epoch": run.steps_per_epoch}


def _parse_probs(text: str) -> dict[str, float]:
    out = {}
    for part in text.split(","):
        k, _, v = part.partition(":")
        if not v:
            raise argparse.ArgumentTypeError(f"modality probs: expected name:prob, got {part!r}")
        out["+".join(sorted(k.strip().split("+"), key=("rgb", "depth", "imu", "wheel").index))] = float(v)
    return out


def _parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    import json
    out: dict[str, Any] = {}
    for it in items:
        k, _, v = it.partition("=")
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
        if k == "modalities" and isinstance(out[k], str):
            out[k] = out[k].split(",")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vo_model.train", description=__doc__.split("\n")[0])
    ap.add_argument("--data", nargs="+", required=True, help="training collection dir(s)")
    ap.add_argument("--val-data", nargs="+", default=None,
                    help="validation collection dir(s); default: hold out 10%% of the scenes")
    ap.add_argument("--out", required=True)
    ap.add_argument("--config", default="tiny", choices=CONFIG_NAMES)
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="VOConfig overrides, e.g. prealign=false modalities=rgb,depth,imu")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--weight-decay", type=float, default=0.05)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--time-budget", type=float, default=None, metavar="MIN",
                    help="stop cleanly (checkpoint saved, resumable) after MIN minutes of this run")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-invariance", action="store_true", help="no time-swapped pairs / loss")
    ap.add_argument("--mirror", choices=[m.value for m in MirrorMode],
                    default=MirrorMode.TURNS.value,
                    help="horizontal mirror augmentation of half of the samples: of turns only "
                         "(turns, default: FORWARD keeps the robot's asymmetric drift, which a "
                         "mirror would average away), of every action (all: the shipped "
                         "checkpoints' recipe) or none")
    ap.add_argument("--no-mirror", action="store_true", help="the same as --mirror none")
    ap.add_argument("--mirror-axis", choices=[a.value for a in MirrorAxis], default=MirrorAxis.PRINCIPAL_POINT.value,
                    help="the image column the mirror reflects about: principal_point (default), column W/2, "
                         "where this simulator's renderer puts the optical axis, so the mirrored pair is "
                         "what the mirrored world renders; image_centre, column (W-1)/2, a plain array flip "
                         "(the sittings of the checkpoints shipped so far; with it the turns' dx is biased "
                         "by +-0.4 cm, opposite for LEFT and RIGHT)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--modality-probs", type=_parse_probs, default=dict(PAPER_MODALITY_PROBS),
                    help="e.g. rgb:0.2,depth:0.3,rgb+depth:0.5")
    ap.add_argument("--beta", type=float, default=0.5, help="beta-NLL exponent (0: plain NLL)")
    ap.add_argument("--nll-weight", type=float, default=1.0)
    ap.add_argument("--inv-weight", type=float, default=1.0)
    ap.add_argument("--val-fraction", type=float, default=0.1)
    ap.add_argument("--pretrained", default=None, help="local ViT / MultiMAE weights")
    ap.add_argument("--limit", type=int, default=None, help="read at most this many samples")
    ap.add_argument("--stream", action="store_true",
                    help="read training frames from the shards per batch instead of loading the "
                         "collection into memory (for collections larger than memory)")
    ap.add_argument("--init", default=None, metavar="CHECKPOINT",
                    help="start from this VOT checkpoint's weights, config (with --set overrides "
                         "that keep the weight shapes), target statistics and normalisation (a new "
                         "run: fresh optimizer and schedule)")
    ap.add_argument("--threads", type=int, default=None,
                    help="torch intra-op threads (default: torch's choice, every core)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    try:
        world = context_from_env().world_size
        if args.batch_size % world:
            ap.error(f"--batch-size {args.batch_size} must be a multiple of the {world} processes "
                     "(it is the global batch, split evenly over them)")
        ctx, device = init_from_env(args.device)
    except ValueError as err:
        ap.error(str(err))
    try:
        return _run(args, ctx, device)
    finally:
        shutdown(ctx)


def _run(args: argparse.Namespace, ctx: DistContext, device: str) -> int:
    quiet = args.quiet or not ctx.is_main
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    init = args.init is not None and not args.resume
    first_sitting: dict[str, Any] = {}
    if args.resume:
        from .checkpoint import _read
        _, sidecar, _ = _read(out / "last")
        config = VOConfig.from_dict(sidecar["config"])
        model = VOT(config)
        first_sitting = sidecar.get("metadata", {})
    elif init:
        start, _ = load_checkpoint(args.init)
        # Overrides may change what the weights see (e.g. the pre-warp), not their shapes:
        # load_state_dict below refuses a mismatch.
        config = start.config.replace(**_parse_overrides(args.set))
        model = VOT(config)
        model.load_state_dict(start.state_dict())
    else:
        config = named_config(args.config, **_parse_overrides(args.set))
        model = VOT(config)
    if args.pretrained and not args.resume:
        from .pretrained import load_pretrained
        rep = load_pretrained(model, args.pretrained)
        if not quiet:
            print(f"pretrained: {len(rep['loaded'])} tensors loaded, {len(rep['skipped'])} skipped",
                  file=sys.stderr)
    w, h = config.frame_width, config.frame_height
    if args.stream:
        if not args.val_data:
            raise ValueError("--stream needs --val-data (a scene split needs the data in memory)")
        data = ShardDataset(args.data, w, h, limit=args.limit)
    else:
        data = VODataset.load(args.data, w, h, progress=not quiet, limit=args.limit)
    if args.val_data:
        val = VODataset.load(args.val_data, w, h, progress=not quiet)
    else:
        data, val = data.split_by_scene(args.val_fraction)
    loss = asdict(LossWeights(nll=args.nll_weight, beta=args.beta, invariance=args.inv_weight))
    tcfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                       weight_decay=args.weight_decay, seed=args.seed,
                       modality_probs=args.modality_probs, invariance=not args.no_invariance,
                       mirror=MirrorMode.NONE if args.no_mirror else MirrorMode(args.mirror),
                       mirror_axis=MirrorAxis(args.mirror_axis),
                       time_budget_min=args.time_budget,
                       device=device, loss=loss)
    if not quiet:
        procs = f", {ctx.world_size} processes ({ctx.backend})" if ctx.enabled else ""
        print(f"{config.name}: {model.num_parameters() / 1e6:.2f}M parameters, {len(data)} train / "
              f"{len(val)} val samples{procs}", file=sys.stderr)
    metadata: dict[str, Any] = {"data": [os.path.basename(os.path.normpath(d)) for d in args.data]}
    if init:
        metadata["init"] = os.path.basename(os.path.normpath(args.init))
    elif "init" in first_sitting:
        # The start checkpoint is the run's provenance, named once, by the first sitting's --init.
        metadata["init"] = first_sitting["init"]
    opts = RunOptions(out=out, resume=args.resume, progress=not quiet, metadata=metadata,
                      dist_ctx=ctx, keep_stats=init)
    summary = train(model, data, val, tcfg, opts)
    if ctx.is_main:
        print(f"done: {summary}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""CPU inference latency of `vo_model.VOT` at batch 1, next to a plain `torch.nn.TransformerEncoder`
of the same width, depth and sequence length measured in the same run (the baseline).

Run: python benchmarks/bench_vo.py [--config tiny] [--checkpoint PATH] [--repeats N] [--threads T]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from vo_model import VOT, load_checkpoint, named_config


def median_ms(fn, repeats: int, warmup: int = 10) -> float:
    """Median wall time of `repeats` calls of `fn`, in ms, after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="tiny", help="named config when no checkpoint is given")
    ap.add_argument("--checkpoint", default=None, help="a trained checkpoint (its config is used)")
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = load_checkpoint(args.checkpoint)[0] if args.checkpoint else VOT(named_config(args.config))
    model.eval()
    cfg = model.config
    h, w = cfg.frame_height, cfg.frame_width
    rng = np.random.default_rng(0)
    batch = {"action": torch.tensor([1]),
             "rgb_t": torch.from_numpy(rng.integers(0, 255, (1, h, w, 3), dtype=np.uint8)),
             "rgb_t1": torch.from_numpy(rng.integers(0, 255, (1, h, w, 3), dtype=np.uint8)),
             "depth_t": torch.from_numpy(rng.uniform(0.5, 5.0, (1, h, w)).astype(np.float32)),
             "depth_t1": torch.from_numpy(rng.uniform(0.5, 5.0, (1, h, w)).astype(np.float32))}
    rows, cols = cfg.token_grid
    seq = 1 + rows * cols * len([m for m in cfg.modalities if m in ("rgb", "depth")])
    layer = torch.nn.TransformerEncoderLayer(cfg.dim, cfg.heads, dim_feedforward=int(round(cfg.dim * cfg.mlp_ratio)),
                                             activation="gelu", batch_first=True, norm_first=True)
    plain = torch.nn.TransformerEncoder(layer, cfg.depth, enable_nested_tensor=False).eval()
    tokens = torch.randn(1, seq, cfg.dim)
    with torch.inference_mode():
        base = median_ms(lambda: plain(tokens), args.repeats)
        vot = median_ms(lambda: model(batch), args.repeats)
        depth_only = median_ms(lambda: model(batch, modalities=("depth",)), args.repeats)
    n_params = sum(p.numel() for p in model.parameters())
    print(f"config: d={cfg.dim}, {cfg.depth} blocks, {cfg.heads} heads, frames {w}x{h}, "
          f"{seq} tokens with rgb+depth, {n_params / 1e6:.2f} M parameters, {args.threads} thread(s)")
    print(f"{'model':42s} {'median ms':>10s} {'x baseline':>10s}")
    print(f"{'plain nn.TransformerEncoder (baseline)':42s} {base:10.2f} {1.0:10.2f}")
    print(f"{'VOT rgb+depth (tokenizers, pre-align, head)':42s} {vot:10.2f} {vot / base:10.2f}")
    print(f"{'VOT depth only':42s} {depth_only:10.2f} {depth_only / base:10.2f}")


if __name__ == "__main__":
    main()

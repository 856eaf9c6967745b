"""Cost of one geometric refinement (`vo_model.refine.RGBDRefiner.refine`) per alignment mode,
against a bare OpenCV RGB-D odometry call (`cv2.Odometry.compute`, same frames, size and settings)
measured in the same run as the baseline: what the refiner adds around OpenCV's alignment (the
pre-warp by the start guess, the planar Gauss-Newton polish, the curvature profile of the
covariance, the checks).

Run: python benchmarks/bench_refine.py [--pairs N] [--size WxH] [--repeats N]

The pairs are rendered on the fly (val split, the camera's 341x192, noise as in the loop); the
start guess is the true increment plus a seeded VOT-sized error (2 cm per axis, 0.3 deg), so no
VOT is needed. OpenCV runs on one thread. Each timed call converts both frames (the refiner's memo
of converted frames is emptied first). `second opinion rgbd`: the planar Gauss-Newton alone, what
a pair whose OpenCV alignment is flagged costs on top. `refine rgbd, no restarts`: the RGB-D
refinement without its sideways restarts (`RefineParams(restarts=())`), so that their cost is
the difference to `refine rgbd`. Reported: medians over pairs of the
per-pair median over `--repeats` calls, in ms, and their ratio to the baseline.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, os.fspath(Path(__file__).resolve().parents[1]))
sys.path.insert(0, os.fspath(Path(__file__).resolve().parent))

from bench_vo import median_ms  # noqa: E402

from sims.data.collection import CollectParams, generate_samples  # noqa: E402
from vo_model.refine import PinholeIntrinsics, PrincipalPoint, RefineParams, RGBDFrame, RGBDRefiner  # noqa: E402


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 170x96, got {text!r}") from None
    if min(w, h) < 16:
        raise argparse.ArgumentTypeError(f"size must be at least 16x16, got {text!r}")
    return w, h


def _fresh(refiner: RGBDRefiner) -> RGBDRefiner:
    """The refiner with its memo of converted frames emptied, so that every timed call converts
    both frames (in a stream it converts one: frame t+1 of a pair is frame t of the next)."""
    refiner._frames.clear()
    return refiner


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=40, help="frame pairs (default 40)")
    ap.add_argument("--size", type=_size, default=(170, 96), help="alignment size WxH (default 170x96, the loop's)")
    ap.add_argument("--repeats", type=int, default=3, help="calls per pair and mode (default 3)")
    args = ap.parse_args(argv)
    if args.pairs < 1 or args.repeats < 1:
        ap.error("--pairs and --repeats must be >= 1")
    import cv2

    cv2.setNumThreads(1)
    params = CollectParams(split="val", samples=args.pairs, width=341, height=192, seed=7)
    samples = list(generate_samples(params, 0, args.pairs))
    k = PinholeIntrinsics.from_hfov(341, 192, params.sim_config().camera.hfov_deg, PrincipalPoint.TINY_RENDERER)
    refiner = RGBDRefiner(k, RefineParams(size=args.size))
    rng = np.random.default_rng(0)
    w, h = args.size
    odo = refiner._odo("rgbd")  # the refiner's own OpenCV settings
    # What the planar second opinion costs where OpenCV's result is flagged: the planar
    # Gauss-Newton alone on every level (RefineParams.planar_fallback).
    planar = RGBDRefiner(k, RefineParams(size=args.size, aligner="gauss-newton", restarts=()))
    no_restarts = RGBDRefiner(k, RefineParams(size=args.size, restarts=()))
    rows: dict[str, list[float]] = {"opencv compute (baseline)": [], "refine rgbd": [], "refine depth": [],
                                    "refine rgb": [], "refine rgbd, no restarts": [], "second opinion rgbd": []}
    # One untimed call per mode first: numba loads (or compiles, on a fresh install) its kernels.
    s0 = samples[0]
    refiner.refine(RGBDFrame(s0["rgb_t"], s0["depth_t"] / 1000.0), RGBDFrame(s0["rgb_t1"], s0["depth_t1"] / 1000.0),
                   s0["increment"])
    for s in samples:
        d0 = s["depth_t"].astype(np.float32) / 1000.0
        d1 = s["depth_t1"].astype(np.float32) / 1000.0
        guess = np.asarray(s["increment"], float) + np.array([0.02, 0.02, np.radians(0.3)]) * rng.standard_normal(3)
        # The baseline aligns exactly what the refiner hands OpenCV: the working-size images,
        # frame t+1 pre-warped by the guess (prepared outside the timing).
        gray0, z0, gray1, z1 = refiner._working_images("rgbd", s["rgb_t"], d0, s["rgb_t1"], d1)
        (img0, dep0, img1, dep1, mask1), _ = refiner.prewarped_frames(gray0, z0, gray1, z1, guess)

        def bare():
            src = cv2.OdometryFrame(image=img0, depth=dep0)
            dst = cv2.OdometryFrame(image=img1, depth=dep1, mask=mask1)
            odo.prepareFrames(src, dst)
            odo.compute(src, dst)

        rows["opencv compute (baseline)"].append(median_ms(bare, args.repeats, warmup=0))
        frames = {"rgbd": (RGBDFrame(s["rgb_t"], d0), RGBDFrame(s["rgb_t1"], d1)),
                  "depth": (RGBDFrame(None, d0), RGBDFrame(None, d1)),
                  "rgb": (RGBDFrame(s["rgb_t"], None), RGBDFrame(s["rgb_t1"], None))}
        for mode, (f0, f1) in frames.items():
            rows[f"refine {mode}"].append(median_ms(lambda: _fresh(refiner).refine(f0, f1, guess), args.repeats,
                                                    warmup=0))
        f0, f1 = frames["rgbd"]
        rows["refine rgbd, no restarts"].append(median_ms(lambda: _fresh(no_restarts).refine(f0, f1, guess),
                                                          args.repeats, warmup=0))
        rows["second opinion rgbd"].append(median_ms(lambda: _fresh(planar).refine(f0, f1, guess), args.repeats,
                                                     warmup=0))
    base = statistics.median(rows["opencv compute (baseline)"])
    print(f"{args.pairs} val pairs at 341x192, aligned at {w}x{h}, {args.repeats} calls each; one OpenCV thread; "
          f"medians")
    print(f"{'stage':28s} {'ms':>7s} {'x baseline':>11s}")
    for name, values in rows.items():
        m = statistics.median(values)
        print(f"{name:28s} {m:7.2f} {m / base:11.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

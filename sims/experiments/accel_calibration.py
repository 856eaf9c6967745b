"""Calibrate the base's accelerometer scale factor from the estimator's own estimates.

    python -m sims.experiments.accel_calibration --split train --episodes 40 --seed 1 --workers 2

The estimator carries the accelerometer's scale-factor error in its state, and odometry
calibrates it: on RGB-D episodes with the geometric refinement (fused+refine+accel, the scale's
prior uncalibrated at 0 +- 5 %) it is learned to about a per cent by an episode's end. A robot
keeps such a calibration from one run to the next; episodes that lose their odometry (depth
dropped, all vision dropped) then start from it instead of from 0. This runs those episodes and
fits, per body axis (x forward, y left), the inverse-variance weighted mean of the learned scales
and the spread of the true scale from one episode to the next,

    sigma_unit^2 = max(var_i(s_i) - mean_i(v_i), 0),

s_i the scale learned in episode i and v_i its variance (the spread of the learned values is the
units' spread plus the learning noise). The prior's sigma is sqrt(sigma_unit^2 + se^2) for the
forward axis (se: the mean's standard error), floored at 0.5 %. The result goes to
`sims.localization.wheel_imu.ACCEL_CALIBRATION` (that constant's comment names the run). Prints
the fit and writes OUT (JSON) when asked.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from sims.experiments.cli import add_fit_args, parse_fit_args, run_fit_episodes, write_report

__all__ = ["SIGMA_FLOOR", "fit_scale", "main"]

SIGMA_FLOOR = 0.005  # a calibration better than half a per cent is not claimed


def fit_scale(scales: np.ndarray, variances: np.ndarray) -> dict[str, float]:
    """One axis: `scales` (n,) learned per episode, `variances` (n,) theirs. Returns the weighted
    mean, its standard error, the units' spread (sigma_unit) and the prior sigma
    sqrt(sigma_unit^2 + se^2) floored at SIGMA_FLOOR."""
    s = np.asarray(scales, dtype=float)
    v = np.asarray(variances, dtype=float)
    if s.ndim != 1 or s.shape != v.shape or s.size < 2:
        raise ValueError(f"need at least two episodes' scales and variances of one shape, got {s.shape}, {v.shape}")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(v)) and np.all(v > 0)):
        raise ValueError("scales must be finite and variances finite and > 0")
    w = 1.0 / v
    mean = float(np.sum(w * s) / np.sum(w))
    spread2 = max(float(np.var(s, ddof=1)) - float(np.mean(v)), 0.0)
    se = math.sqrt(1.0 / float(np.sum(w)) + spread2 / s.size)
    return {"mean": mean, "se": se, "sigma_unit": math.sqrt(spread2),
            "sigma": max(math.sqrt(spread2 + se * se), SIGMA_FLOOR), "episodes": int(s.size)}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sims.experiments.accel_calibration", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_fit_args(ap)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parse_fit_args(build_parser(), argv)

    from sims.localization import LocalizationMode, LocalizerSpec

    # Learned from the uncalibrated prior, with the odometry that calibrates it best.
    results = run_fit_episodes(args, LocalizerSpec(LocalizationMode.FUSED, checkpoint=args.checkpoint, refine=True,
                                                   accel=True, accel_calibrated=False))
    scales = np.array([r.accel_scale for r in results])
    variances = np.array([np.diag(r.accel_scale_cov) for r in results])
    fits = {axis: fit_scale(scales[:, j], variances[:, j]) for j, axis in enumerate(("x", "y"))}
    report = {"split": args.split, "seed": args.seed, "episodes": len(results),
              "success": float(np.mean([r.metrics.success for r in results])), "axes": fits,
              "per_episode": {"scale": scales.tolist(), "variance": variances.tolist()}}
    print(f"{len(results)} {args.split} episodes (seed {args.seed}), fused+refine+accel from the uncalibrated "
          f"prior (S {report['success']:.2f}); scale-factor error per axis:")
    for axis, f in fits.items():
        print(f"  {axis}: mean {f['mean']:+.4f} (se {f['se']:.4f}), unit spread {f['sigma_unit']:.4f}, "
              f"prior sigma {f['sigma']:.4f}")
    x = fits["x"]
    print(f"ACCEL_CALIBRATION = AccelCalibration(scale=({x['mean']:.4f}, {fits['y']['mean']:.4f}), "
          f"sigma={x['sigma']:.4f})")
    write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Fit the loop's variance factor on the refinement's covariance: `LOOP_COV_SCALE` (per mode).

    python -m sims.experiments.refine_cov_scale --split train --episodes 40 --seed 1 --workers 2 \\
        --out results/refine_cov_scale/train.json

The refinement's covariance (`vo_model.refine`) is calibrated on collected frame pairs so that
95 % of the errors lie within 2 sigma. Its errors are heavy-tailed, so most steps claim a sigma
several times their error, and over an episode, where the variances add, the fused covariance is
too large. This runs the default localizer of `sims/run.py` (fused, refined in the background,
with the accelerometer and the wheels' travel) on the same episodes once per candidate factor c
(the pair-level variance factors times c; 1.0 is the pair-level calibration as it is) and scores
each by the loop's consistency (`sims.experiments.consistency`): the share of steps whose
episode-averaged NEES lies inside its chi-square 95 % band. The chosen factor is the one with the
largest share; a tie goes to the mean NEES closest to 3. It goes to
`sims.localization.refined.LOOP_COV_SCALE` (that constant's comment names the run); fit it on
train-split episodes and check it on val (`python -m sims.experiments.consistency`). With
`--drop rgb` the same localizer never gets RGB, so every alignment is depth alone: the figures
then say which factor the depth-only mode wants (`LOOP_COV_SCALE["depth"]`; the factor given
here goes on every mode).

Prints one line per factor (success, NEES mean / median, band inside / above / below, within
2 sigma x / y / yaw) and the choice; writes OUT (JSON).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Sequence

from sims.experiments.cli import add_fit_args, parse_fit_args, run_fit_episodes, write_report

__all__ = ["best_scale", "score_scale", "main"]

DEFAULT_SCALES = (0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 1.0)


def best_scale(rows: Sequence[dict[str, Any]]) -> float:
    """The "scale" of the row (each with "scale", "band_inside" in [0, 1] and "nees_mean") whose
    averaged NEES is inside its band on the largest share of steps; a tie goes to the mean NEES
    closest to 3 (the degrees of freedom of x, y, yaw)."""
    if not rows:
        raise ValueError("rows: need at least one scale's figures")
    best = max(rows, key=lambda r: (round(float(r["band_inside"]), 9), -abs(float(r["nees_mean"]) - 3.0)))
    return float(best["scale"])


def score_scale(args: argparse.Namespace, scale: float) -> dict[str, Any]:
    """The consistency figures of the default localizer with the refinement's variance factors
    times `scale`, over the episodes `args` names (without the modalities of `args.drop`)."""
    from sims.experiments.consistency import consistency, start_frame_errors
    from sims.experiments.faults import Faults, Modality
    from sims.localization import LocalizationMode, LocalizerSpec

    spec = LocalizerSpec(LocalizationMode.FUSED, checkpoint=args.checkpoint, refine=True, accel=True,
                         refine_background=True, refine_travel=True, refine_cov_scale=scale)
    results = run_fit_episodes(args, spec, Faults(drop=frozenset(Modality(m) for m in args.drop)))
    report = consistency([(start_frame_errors(r.start, r.true_path, r.est_path), r.est_cov) for r in results])
    return {"scale": scale, "success": sum(r.metrics.success for r in results) / len(results),
            **{k: report[k] for k in ("episodes", "steps", "nees_mean", "nees_median", "band_inside",
                                      "band_above", "band_below", "two_sigma")}}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sims.experiments.refine_cov_scale",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 2)[2])
    add_fit_args(ap, episodes=40)
    ap.add_argument("--scales", type=float, nargs="+", default=list(DEFAULT_SCALES), metavar="C",
                    help="candidate factors, each > 0 (default " + " ".join(map(str, DEFAULT_SCALES)) + ")")
    ap.add_argument("--drop", nargs="+", default=[], choices=["rgb"],
                    help="modalities localization never gets: rgb leaves the depth-only alignments "
                         "(with depth dropped the default aligns nothing; default: none)")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = parse_fit_args(ap, argv)
    bad = [c for c in args.scales if not (math.isfinite(c) and c > 0)]
    if bad:
        ap.error(f"--scales: each factor must be a finite number > 0, got {bad[0]}")
    name = "fused+refine+accel+bg+travel" + "".join(f" - {m}" for m in args.drop)
    print(f"{args.episodes} {args.split} episodes (seed {args.seed}) of {name} per factor; "
          "averaged NEES inside / above / below its 95 % band (share of steps), within 2 sigma x / y / yaw")
    rows = []
    for scale in args.scales:
        row = score_scale(args, scale)
        rows.append(row)
        print(f"factor {scale:g}: S {row['success']:.2f}, NEES {row['nees_mean']:.2f} / {row['nees_median']:.2f}, "
              f"band {100 * row['band_inside']:.0f} / {100 * row['band_above']:.0f} / {100 * row['band_below']:.0f} %, "
              "2 sigma " + " / ".join(f"{v:.2f}" for v in row["two_sigma"]), flush=True)
    chosen = best_scale(rows)
    print(f"chosen factor: {chosen:g}")
    write_report(args.out, {"split": args.split, "seed": args.seed, "episodes": args.episodes,
                            "localization": name, "drop": sorted(args.drop), "rows": rows, "chosen": chosen})
    return 0


if __name__ == "__main__":
    sys.exit(main())

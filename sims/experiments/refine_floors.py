"""Calibrate the geometric refinement's covariance in the loop: floors per alignment mode.

    python -m sims.experiments.refine_floors --split train --episodes 40 --seed 1 --workers 2
    python -m sims.experiments.refine_floors --drop depth ...   (RGB-only alignments)

The refinement's covariance (`vo_model.refine`) is calibrated on collected frame pairs. In the
loop a few accepted alignments are far off (they stay at a wrong start in scenes whose geometry
leaves a direction unobserved, with a small claimed sigma), and a filter that believes the sigma
carries that error for the rest of the episode. This runs `fused` episodes with the refinement
and its covariance without floors, the pair-level calibration times the loop's variance factor
`sims.localization.refined.LOOP_COV_SCALE` (the current floors were fitted when that factor was
1), the estimate steering the robot as in `sims/run.py`, and over every refined step that passed
the failure check fits per mode and axis (x, y in the body frame at t0, yaw) the floor f with

    mean_k  e_k^2 / (sigma_k^2 + f^2) = 1,

e_k the refined increment's error and sigma_k^2 its variance (f = 0 where the mean is already
<= 1). The floors go to `sims.localization.refined.LOOP_COV_FLOORS` (that constant's comment
names the run); fit them on train-split episodes and check them on val
(`python -m sims.experiments.consistency`). Prints, per mode, the steps, the floors and the
per-step NEES and 2-sigma coverage with and without them; writes OUT (JSON).

Where a depth-using mode has steps on both sides of `sims.localization.refined.depth_at_floor`
(the depth residual's spread at its floor: far-off results are several times more common
there), it also fits one set of floors per side ("depth at floor" lines, the JSON's
"depth_fit"): those go to `DEPTH_FIT_FLOORS` (`RefineFloors.DEPTH_FIT`).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from sims.experiments.cli import add_fit_args, parse_fit_args, run_fit_episodes, write_report

__all__ = ["refined_errors", "refined_at_floor", "fit_floors", "step_figures", "depth_fit", "main"]


def refined_errors(results) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per alignment mode: (errors (n, 3), variances (n, 3), covariances (n, 3, 3)) of the refined
    steps of `results` (EpisodeResult); errors are increment minus truth, yaw wrapped."""
    by_mode: dict[str, list] = {}
    for r in results:
        for _, mode, inc, cov, truth, *_ in r.refined:
            by_mode.setdefault(mode, []).append((inc, cov, truth))
    out = {}
    for mode, rows in sorted(by_mode.items()):
        err = np.array([inc - truth for inc, _, truth in rows])
        err[:, 2] = (err[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        covs = np.array([cov for _, cov, _ in rows])
        out[mode] = (err, np.einsum("nii->ni", covs), covs)
    return out


def refined_at_floor(results) -> dict[str, np.ndarray]:
    """Per alignment mode, in `refined_errors`' order: whether each step's depth residual reached
    its floor (`sims.localization.refined.depth_at_floor`; False for records without the flag)."""
    by_mode: dict[str, list[bool]] = {}
    for r in results:
        for rec in r.refined:
            by_mode.setdefault(rec[1], []).append(bool(rec[5]) if len(rec) > 5 else False)
    return {mode: np.array(v, dtype=bool) for mode, v in sorted(by_mode.items())}


def fit_floors(err: np.ndarray, var: np.ndarray) -> np.ndarray:
    """The floor standard deviations (3,) that make the mean squared normalised error 1 per axis."""
    from scipy.optimize import brentq

    floors = np.zeros(3)
    for j in range(3):
        def excess(f: float) -> float:
            return float(np.mean(err[:, j] ** 2 / (var[:, j] + f * f))) - 1.0

        if excess(0.0 if np.all(var[:, j] > 0) else 1e-9) > 0.0:
            floors[j] = brentq(excess, 1e-9, 10.0 * float(np.max(np.abs(err[:, j]))) + 1e-6)
    return floors


def step_figures(err: np.ndarray, covs: np.ndarray, floors: np.ndarray) -> dict[str, object]:
    """Per-step NEES (mean, median; 3 is consistent) and per-axis 2-sigma coverage (0.954) with
    the floors added to the covariances."""
    c = covs + np.diag(np.square(floors))
    nees = np.einsum("ni,ni->n", err, np.linalg.solve(c, err[:, :, None])[:, :, 0])
    z = np.abs(err) / np.sqrt(np.einsum("nii->ni", c))
    return {"nees_mean": float(nees.mean()), "nees_median": float(np.median(nees)),
            "two_sigma": [float(v) for v in (z < 2.0).mean(axis=0)]}


def depth_fit(err: np.ndarray, var: np.ndarray, covs: np.ndarray, at_floor: np.ndarray) -> dict[str, object] | None:
    """Floors fitted separately on the steps whose depth residual reached its floor and on the
    others (`RefineFloors.DEPTH_FIT`), with the figures of all steps under them; None unless both
    groups have steps."""
    if at_floor.all() or not at_floor.any():
        return None
    f_at, f_other = fit_floors(err[at_floor], var[at_floor]), fit_floors(err[~at_floor], var[~at_floor])
    widened = covs + np.array([np.diag(np.square(f_at if a else f_other)) for a in at_floor])
    return {"steps_at_floor": int(at_floor.sum()), "floors_at_floor": f_at.tolist(), "floors_other": f_other.tolist(),
            "with": step_figures(err, widened, np.zeros(3))}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sims.experiments.refine_floors", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_fit_args(ap)
    ap.add_argument("--drop", nargs="*", default=[], choices=["rgb", "depth"],
                    help="modalities localization never gets (default none: RGB-D alignments)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parse_fit_args(build_parser(), argv)

    from sims.experiments.faults import Faults, Modality
    from sims.localization import LocalizationMode, LocalizerSpec

    # The floors are fitted against the pair-level covariance: the episodes run without them, and
    # without the compass (with depth dropped it would change the headings the floors were fitted on).
    spec = LocalizerSpec(LocalizationMode.FUSED, checkpoint=args.checkpoint, refine=True, refine_floors=False,
                         compass=False)
    results = run_fit_episodes(args, spec, Faults(drop=frozenset(Modality(m) for m in args.drop)))
    report: dict[str, object] = {"split": args.split, "seed": args.seed, "episodes": len(results),
                                 "drop": sorted(args.drop), "modes": {}}
    print(f"{len(results)} {args.split} episodes (seed {args.seed}), drop: {', '.join(args.drop) or 'none'}; "
          "floors in m, m, rad; per-step NEES mean / median (3), within 2 sigma x / y / yaw (0.95)")
    flags = refined_at_floor(results)
    for mode, (err, var, covs) in refined_errors(results).items():
        floors = fit_floors(err, var)
        before, after = step_figures(err, covs, np.zeros(3)), step_figures(err, covs, floors)
        report["modes"][mode] = {"steps": len(err), "floors": floors.tolist(), "without": before, "with": after}
        split = depth_fit(err, var, covs, flags[mode])
        if split is not None:
            report["modes"][mode]["depth_fit"] = split
        print(f"{mode:5s} {len(err):5d} steps  floors {floors[0]:.5f} {floors[1]:.5f} {floors[2]:.6f}  "
              f"without: NEES {before['nees_mean']:.1f} / {before['nees_median']:.2f}, 2 sigma "
              + " / ".join(f"{v:.2f}" for v in before["two_sigma"])
              + f"  with: NEES {after['nees_mean']:.2f} / {after['nees_median']:.2f}, 2 sigma "
              + " / ".join(f"{v:.2f}" for v in after["two_sigma"]))
        if split is not None:
            fa, fo, w = split["floors_at_floor"], split["floors_other"], split["with"]
            print(f"      depth at floor: {split['steps_at_floor']} steps, floors {fa[0]:.5f} {fa[1]:.5f} {fa[2]:.6f}; "
                  f"others {fo[0]:.5f} {fo[1]:.5f} {fo[2]:.6f}  with: NEES {w['nees_mean']:.2f} / "
                  f"{w['nees_median']:.2f}, 2 sigma " + " / ".join(f"{v:.2f}" for v in w["two_sigma"]))
    write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

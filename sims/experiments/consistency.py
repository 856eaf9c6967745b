"""Is the fused covariance honest in the loop? NEES and 2-sigma coverage over navigation episodes.

    python -m sims.experiments.consistency --episodes 20 --mode fused --out results/consistency
    python -m sims.experiments.consistency --episodes 20 --mode fused --no-refine --accel ...
    python -m sims.experiments.consistency --episodes 20 --mode fused --drop rgb ...   (depth alone)

Runs each episode with the given localization (the estimate steers the robot, as in
`sims/run.py`) and compares, at every step, the estimate with the true pose in the episode's start
frame, using the estimator's own covariance over (x, y, yaw):

- NEES_k = e_k^T P_k^-1 e_k per episode and step k (3 degrees of freedom);
- the episode-averaged NEES at step k (over the n episodes still running) against its chi-square
  95 % band, chi2.ppf(0.025, 3n)/n .. chi2.ppf(0.975, 3n)/n (`fusion.metrics.chi2_band`): the
  share of steps inside the band, and the shares above and below it;
- per axis, the share of all steps whose error lies within 2 sigma (0.954 for a consistent
  estimate);
- per episode ("per_episode"): its steps, mean and largest NEES, its share of the NEES summed over
  all episodes and steps, its 2-sigma shares and its final error, so that an averaged NEES above
  the band can be traced to the episodes that carry it (the run prints the three largest).

Writes OUT/consistency.json and OUT/nees.png (the averaged NEES over steps with its band).
Errors repeat from step to step in a closed loop, so the averaged NEES of a few episodes is a
strict test; the targets this project sets are the band on >= 80 % of steps and each axis within
2 sigma on >= 85 %.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from fusion import se2
from fusion.metrics import chi2_band, nees
from sims.executor import add_executor_args
from sims.experiments.faults import Faults, Modality
from sims.experiments.cli import (add_backend_arg, check_episode_args, require_checkpoint, run_tasks,
                                  write_readme_section)
from sims.localization import LocalizationMode
from sims.world.types import Split
from vo_model.files import atomic_write

__all__ = ["start_frame_errors", "consistency", "format_table", "main"]

README_BEGIN = "<!-- consistency:begin -->"
README_END = "<!-- consistency:end -->"
MODES = (LocalizationMode.WHEEL_IMU, LocalizationMode.FUSED)
IMAGE_MODALITIES = (Modality.RGB, Modality.DEPTH)


def start_frame_errors(start, true_path: np.ndarray, est_path: np.ndarray) -> np.ndarray:
    """(N+1, 3) estimate minus truth in the episode's start frame (x, y m; yaw wrapped, rad): the
    frame the estimator's covariance is expressed in."""
    s = np.asarray(start, dtype=float)
    est = np.array([se2.between(s, p) for p in est_path])
    true = np.array([se2.between(s, p) for p in true_path])
    err = est - true
    err[:, 2] = se2.wrap_angle(err[:, 2])
    return err


def consistency(runs: list[tuple[np.ndarray, np.ndarray]], confidence: float = 0.95) -> dict:
    """Consistency figures of `runs`, each (errors (N+1, 3), covariances (N+1, 3, 3)); step 0 (the
    start, known exactly) is left out. See the module docstring for the definitions."""
    if not runs:
        raise ValueError("runs: need at least one episode")
    length = max(len(e) for e, _ in runs)
    eps = np.full((len(runs), length), np.nan)
    inside2 = []
    per_episode = []
    for j, (err, cov) in enumerate(runs):
        if len(err) != len(cov):
            raise ValueError(f"runs[{j}]: {len(err)} errors but {len(cov)} covariances")
        if len(err) < 2:
            continue
        run_nees = nees(err[1:], cov[1:])
        eps[j, 1:len(err)] = run_nees
        sd = np.sqrt(np.diagonal(cov[1:], axis1=1, axis2=2))
        inside2.append(np.abs(err[1:]) <= 2.0 * sd)
        per_episode.append({"run": j, "steps": len(err) - 1, "nees_mean": float(np.mean(run_nees)),
                            "nees_max": float(np.max(run_nees)),
                            "nees_share": float(np.sum(run_nees)),  # divided by the total below
                            "two_sigma": [float(v) for v in inside2[-1].mean(axis=0)],
                            "final_error": [float(v) for v in err[-1]]})
    count = np.sum(np.isfinite(eps), axis=0)
    steps = np.nonzero(count)[0]
    if not len(steps):
        raise ValueError("runs: no episode has a step past its start")
    mean = np.array([np.nanmean(eps[:, k]) for k in steps])
    band = np.array([chi2_band(3, int(count[k]), confidence) for k in steps])
    within = np.concatenate(inside2)
    total = float(np.nansum(eps))
    for e in per_episode:
        e["nees_share"] = e["nees_share"] / total if total > 0 else 0.0
    return {
        "episodes": len(runs), "steps": int(np.sum(count)),
        "nees_mean": float(np.nanmean(eps)), "nees_median": float(np.nanmedian(eps)),
        "band_inside": float(np.mean((mean >= band[:, 0]) & (mean <= band[:, 1]))),
        "band_above": float(np.mean(mean > band[:, 1])),
        "band_below": float(np.mean(mean < band[:, 0])),
        "two_sigma": [float(v) for v in within.mean(axis=0)],
        "per_step": {"step": steps.tolist(), "episodes": count[steps].tolist(),
                     "nees_mean": mean.tolist(), "band": band.tolist()},
        "per_episode": per_episode,
    }


def format_table(reports: list[dict]) -> str:
    """Markdown table of consistency reports (as written to consistency.json), one row each."""
    lines = ["| localization | backend | episodes | steps | S | NEES mean | NEES median | "
             "averaged NEES in band / above / below | within 2 sigma x / y / yaw |",
             "|---|---|---:|---:|---:|---:|---:|---|---|"]
    for r in reports:
        lines.append(
            f"| {r['localization']} | {r['backend']} | {r['episodes']} | {r['steps']} | "
            f"{r['success']:.2f} | {r['nees_mean']:.2f} | {r['nees_median']:.2f} | "
            f"{100 * r['band_inside']:.0f} / {100 * r['band_above']:.0f} / "
            f"{100 * r['band_below']:.0f} % | " + " / ".join(f"{v:.2f}" for v in r["two_sigma"]) + " |")
    return "\n".join(lines) + "\n"


def _plot(report: dict, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    per = report["per_step"]
    band = np.asarray(per["band"])
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.fill_between(per["step"], band[:, 0], band[:, 1], color="tab:green", alpha=0.25,
                    label="chi-square 95 % band")
    ax.plot(per["step"], per["nees_mean"], color="tab:red", lw=1.2, label="NEES, mean over episodes")
    ax.axhline(3.0, color="black", lw=0.5, ls="--")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("NEES (3 dof)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sims.experiments.consistency",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 2)[2])
    ap.add_argument("--mode", choices=[m.value for m in MODES], default="fused",
                    help="localization whose covariance is judged (default fused)")
    ap.add_argument("--episodes", type=int, default=20, help="episodes (default 20)")
    ap.add_argument("--split", choices=[s.value for s in Split], default="val")
    ap.add_argument("--seed", type=int, default=0, help="seed of the episode list (default 0)")
    ap.add_argument("--max-steps", type=int, default=500, help="step limit per episode (default 500)")
    add_backend_arg(ap)
    ap.add_argument("--no-refine", action="store_true", help="fused: without the geometric refinement")
    ap.add_argument("--accel", action="store_true", help="also fuse the accelerometer")
    ap.add_argument("--refine-background", action="store_true",
                    help="fused: the refinement in a child process, each step's alignment fused one step late")
    ap.add_argument("--refine-travel", action="store_true",
                    help="fused: give each FORWARD step's alignment the length of the translation the "
                         "wheels measured (sims.localization.refined.wheel_travel)")
    ap.add_argument("--refine-floors", nargs="?", const="global", default="none",
                    choices=["none", "global", "depth_fit"],
                    help="fused: the refinement's covariance with the loop's floors: global "
                         "(the default when the flag is given alone; LOOP_COV_FLOORS on every step) or "
                         "depth_fit (DEPTH_FIT_FLOORS, by whether the depth residual reached its floor); "
                         "sims.localization.refined")
    ap.add_argument("--drop", nargs="+", default=[], choices=[m.value for m in IMAGE_MODALITIES],
                    help="image modalities localization never gets, as the ' - rgb' / ' - depth' rows "
                         "of python -m sims.experiments (the policy's depth map keeps them; default: none)")
    ap.add_argument("--checkpoint", default=None, metavar="PATH", help="VOT checkpoint (default: shipped)")
    add_executor_args(ap, "episode")
    ap.add_argument("--out", default="results/consistency", help="output folder")
    ap.add_argument("--tabulate", nargs="+", default=None, metavar="JSON",
                    help="run nothing: print the table of these consistency.json files")
    ap.add_argument("--readme", default=None, metavar="PATH",
                    help="with --tabulate: also write the table between the README's "
                         "consistency markers")
    return ap


def _tabulate(ap: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    missing = [p for p in args.tabulate if not Path(p).is_file()]
    if missing:
        ap.error(f"--tabulate: no file {missing[0]}")
    text = format_table([json.loads(Path(p).read_text()) for p in args.tabulate])
    if args.readme:
        write_readme_section(ap, args.readme, text, README_BEGIN, README_END)
    print(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.tabulate:
        return _tabulate(ap, args)
    check_episode_args(ap, args)
    mode = LocalizationMode(args.mode)
    if mode is LocalizationMode.FUSED:
        require_checkpoint(ap, "--checkpoint", args.checkpoint)

    from sims.experiments.runner import EpisodeTask
    from sims.localization import LocalizerSpec
    from sims.nav.episodes import episode_list
    from sims.world.config import SimConfig

    drop = frozenset(Modality(m) for m in args.drop)
    if drop and mode is not LocalizationMode.FUSED:
        ap.error("--drop needs --mode fused (wheel_imu reads no images)")
    if drop == set(IMAGE_MODALITIES):
        ap.error("--drop: with both rgb and depth dropped fused is wheel_imu; run --mode wheel_imu")
    if mode is not LocalizationMode.FUSED or args.no_refine:
        for flag, given in (("--refine-floors", args.refine_floors != "none"),
                            ("--refine-background", args.refine_background), ("--refine-travel", args.refine_travel)):
            if given:
                ap.error(f"{flag} needs --mode fused with the refinement")
    spec = LocalizerSpec(mode, args.backend, args.checkpoint, refine=not args.no_refine,
                         accel=args.accel, refine_floors=args.refine_floors,
                         refine_background=args.refine_background, refine_travel=args.refine_travel)
    episodes = episode_list(Split(args.split), args.episodes, seed=args.seed)
    faults = Faults(drop=drop)
    tasks = [EpisodeTask(ep, spec, faults=faults, sim_config=SimConfig(), max_steps=args.max_steps)
             for ep in episodes]
    results = run_tasks(tasks, args)  # in episode order, so the figures do not depend on timing
    runs = [(start_frame_errors(r.start, r.true_path, r.est_path), r.est_cov) for r in results]
    success = [r.metrics.success for r in results]
    report = consistency(runs)
    for e in report["per_episode"]:
        e["episode_id"] = results[e["run"]].episode_id
        e["success"] = bool(success[e["run"]])
    name = (mode.value + ("+refine" if spec.refines else "") + ("+accel" if args.accel else "")
            + {"none": "", "global": "+floors", "depth_fit": "+depth-fit floors"}[args.refine_floors]
            + ("+bg" if spec.refine_background else "") + ("+travel" if spec.refine_travel else "")
            + "".join(f" - {m.value}" for m in IMAGE_MODALITIES if m in drop))
    report = {"localization": name, "backend": args.backend, "split": args.split, "seed": args.seed,
              "drop": sorted(m.value for m in drop),
              "success": float(np.mean(success)), **report}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "consistency.json", json.dumps(report, indent=1) + "\n")
    _plot(report, f"{name}, {args.backend}: {len(runs)} {args.split} episodes", out / "nees.png")
    x, y, yaw = report["two_sigma"]
    print(f"{name} ({args.backend}), {len(runs)} {args.split} episodes, {report['steps']} steps: "
          f"NEES mean {report['nees_mean']:.2f} (median {report['nees_median']:.2f}; 3 is consistent); "
          f"averaged NEES inside its 95 % band on {100 * report['band_inside']:.0f} % of steps "
          f"(above {100 * report['band_above']:.0f} %, below {100 * report['band_below']:.0f} %); "
          f"within 2 sigma x {x:.2f}, y {y:.2f}, yaw {yaw:.2f}")
    for e in sorted(report["per_episode"], key=lambda e: -e["nees_share"])[:3]:
        ex, ey, eyaw = e["final_error"]
        print(f"  episode {e['episode_id']}: {100 * e['nees_share']:.0f} % of the summed NEES, mean "
              f"{e['nees_mean']:.2f}, max {e['nees_max']:.1f} over {e['steps']} steps; final error "
              f"{ex:+.3f} / {ey:+.3f} m, {np.degrees(eyaw):+.2f} deg; success {e['success']}")
    print(f"wrote {out / 'consistency.json'} and {out / 'nees.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Run PointGoal episodes and print Success, SPL, SoftSPL and distance to goal per localization mode.

Examples:
  python sims/run.py                                  # a few val episodes, oracle / blind / vo / fused
  python sims/run.py --episodes 20 --workers 2 --localization oracle wheel_imu
  python sims/run.py --localization vo fused --drop depth --out runs/no_depth
  python sims/run.py --localization vo fused --drop depth --dark rgb --dark-at 30  # RGB goes black
  python sims/run.py --localization vo fused --freeze rgb,depth --freeze-at 30     # camera sticks
  python sims/run.py --episodes 200 --executor ray --ray-address auto               # on a Ray cluster

Writes DIR/results.json (per-episode measures and the per-mode means) and one top-down PNG per
episode and mode (DIR/<mode>/episode_<id>.png). Results do not depend on --executor or --workers.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from sims.executor import add_executor_args
from sims.experiments.cli import add_backend_arg, run_tasks
from sims.experiments.columns import COLUMNS
from sims.localization import VO_MODES, CompassUse, LocalizationMode
from sims.world.types import Split
from vo_model.files import atomic_write

AVAILABLE_MODES = list(LocalizationMode)
DEFAULT_MODES = ["oracle", "blind", "vo", "fused"]


def _on_off(ap: argparse.ArgumentParser, flag: str, on_help: str, off_help: str) -> None:
    """`--FLAG` / `--no-FLAG`, mutually exclusive, into args.FLAG (dashes as underscores): True,
    False, or None when neither is given (the caller's default then decides)."""
    group = ap.add_mutually_exclusive_group()
    dest = flag.replace("-", "_")
    group.add_argument(f"--{flag}", dest=dest, action="store_true", default=None, help=on_help)
    group.add_argument(f"--no-{flag}", dest=dest, action="store_false", help=off_help)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="sims/run.py", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=4, help="episodes per mode (default 4)")
    ap.add_argument("--split", choices=[s.value for s in Split], default="val",
                    help="scene split the episodes come from (default val)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fixed episode list (default 0)")
    ap.add_argument("--localization", nargs="+", default=DEFAULT_MODES, metavar="MODE",
                    help=f"one or more of {', '.join(m.value for m in AVAILABLE_MODES)} "
                         f"(default: {' '.join(DEFAULT_MODES)})")
    ap.add_argument("--drop", default="", metavar="LIST",
                    help="modalities localization loses for the whole episode, comma-separated: "
                         "rgb, depth, imu, wheel (the policy's depth map is never affected)")
    ap.add_argument("--drop-at", type=int, default=0, metavar="K",
                    help="the dropped modalities fail from step K on (default 0: the whole episode)")
    ap.add_argument("--dark", default="", metavar="LIST",
                    help="image modalities that keep arriving but blank (black RGB, depth with no "
                         "return) from step --dark-at on: rgb, depth, or rgb,depth")
    ap.add_argument("--dark-at", type=int, default=0, metavar="K",
                    help="the step the --dark modalities go blank (default 0)")
    ap.add_argument("--freeze", default="", metavar="LIST",
                    help="image modalities that keep repeating their frame of step --freeze-at (a "
                         "stuck camera): rgb, depth, or rgb,depth")
    ap.add_argument("--freeze-at", type=int, default=0, metavar="K",
                    help="the step the --freeze modalities stick (default 0)")
    add_backend_arg(ap)
    ap.add_argument("--no-refine", action="store_true",
                    help="fused: fuse the VOT's increments as they are, without refining each one by "
                         "dense RGB-D alignment (the paper's VOT rows)")
    ap.add_argument("--refine-floors", choices=["auto", "none", "global", "depth_fit"], default="auto",
                    help="fused: extra covariance on each refined step (sims.localization.refined."
                         "RefineFloors): global adds the loop's floors to every step, depth_fit larger ones "
                         "where the depth residual reached its floor (the kind of alignment that is often "
                         "far off), none keeps the pair-level covariance (times the loop's factor, "
                         "sims.localization.refined.LOOP_COV_SCALE, per alignment mode). Default auto, which "
                         "is none. With the accelerometer, 30 val episodes without floors: averaged NEES in "
                         "its band on 86 %% of steps in the background with the wheels' travel (the default; "
                         "88 %% without the travel) and 80 %% inline; inline with the floors 97 %%, with the "
                         "depth-fit floors 94 %%. Without the accelerometer the inline refinement is "
                         "overconfident (57 %% in the band, 43 %% above it), the floors 97 %%, the depth-fit "
                         "floors 71 %% (results/consistency)")
    ap.add_argument("--refine-rgb-only", action="store_true",
                    help="fused: also align frame pairs without depth (depth dropped or failed) "
                         "photometrically on a floor-plane prior; by default the RGB-only VOT is fused "
                         "as it is (100 val episodes with depth dropped, with the accelerometer and no compass: S "
                         "0.84 without the alignment, 0.78 with it; results/loop_refine)")
    ap.add_argument("--refine-depth-start", action="store_true",
                    help="fused: start each RGB-D alignment from the VOT on depth alone (about 3 ms a step "
                         "less; where the alignment fails its check the VOT runs again on both "
                         "modalities); as accurate in the loop but its covariance less honest, so "
                         "off by default")
    ap.add_argument("--refine-inline", action="store_true",
                    help="fused: align each step before the policy acts (the experiment table's "
                         "fused+refine rows). By default the alignment runs in a child process while the "
                         "robot plans, moves and renders, and is fused at the next step with its own "
                         "stamps (one step late; the estimator replays it in order): the step then costs "
                         "about the plain VOT's on two cores (bench_episode 1.44x the oracle episode "
                         "against 2.15x), with the same navigation on 100 val episodes")
    _on_off(ap, "refine-travel",
            on_help="fused: give the alignment of each FORWARD step without a collision the length of "
                    "the translation the wheels measured, which passes a correction the VOT's start is "
                    "too far from and picks among a striped wall's sideways aliases (the default with "
                    "the refinement: test pairs FORWARD 0.21 cm against 0.26, mean of dx, dy; in the "
                    "background, 30 val episodes, averaged NEES in its band on 86 %% of steps against "
                    "88 %%, 2 sigma 0.91 / 0.95 / 0.96 against 0.91 / 0.95 / 0.96 (the previous release: "
                    "87 against 73 %%); S 1.00 against 0.99 on 100 val episodes, 1.00 "
                    "either way with RGB dropped; results/refine, results/consistency, "
                    "results/loop_refine)",
            off_help="fused: align without the wheels' travel (the experiment table's rows without +travel)")
    ap.add_argument("--compass", choices=[u.value for u in CompassUse], default=CompassUse.NO_DEPTH.value,
                    help="fused with the refinement: when to fuse the Manhattan-world compass (vo_model.manhattan), "
                         "the heading modulo 90 degrees that the straight edges of an RGB frame give in a "
                         "scene built on two orthogonal axes, as these are: no_depth (the default) on the "
                         "steps without depth, always, or off (README, \"The Manhattan-world compass\")")
    _on_off(ap, "accel",
            on_help="wheel_imu and fused: fuse the accelerometer, with a zero-velocity update at "
                    "every action boundary (the default, with the base's calibrated scale prior: S "
                    "0.22 -> 0.75 for wheel_imu and 0.80 -> 0.90 for fused --no-refine on the 100 val "
                    "episodes; fused with the refinement, inline, 0.99 -> 1.00, goal error 0.08 -> 0.04 m; "
                    "the other modes ignore it)",
            off_help="wheel_imu and fused: gyro and wheels only (the paper's rows)")
    ap.add_argument("--checkpoint", default=None, metavar="PATH",
                    help="VOT checkpoint for vo and fused (default: the one shipped in vo_model/weights)")
    add_executor_args(ap, "episode")
    ap.add_argument("--max-steps", type=int, default=500, help="step limit per episode (default 500)")
    ap.add_argument("--out", default="runs/latest", help="output folder (default runs/latest)")
    ap.add_argument("--no-plots", action="store_true", help="skip the per-episode PNGs")
    return ap


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from sims.experiments.cli import check_episode_args, require_checkpoint
    from sims.experiments.runner import Modality, parse_drop

    ap = build_parser()
    args = ap.parse_args(argv)
    check_episode_args(ap, args)
    modes = []
    for name in args.localization:
        try:
            mode = LocalizationMode(name)
        except ValueError:
            ap.error(f"--localization: unknown mode {name!r}; choose from "
                     f"{', '.join(m.value for m in AVAILABLE_MODES)}")
        if mode not in modes:
            modes.append(mode)
    args.modes = modes
    if args.drop_at < 0:
        ap.error("--drop-at must be >= 0")
    if args.refine_floors not in ("auto", "none") and (args.no_refine or LocalizationMode.FUSED not in modes):
        ap.error("--refine-floors needs fused among --localization, with the refinement (no --no-refine)")
    if args.refine_rgb_only and (args.no_refine or LocalizationMode.FUSED not in modes):
        ap.error("--refine-rgb-only needs fused among --localization, with the refinement (no --no-refine)")
    if args.refine_depth_start and (args.no_refine or LocalizationMode.FUSED not in modes):
        ap.error("--refine-depth-start needs fused among --localization, with the refinement (no --no-refine)")
    if args.refine_travel is True and (args.no_refine or LocalizationMode.FUSED not in modes):
        ap.error("--refine-travel needs fused among --localization, with the refinement (no --no-refine)")
    if args.refine_inline and (args.no_refine or LocalizationMode.FUSED not in modes):
        ap.error("--refine-inline needs fused among --localization, with the refinement (no --no-refine)")
    if args.compass == CompassUse.ALWAYS.value and LocalizationMode.FUSED not in modes:
        ap.error("--compass always needs fused among --localization")
    if any(m in VO_MODES for m in modes):
        require_checkpoint(ap, "--checkpoint", args.checkpoint)
    try:
        args.drop_set = parse_drop(args.drop)
    except ValueError as e:
        ap.error(f"--{e}")
    for flag in ("dark", "freeze"):
        if getattr(args, f"{flag}_at") < 0:
            ap.error(f"--{flag}-at must be >= 0")
        try:
            chosen = parse_drop(getattr(args, flag))
        except ValueError as e:
            ap.error(f"--{flag}: {str(e).split(': ', 1)[1]}")
        if chosen - {Modality.RGB, Modality.DEPTH}:
            ap.error(f"--{flag}: only image modalities (rgb, depth) can {'go dark' if flag == 'dark' else 'freeze'}")
        setattr(args, f"{flag}_set", chosen)
    return args


def format_table(summary: dict[str, dict[str, float]]) -> str:
    head = "| mode | episodes | " + " | ".join(c for _, c in COLUMNS) + " |"
    sep = "|---|---:|" + "---:|" * len(COLUMNS)
    lines = [head, sep]
    for mode, row in summary.items():
        cells = " | ".join(f"{row[k]:.3f}" if k != "collisions" else f"{row[k]:.1f}" for k, _ in COLUMNS)
        lines.append(f"| {mode} | {int(row['episodes'])} | {cells} |")
    return "\n".join(lines)


def summarize(results) -> dict[str, dict[str, float]]:
    from sims.nav.measures import aggregate

    out: dict[str, dict[str, float]] = {}
    for mode in dict.fromkeys(r.mode for r in results):
        rows = [r for r in results if r.mode == mode]
        agg = aggregate([r.metrics for r in rows])
        agg["ate"] = float(sum(r.ate for r in rows) / len(rows))
        agg["goal_error"] = float(sum(r.goal_error for r in rows) / len(rows))
        out[mode] = agg
    return out


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from sims.world.config import SimConfig
    from sims.nav.episodes import episode_list
    from sims.experiments.faults import Faults
    from sims.experiments.runner import EpisodeTask
    from sims.localization import LocalizerSpec
    from sims.world.scene import scene_geometry

    episodes = episode_list(Split(args.split), args.episodes, seed=args.seed)
    config = SimConfig()
    faults = Faults(args.drop_set, args.drop_at, args.dark_set, args.dark_at, args.freeze_set, args.freeze_at)
    inertial = (LocalizationMode.WHEEL_IMU, LocalizationMode.FUSED)

    def uses_accel(mode: LocalizationMode) -> bool:
        if mode not in inertial:
            return False
        if args.accel is not None:
            return args.accel
        # On by default: --accel's help has the figures that decided it.
        return True

    def floors(mode: LocalizationMode) -> str:
        # auto is none (README, "Fused with the geometric refinement"): with the accelerometer, in
        # the background and with the wheels' travel, the refined steps' own covariance is honest in
        # the loop; --refine-floors' help has the figures.
        if mode is not LocalizationMode.FUSED or args.no_refine or args.refine_floors == "auto":
            return "none"
        return args.refine_floors

    tasks = [EpisodeTask(ep, LocalizerSpec(mode, args.backend, args.checkpoint, not args.no_refine,
                                           accel=uses_accel(mode),
                                           refine_floors=floors(mode),
                                           refine_rgb_only=args.refine_rgb_only and mode is LocalizationMode.FUSED,
                                           refine_depth_start=args.refine_depth_start and mode is LocalizationMode.FUSED,
                                           refine_background=(not args.refine_inline and not args.no_refine
                                                              and mode is LocalizationMode.FUSED),
                                           refine_travel=(args.refine_travel is not False and not args.no_refine
                                                          and mode is LocalizationMode.FUSED),
                                           compass=args.compass if mode is LocalizationMode.FUSED else CompassUse.OFF),
                         faults, config, max_steps=args.max_steps)
             for mode in args.modes for ep in episodes]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    results = run_tasks(tasks, args)
    summary = summarize(results)
    report = {"split": args.split, "seed": args.seed, "episodes": args.episodes,
              "drop": sorted(m.value for m in args.drop_set), "drop_at": args.drop_at,
              "dark": sorted(m.value for m in args.dark_set), "dark_at": args.dark_at,
              "freeze": sorted(m.value for m in args.freeze_set), "freeze_at": args.freeze_at, "backend": args.backend,
              "max_steps": args.max_steps, "summary": summary, "episodes_detail": [r.summary() for r in results],
              "wall_time_s": time.perf_counter() - start}
    atomic_write(out / "results.json", json.dumps(report, indent=2))
    if not args.no_plots:
        from sims.experiments.plots import plot_episode

        for r in results:
            (out / r.mode).mkdir(exist_ok=True)
            plot_episode(out / r.mode / f"episode_{r.episode_id:04d}.png", scene_geometry(r.scene_seed)[1], r)
    drop = f", drop {args.drop} from step {args.drop_at}" if args.drop_set else ""
    drop += f", {args.dark} dark from step {args.dark_at}" if args.dark_set else ""
    drop += f", {args.freeze} frozen from step {args.freeze_at}" if args.freeze_set else ""
    print(f"\n{args.episodes} {args.split} episodes (seed {args.seed}{drop}), {report['wall_time_s']:.0f} s\n")
    print(format_table(summary))
    print(f"\nwrote {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

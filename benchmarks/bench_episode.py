"""End-to-end cost of VO in the loop: one full 500-step episode with the shipped VOT and the EKF,
with each VOT increment refined by dense RGB-D alignment and the accelerometer fused
(`fused+refine+accel`, aligned before the policy acts; `+bg`: the alignment in a child process while
the robot acts, fused one step late, `refine_background`; `+travel`: each FORWARD alignment given
the wheels' travel as well, `refine_travel`, what `sims/run.py` runs; `+dstart`: the
alignment started from the VOT on depth alone, `refine_depth_start`), with the refinement alone (`fused+refine`) and
without (`fused`), and with the raw VOT (`vo`), and with depth dropped with and without the
Manhattan-world compass (`-depth`; the RGB-only pairs are not aligned, the compass reads every
frame), against the same episode with oracle localization, all in the same run.

Run: python benchmarks/bench_episode.py [--repeats N] [--steps N] [--threads N] [--modes M ...]

Every mode runs the same val episode for exactly `--steps` steps: the policy's stop distance is
set to 1 um so that no mode stops early, and each step renders, applies the noise models, plans and
localizes as in `sims/run.py`. Modes take turns within each repeat; the figure per mode is the
median wall time over the repeats, and the ratio is taken per repeat against that repeat's oracle
run, then its median, so a load that changes during the run affects baseline and candidates alike.
The VOT runs on one torch thread (as each worker process of `sims/run.py` does) unless
`--threads` says otherwise.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, os.fspath(Path(__file__).resolve().parents[1]))

from sims.world.config import SimConfig
from sims.world.env import PointNavEnv
from sims.nav.episodes import episode_list
from sims.experiments.faults import NO_FAULTS, Faults, Modality
from sims.experiments.runner import run_episode
from sims.localization import LocalizationMode, LocalizerSpec
from sims.nav.policy import PolicyConfig

NO_DEPTH = Faults(drop=frozenset({Modality.DEPTH}))
# name -> (localizer, the inputs localization loses)
MODES = {"oracle": (LocalizerSpec(LocalizationMode.ORACLE), NO_FAULTS),
         "fused+refine+accel": (LocalizerSpec(LocalizationMode.FUSED, accel=True), NO_FAULTS),
         "fused+refine+accel+bg": (LocalizerSpec(LocalizationMode.FUSED, accel=True, refine_background=True),
                                   NO_FAULTS),
         "fused+refine+accel+bg+travel": (LocalizerSpec(LocalizationMode.FUSED, accel=True, refine_background=True,
                                                        refine_travel=True), NO_FAULTS),  # sims/run.py's fused
         "fused+refine+accel+dstart": (LocalizerSpec(LocalizationMode.FUSED, accel=True, refine_depth_start=True),
                                       NO_FAULTS),
         "fused+refine": (LocalizerSpec(LocalizationMode.FUSED), NO_FAULTS),
         "fused": (LocalizerSpec(LocalizationMode.FUSED, refine=False), NO_FAULTS),
         "vo": (LocalizerSpec(LocalizationMode.VO), NO_FAULTS),
         # depth dropped: what sims/run.py's fused runs then (the compass on every step), and without it
         "fused+accel+compass -depth": (LocalizerSpec(LocalizationMode.FUSED, accel=True), NO_DEPTH),
         "fused+accel -depth": (LocalizerSpec(LocalizationMode.FUSED, accel=True, compass=False), NO_DEPTH)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="runs per mode (default 3)")
    ap.add_argument("--steps", type=int, default=500, help="steps per episode (default 500)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the VOT (default 1)")
    ap.add_argument("--modes", nargs="+", choices=[m for m in MODES if m != "oracle"], metavar="MODE",
                    help="the modes to time against the oracle episode (default: all of "
                         + ", ".join(m for m in MODES if m != "oracle") + ")")
    args = ap.parse_args(argv)
    if args.repeats < 1 or not 1 <= args.steps <= 500:
        ap.error("--repeats must be >= 1 and --steps in 1..500")
    modes = {name: MODES[name] for name in MODES if name == "oracle" or args.modes is None or name in args.modes}
    import torch

    from sims.localization import cached_front_end

    cached_front_end(None)  # load the VOT before timing
    torch.set_num_threads(args.threads)
    env = PointNavEnv(SimConfig())
    episode = episode_list("val", 1, seed=0)[0]
    never_stop = PolicyConfig(stop_distance=1e-6)
    times: dict[str, list[float]] = {m: [] for m in modes}
    ratios: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(args.repeats):
        this: dict[str, float] = {}
        for name, (spec, faults) in modes.items():
            t0 = time.perf_counter()
            result = run_episode(env, episode, spec, faults, max_steps=args.steps, policy_config=never_stop)
            this[name] = time.perf_counter() - t0
            steps = len(result.true_path) - 1
            if steps != args.steps:
                raise RuntimeError(f"{name} ran {steps} steps, not {args.steps}")
        for name in modes:
            times[name].append(this[name])
            ratios[name].append(this[name] / this["oracle"])
    env.close()
    print(f"{args.steps}-step val episode {episode.episode_id} (scene {episode.scene_seed}), "
          f"{args.repeats} repeats, VOT on {args.threads} torch thread(s); medians")
    print(f"{'mode':28s} {'wall s':>8s} {'ms/step':>8s} {'x oracle':>9s}")
    for name in modes:
        t = statistics.median(times[name])
        print(f"{name:28s} {t:8.2f} {1e3 * t / args.steps:8.2f} {statistics.median(ratios[name]):9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

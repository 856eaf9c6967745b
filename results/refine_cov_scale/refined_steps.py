"""The refined steps of the default localizer in the loop, against the truth: per alignment mode
and action, the median and mean of e^2 / sigma^2 per axis (x, y in the body frame at t0, yaw) and
the share within 2 sigma, at a given variance factor (`LocalizerSpec.refine_cov_scale`).

    python results/refine_cov_scale/refined_steps.py [--factor 1.0] [--episodes 20] [--workers 2]

Train episodes, seed 1 (the first of the list `python -m sims.experiments.refine_cov_scale` fits
on). The figures behind the comment on `sims.localization.refined.LOOP_COV_SCALE`.
"""

from __future__ import annotations

import argparse

import numpy as np


def _f3(values) -> str:
    return " / ".join(f"{x:.3f}" for x in values)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--factor", type=float, default=1.0, help="variance factor (default 1.0: pair-level)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    from sims.executor import run_unordered
    from sims.experiments.refine_floors import refined_errors
    from sims.experiments.runner import EpisodeTask, run_task
    from sims.localization import LocalizationMode, LocalizerSpec
    from sims.nav.episodes import episode_list
    from sims.world.config import SimConfig
    from sims.world.types import Action, Split

    spec = LocalizerSpec(LocalizationMode.FUSED, refine=True, accel=True, refine_background=True,
                         refine_travel=True, refine_cov_scale=args.factor)
    episodes = episode_list(Split.TRAIN, args.episodes, seed=1)
    tasks = [EpisodeTask(ep, spec, sim_config=SimConfig()) for ep in episodes]
    results = [None] * len(tasks)
    for i, r in run_unordered(run_task, tasks, workers=args.workers):
        results[i] = r
    actions = {}
    for r in results:
        for a, mode, *_ in r.refined:
            actions.setdefault(mode, []).append(a)
    print(f"{args.episodes} train episodes (seed 1), factor {args.factor:g}: per mode and action, steps; "
          "median e^2/var x / y / yaw; mean e^2/var; share within 2 sigma")
    for mode, (err, var, _) in refined_errors(results).items():
        acts = np.array(actions[mode])  # refined_errors keeps each mode's steps in episode order
        for a in sorted(set(acts.tolist())):
            z = err[acts == a] ** 2 / var[acts == a]
            print(f"{mode:5s} {Action(a).name:8s} {len(z):5d}  median {_f3(np.median(z, 0))}  mean "
                  f"{_f3(z.mean(0))}  2 sigma {_f3((z <= 4.0).mean(0))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

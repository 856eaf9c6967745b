"""Run chosen episodes of a sims.experiments table again with the current code, with the planner's
bump recovery (`PolicyConfig.forget_bumps`) on or off, and print each episode's outcome beside
the one a table's log holds for it.

    python results/planner_recovery/rescue.py --log results/loop_refine/episodes.jsonl \
        --rows "fused+refine+accel (inv)" --ids 24 --json results/planner_recovery/val.jsonl

The split, episode-list seed, episode count and step limit come from the log's settings line;
rows are named as in the table (`sims.experiments.table.default_rows`)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from sims.executor import run_unordered
from sims.experiments.faults import Faults
from sims.experiments.provenance import code_fingerprint
from sims.experiments.runner import EpisodeTask, run_task
from sims.experiments.table import MODELS, default_rows
from sims.nav.episodes import episode_list
from sims.nav.policy import PolicyConfig
from sims.world.config import SimConfig
from sims.world.types import Split
from vo_model.checkpoint import shipped_checkpoint


def _last_records(log: Path) -> tuple[dict, dict]:
    lines = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    last = {(r["row"], r["episode_id"]): r for r in lines[1:]}
    return lines[0]["settings"], last


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", required=True, type=Path, help="a sims.experiments episodes.jsonl")
    ap.add_argument("--rows", nargs="+", required=True, help="row names as in the table")
    ap.add_argument("--ids", nargs="+", type=int, required=True, help="episode ids of the list")
    ap.add_argument("--no-forget-bumps", action="store_true", help="the planner without the recovery")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", type=Path, help="append each record here (JSON lines)")
    args = ap.parse_args(argv)

    settings, last = _last_records(args.log)
    rows = {r.name: r for r in default_rows()}
    unknown = [name for name in args.rows if name not in rows]
    if unknown:
        ap.error(f"--rows: unknown {unknown}; known: {sorted(rows)}")
    episodes = {ep.episode_id: ep for ep in episode_list(Split(settings["split"]), settings["episodes"],
                                                         seed=settings["seed"])}
    missing = [i for i in args.ids if i not in episodes]
    if missing:
        ap.error(f"--ids: not in the log's episode list: {missing}")
    policy = PolicyConfig(forget_bumps=not args.no_forget_bumps)
    todo = []
    for name in args.rows:
        row = rows[name]
        spec = row.spec(settings["backend"], str(shipped_checkpoint(MODELS[row.model])) if row.model else None)
        for i in args.ids:
            todo.append((name, EpisodeTask(episodes[i], spec, Faults(drop=row.drop), SimConfig(),
                                           policy_config=policy, max_steps=settings["max_steps"])))
    out = open(args.json, "a") if args.json else None
    for k, result in run_unordered(run_task, [t for _, t in todo], workers=args.workers):
        name, task = todo[k]
        rec = {"row": name, **result.summary(), "forget_bumps": policy.forget_bumps,
               "code": code_fingerprint(), "settings": settings}
        before = last.get((name, task.episode.episode_id))
        was = "-" if before is None else (f"S {before['success']:.0f} d_g {before['distance_to_goal']:.2f} "
                                          f"steps {before['num_steps']} (code {before['provenance']['code']})")
        print(f"{name} | ep {task.episode.episode_id} | now S {rec['success']:.0f} d_g "
              f"{rec['distance_to_goal']:.2f} steps {rec['num_steps']} | logged {was}", flush=True)
        if out:
            out.write(json.dumps(rec) + "\n")
            out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())

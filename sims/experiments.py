"""The modality-drop experiment of the paper's Table 1, in this world.

    python -m sims.experiments --episodes 100 --workers 2
    python -m sims.experiments --episodes 1000 --executor ray --ray-address auto   # a Ray cluster

runs every row (a localization mode, the modalities it loses, the VOT checkpoint) on one fixed list
of episodes and writes OUT/table.md (the Markdown table the README includes), OUT/table.json
(per-row means and the settings) and OUT/episodes.jsonl (one line per finished episode). The JSONL
file is also the resume point: an interrupted run started again with the same settings skips the
episodes it already has, so nothing finished is lost. `--readme README.md` rewrites the part of the
README between the experiment-table markers with the new table.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from sims.cli import add_backend_arg, add_executor_args, check_episode_args, require_checkpoint
from sims.localization import LocalizationMode
from sims.runner import Modality
from sims.types import Split

__all__ = ["ExperimentRow", "default_rows", "row_summaries", "format_markdown", "splice_readme", "main"]

README_BEGIN = "<!-- experiments:begin (written by python -m sims.experiments --readme) -->"
README_END = "<!-- experiments:end -->"

# Column key in the per-row summary -> header.
COLUMNS = (("success", "S"), ("spl", "SPL"), ("soft_spl", "SoftSPL"), ("distance_to_goal", "d_g m"),
           ("ate", "ATE m"), ("goal_error", "goal err m"))


@dataclass(frozen=True)
class ExperimentRow:
    """One row: `mode` with `drop` (modalities localization never gets) and, for VO and FUSED,
    the VOT checkpoint named `model` ("inv" or "noinv"; "" for the other modes)."""

    mode: LocalizationMode
    drop: frozenset[Modality] = frozenset()
    model: str = ""

    @property
    def name(self) -> str:
        parts = [self.mode.value]
        if self.model:
            parts.append(f"({self.model})")
        if self.drop:
            parts.append("- " + "+".join(sorted(m.value for m in self.drop)))
        return " ".join(parts)


VISION_DROPS = (frozenset(), frozenset({Modality.RGB}), frozenset({Modality.DEPTH}))


def default_rows(models: tuple[str, ...] = ("inv", "noinv")) -> list[ExperimentRow]:
    """oracle, blind, wheel_imu, then vo and fused x {nothing, RGB, depth dropped} per model.

    Fused with all vision dropped is not a separate row: it is wheel_imu (the tests check that
    the two give identical estimates)."""
    rows = [ExperimentRow(LocalizationMode.ORACLE), ExperimentRow(LocalizationMode.BLIND),
            ExperimentRow(LocalizationMode.WHEEL_IMU)]
    for model in models:
        for mode in (LocalizationMode.VO, LocalizationMode.FUSED):
            rows.extend(ExperimentRow(mode, drop, model) for drop in VISION_DROPS)
    return rows


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def _settings(args: argparse.Namespace, checkpoints: dict[str, Path]) -> dict:
    """Everything that decides an episode's result; a resumed run must match it."""
    from vo_model.checkpoint import checkpoint_paths

    return {"split": args.split, "seed": args.seed, "episodes": args.episodes, "max_steps": args.max_steps,
            "backend": args.backend,
            "checkpoints": {k: _file_digest(checkpoint_paths(p)[0]) for k, p in sorted(checkpoints.items())}}


def _load_done(path: Path, settings: dict) -> dict[tuple[str, int], dict]:
    """Finished episodes of a previous run with the same settings (keyed by row name, episode id).
    A run with other settings is refused rather than mixed in."""
    done: dict[tuple[str, int], dict] = {}
    if not path.is_file():
        return done
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        # An interruption cut the last line short: drop it so that appends start on a new line.
        raw = raw[:raw.rfind(b"\n") + 1]
        with open(path, "r+b") as f:
            f.truncate(len(raw))
    lines = raw.decode().splitlines()
    for i, line in enumerate(lines):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            raise ValueError(f"{path}: line {i + 1} is not JSON; delete the file to start over") from None
        if i == 0:
            if rec.get("settings") != settings:
                raise ValueError(f"{path} holds a run with other settings ({rec.get('settings')}); "
                                 f"use another --out or delete it")
            continue
        done[(rec["row"], int(rec["episode_id"]))] = rec
    return done


def _task(args_tuple: tuple) -> tuple[str, dict]:
    """(row name, run_task's task) -> (row name, the episode's summary): the unit each worker or
    Ray task runs."""
    from sims.runner import run_task

    row_name, task = args_tuple
    result = run_task(task)
    return row_name, result.summary()


def row_summaries(rows: list[ExperimentRow], records: dict[tuple[str, int], dict],
                  episode_ids: list[int]) -> list[dict]:
    """Per-row means over `episode_ids` (rows missing an episode are marked incomplete)."""
    out = []
    for row in rows:
        recs = [records[(row.name, e)] for e in episode_ids if (row.name, e) in records]
        summary = {"row": row.name, "mode": row.mode.value, "drop": sorted(m.value for m in row.drop),
                   "model": row.model, "episodes": len(recs), "complete": len(recs) == len(episode_ids)}
        for key, _ in COLUMNS:
            summary[key] = float(sum(r[key] for r in recs) / len(recs)) if recs else float("nan")
        out.append(summary)
    return out


def format_markdown(summaries: list[dict], settings: dict) -> str:
    """The table, with a line saying what it was measured on."""
    head = "| row | episodes | " + " | ".join(h for _, h in COLUMNS) + " |"
    lines = [f"{settings['episodes']} fixed {settings['split']} episodes (seed {settings['seed']}), "
             f"at most {settings['max_steps']} steps, fusion backend {settings['backend']}; "
             f"`inv`: the shipped VOT trained with modality invariance, `noinv`: the same model trained "
             f"on RGB+depth only; `- rgb` / `- depth`: the modality localization never gets "
             f"(the policy's depth map keeps it). fused with all vision gone is wheel_imu.", "",
             head, "|---|---:|" + "---:|" * len(COLUMNS)]
    for s in summaries:
        cells = " | ".join(f"{s[k]:.3f}" if k in ("success", "spl", "soft_spl") else f"{s[k]:.2f}" for k, _ in COLUMNS)
        mark = "" if s["complete"] else " (incomplete)"
        lines.append(f"| {s['row']}{mark} | {s['episodes']} | {cells} |")
    return "\n".join(lines) + "\n"


def splice_readme(readme: Path, table: str) -> None:
    """Replace the text between the experiment markers of `readme` with `table`."""
    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise ValueError(f"{readme} has no experiment markers ({README_BEGIN!r} ... {README_END!r})")
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    tmp = readme.with_name(readme.name + ".tmp")
    tmp.write_text(head + README_BEGIN + "\n" + table + README_END + tail)
    os.replace(tmp, readme)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m sims.experiments", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run the modality-drop experiment (oracle, blind, wheel_imu, and vo / fused with "
                    "nothing, RGB or depth dropped, for the VOT with and without invariance "
                    "training) on a fixed episode list and write a Markdown table and a JSON.",
        epilog="Examples:\n"
               "  python -m sims.experiments --episodes 100 --workers 2 --readme README.md\n"
               "  python -m sims.experiments --episodes 2 --rows oracle 'fused (inv)' --out runs/try\n\n"
               "Interrupted runs resume from OUT/episodes.jsonl when started again with the same "
               "settings.")
    ap.add_argument("--episodes", type=int, default=100, help="episodes per row (default 100)")
    ap.add_argument("--split", choices=[s.value for s in Split], default="val", help="scene split (default val)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fixed episode list (default 0)")
    ap.add_argument("--checkpoint", default=None,
                    help="VOT trained with modality invariance ('inv'; default: the shipped one)")
    ap.add_argument("--noinv-checkpoint", default=None,
                    help="VOT trained without it ('noinv'; default: the shipped comparison model); "
                         "'none' leaves its rows out")
    ap.add_argument("--rows", nargs="+", metavar="ROW", default=None,
                    help="only these rows, by name as in the table (default: all)")
    add_backend_arg(ap)
    ap.add_argument("--max-steps", type=int, default=500, help="step limit per episode (default 500)")
    add_executor_args(ap, "episode")
    ap.add_argument("--out", default="results/experiments", help="output folder (default results/experiments)")
    ap.add_argument("--readme", default=None, metavar="PATH",
                    help="also write the table into this README between its experiment markers")
    ap.add_argument("--no-run", action="store_true",
                    help="run nothing: write the table from the episodes OUT/episodes.jsonl already "
                         "holds (rows still missing episodes are marked incomplete)")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    check_episode_args(ap, args)
    checkpoints = {"inv": require_checkpoint(ap, "--checkpoint", args.checkpoint)}
    if args.noinv_checkpoint != "none":
        checkpoints["noinv"] = require_checkpoint(ap, "--noinv-checkpoint", args.noinv_checkpoint,
                                                  shipped="vot_tiny_noinv")
    rows = default_rows(tuple(checkpoints))
    if args.rows:
        names = {r.name: r for r in rows}
        unknown = [n for n in args.rows if n not in names]
        if unknown:
            ap.error(f"--rows: unknown {unknown}; choose from {list(names)}")
        rows = [names[n] for n in args.rows]
    readme = Path(args.readme) if args.readme else None
    if readme is not None and not readme.is_file():
        ap.error(f"--readme: no file {readme}")

    from tqdm import tqdm

    from sims.config import SimConfig
    from sims.episodes import episode_list
    from sims.executor import run_unordered

    settings = _settings(args, checkpoints)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "episodes.jsonl"
    try:
        done = _load_done(log_path, settings)
    except ValueError as e:
        ap.error(str(e))
    episodes = episode_list(Split(args.split), args.episodes, seed=args.seed)
    config = SimConfig()
    todo = []
    # Episode-major order: a run cut short leaves every row with about the same episodes.
    for ep in episodes:
        for row in rows:
            if (row.name, ep.episode_id) not in done and not args.no_run:
                options = {"backend": args.backend,
                           "checkpoint": str(checkpoints[row.model]) if row.model else None}
                todo.append((row.name, (ep, row.mode, row.drop, config, None, args.max_steps, options)))
    if not log_path.is_file() or log_path.stat().st_size == 0:
        log_path.write_text(json.dumps({"settings": settings}) + "\n")
    start = time.perf_counter()
    bar = tqdm(total=len(todo), desc="episodes", unit="ep", file=sys.stderr)
    with open(log_path, "a") as log:
        def record(row_name: str, summary: dict) -> None:
            rec = {"row": row_name, **summary}
            done[(row_name, int(summary["episode_id"]))] = rec
            log.write(json.dumps(rec) + "\n")
            log.flush()
            os.fsync(log.fileno())
            bar.update()

        if todo:
            for _, (row_name, summary) in run_unordered(_task, todo, args.executor, args.workers,
                                                        args.ray_address):
                record(row_name, summary)
    bar.close()
    ids = [ep.episode_id for ep in episodes]
    summaries = row_summaries(rows, done, ids)
    table = format_markdown(summaries, settings)
    report = {"settings": settings, "rows": summaries, "wall_time_s_this_run": time.perf_counter() - start}
    for name, text in (("table.json", json.dumps(report, indent=2) + "\n"), ("table.md", table)):
        tmp = out / (name + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, out / name)
    if readme is not None:
        splice_readme(readme, table)
    print("\n" + table)
    print(f"wrote {out / 'table.md'} and {out / 'table.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

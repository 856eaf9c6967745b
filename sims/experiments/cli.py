"""Arguments and checks shared by `sims/run.py` and `python -m sims.experiments` (the executor's
own arguments are in `sims.executor`): each failure is an argparse error (exit status 2) that names the flag."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sims.executor import add_executor_args, check_executor_args
from sims.localization.factory import FUSION_BACKENDS
from sims.nav.measures import MAX_EPISODE_STEPS

__all__ = ["add_backend_arg", "add_fit_args", "check_episode_args", "fusion_backend", "parse_fit_args",
           "require_checkpoint", "run_fit_episodes", "run_tasks", "write_readme_section", "write_report"]


def fusion_backend(text: str) -> str:
    """argparse type of --backend (the fusion backend), which points a user who meant the
    executor of the episodes to --executor."""
    if text in FUSION_BACKENDS:
        return text
    hint = " (where the episodes run is --executor local|ray)" if text in ("local", "ray") else ""
    raise argparse.ArgumentTypeError(f"invalid fusion backend {text!r}: choose from "
                                     f"{', '.join(FUSION_BACKENDS)}{hint}")


def add_backend_arg(ap: argparse.ArgumentParser) -> None:
    """--backend: the fusion backend of the wheel_imu and fused modes."""
    ap.add_argument("--backend", type=fusion_backend, default="ekf", metavar="{" + ",".join(FUSION_BACKENDS) + "}",
                    help="fusion backend of wheel_imu and fused (default ekf)")


def add_fit_args(ap: argparse.ArgumentParser, episodes: int = 40) -> None:
    """The episode list of a command that fits a constant on episodes (fit on train, check on val):
    --episodes, --split, --seed, --max-steps, --checkpoint, the executor's arguments and --out."""
    from sims.world.types import Split

    ap.add_argument("--episodes", type=int, default=episodes, help=f"episodes (default {episodes})")
    ap.add_argument("--split", choices=[s.value for s in Split], default="train",
                    help="episode split (default train: fit here, check on val)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the episode list (default 1)")
    ap.add_argument("--max-steps", type=int, default=MAX_EPISODE_STEPS,
                    help=f"step limit per episode (default {MAX_EPISODE_STEPS})")
    ap.add_argument("--checkpoint", default=None, metavar="PATH", help="VOT checkpoint (default: shipped)")
    add_executor_args(ap, "episode")
    ap.add_argument("--out", default=None, help="JSON file to write (default: print only)")


def parse_fit_args(ap: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """`argv` parsed by `ap` (built with `add_fit_args`), the episode arguments checked and the
    VOT checkpoint required (each failure an argparse error)."""
    args = ap.parse_args(argv)
    check_episode_args(ap, args)
    require_checkpoint(ap, "--checkpoint", args.checkpoint)
    return args


def run_tasks(tasks: list, args: argparse.Namespace) -> list:
    """`sims.experiments.runner.EpisodeTask`s run where --executor says, with a progress bar;
    their EpisodeResults in task order."""
    from tqdm import tqdm

    from sims.executor import run_unordered
    from sims.experiments.runner import run_task

    results: list = [None] * len(tasks)
    bar = tqdm(total=len(tasks), desc="episodes", unit="ep", file=sys.stderr)
    for i, r in run_unordered(run_task, tasks, args.executor, args.workers, args.ray_address):
        results[i] = r
        bar.update()
    bar.close()
    return results


def run_fit_episodes(args: argparse.Namespace, spec, faults=None) -> list:
    """The episodes `add_fit_args` named (--split, --episodes, --seed, --max-steps), each run with
    localizer `spec` under `faults` (None: none) in the default world; their EpisodeResults in
    list order."""
    from sims.experiments.faults import NO_FAULTS
    from sims.experiments.runner import EpisodeTask
    from sims.nav.episodes import episode_list
    from sims.world.config import SimConfig
    from sims.world.types import Split

    faults = NO_FAULTS if faults is None else faults
    episodes = episode_list(Split(args.split), args.episodes, seed=args.seed)
    return run_tasks([EpisodeTask(ep, spec, faults, SimConfig(), max_steps=args.max_steps) for ep in episodes], args)


def write_report(out: str | Path | None, report: dict) -> None:
    """`report` as indented JSON at `out` (written whole or not at all), when given."""
    if not out:
        return
    import json

    from vo_model.files import atomic_write

    Path(out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(Path(out), json.dumps(report, indent=1) + "\n")
    print(f"wrote {out}")


def check_episode_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--episodes >= 1, --max-steps within Habitat's limit, and the executor arguments."""
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    check_executor_args(ap, args)
    if not 1 <= args.max_steps <= MAX_EPISODE_STEPS:
        ap.error(f"--max-steps must be in 1..{MAX_EPISODE_STEPS} (Habitat's limit is {MAX_EPISODE_STEPS})")


def require_checkpoint(ap: argparse.ArgumentParser, flag: str, path: str | Path | None,
                       shipped: str = "vot_tiny") -> Path:
    """The VOT checkpoint `path` (None: the shipped one named `shipped`), which must exist."""
    try:
        from vo_model.checkpoint import checkpoint_paths, shipped_checkpoint
    except ImportError:
        ap.error("the VO modes need the VO model: pip install '.[vo]'")
    path = Path(path) if path else shipped_checkpoint(shipped)
    tensors, sidecar = checkpoint_paths(path)
    if not (tensors.is_file() and sidecar.is_file()):
        ap.error(f"{flag}: no VOT checkpoint at {tensors} (+ {sidecar.name})")
    return path


def write_readme_section(ap: argparse.ArgumentParser, readme: str | Path, text: str, begin: str,
                         end: str) -> None:
    """Write `text` between the markers `begin` and `end` of the README `readme`; a missing file or
    missing markers are an argparse error on --readme."""
    from sims.experiments.table import splice_readme

    path = Path(readme)
    if not path.is_file():
        ap.error(f"--readme: no file {path}")
    try:
        splice_readme(path, text, begin, end)
    except ValueError as e:
        ap.error(f"--readme: {e}")

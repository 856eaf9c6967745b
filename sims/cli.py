"""Arguments and checks shared by `sims/run.py`, `python -m sims.experiments` and
`python -m sims.collect`: each failure is an argparse error (exit status 2) that names the flag."""

from __future__ import annotations

import argparse
from pathlib import Path

from sims.executor import Executor, ExecutorUnavailable, import_ray
from sims.measures import MAX_EPISODE_STEPS

__all__ = ["FUSION_BACKENDS", "add_backend_arg", "add_executor_args", "check_episode_args",
           "check_executor_args", "fusion_backend", "require_checkpoint"]

FUSION_BACKENDS = ("ekf", "isam2", "fixed_lag")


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


def add_executor_args(ap: argparse.ArgumentParser, unit: str) -> None:
    """--executor, --ray-address and --workers; `unit` names what one task is (episode, shard)."""
    ap.add_argument("--executor", choices=[e.value for e in Executor], default=Executor.LOCAL.value,
                    help=f"where the {unit}s run: 'local' (this machine, --workers processes) or "
                         f"'ray' (Ray tasks, one per {unit}; needs the distributed extra: "
                         "pip install '.[distributed]'). Results do not depend on it (default local)")
    ap.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="with --executor ray: the cluster to join, e.g. 'auto' on a node of a "
                         "cluster started with `ray start`, or HEAD_IP:6379 (default: "
                         "$RAY_ADDRESS, else a local Ray instance)")
    ap.add_argument("--workers", type=int, default=None,
                    help=f"local: processes (default 1); ray: the most {unit}s in flight at once "
                         "(default: every CPU of the Ray instance)")


def check_executor_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--workers >= 1; --ray-address only with --executor ray; Ray importable when asked for."""
    if args.workers is not None and args.workers < 1:
        ap.error("--workers must be >= 1")
    args.executor = Executor(args.executor)
    if args.executor is not Executor.RAY:
        if args.ray_address is not None:
            ap.error("--ray-address needs --executor ray")
        return
    try:
        import_ray()
    except ExecutorUnavailable as err:
        ap.error(f"--executor ray: {err}")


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

"""Argument checks shared by `sims/run.py` and `python -m sims.experiments`: each failure is an
argparse error (exit status 2) that names the flag."""

from __future__ import annotations

import argparse
from pathlib import Path

from sims.measures import MAX_EPISODE_STEPS

__all__ = ["check_episode_args", "require_checkpoint"]


def check_episode_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--episodes >= 1, --workers >= 1, --max-steps within Habitat's limit."""
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    if args.workers < 1:
        ap.error("--workers must be >= 1")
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

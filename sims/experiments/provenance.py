"""What produced an episode result: a fingerprint of the code that runs episodes and the hash of
the VOT checkpoint, recorded with every episode of the experiment log so that a run resumed after
a change says so instead of mixing old and new episodes."""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from vo_model.files import file_sha256

__all__ = ["EPISODE_CODE", "code_fingerprint", "checkpoint_digest"]

_ROOT = Path(__file__).resolve().parents[2]
# Source trees whose code decides an episode's outcome. vo_model's training-only modules and the
# offline evaluation commands no episode imports are left out: retraining code does not change
# what a given checkpoint predicts.
EPISODE_CODE = ("fusion", "vo_model", "sims/world", "sims/nav", "sims/localization",
                "sims/experiments/runner.py", "sims/experiments/faults.py")
_TRAINING_ONLY = frozenset({"vo_model/train.py", "vo_model/evaluate.py", "vo_model/card.py",
                            "vo_model/distributed.py", "vo_model/data.py", "vo_model/losses.py",
                            "vo_model/augment.py", "vo_model/attention.py", "vo_model/pretrained.py",
                            "vo_model/evaluate_compass.py"})


def _sources(root: Path) -> list[Path]:
    files = []
    for entry in EPISODE_CODE:
        path = root / entry
        files.extend(sorted(path.rglob("*.py")) if path.is_dir() else [path])
    return [f for f in files if f.relative_to(root).as_posix() not in _TRAINING_ONLY]


@functools.lru_cache(maxsize=None)
def code_fingerprint(root: Path = _ROOT) -> str:
    """16 hex digits of SHA-256 over the relative paths and bytes of the episode code under `root`
    (the installed or checked-out tree this module belongs to)."""
    h = hashlib.sha256()
    for f in _sources(root):
        h.update(f.relative_to(root).as_posix().encode() + b"\0")
        h.update(f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def checkpoint_digest(tensors: str | Path) -> str:
    """16 hex digits of the SHA-256 of a checkpoint's tensor file."""
    return file_sha256(tensors)[:16]

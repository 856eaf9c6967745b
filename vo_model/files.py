"""File helpers shared by every writer of the project (checkpoints, VO collections, episode
results, experiment tables, mesh caches): a write that is atomic on the same file system, and a
content hash. No torch here, so the simulator's writers can use it without loading the model."""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

__all__ = ["TEMP_SUFFIX", "atomic_path", "atomic_write", "file_sha256"]

TEMP_SUFFIX = ".tmp"  # every temporary file ends so; a writer may delete stale ones by this suffix
# The process's umask, read once (os.umask can only be read by setting it): the temporary file is
# created private (0600) and given the mode a plain open() would have before it is renamed.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh temporary path beside `path`; when the block ends without an exception, move
    it onto `path` (a rename within one folder, so atomic), else delete it. The file gets the
    mode a plain `open(path, "w")` would give it (0666 less the umask). Readers, concurrent
    writers of the same file (each gets its own temporary name) and an interrupted run therefore
    never see a partly written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMP_SUFFIX)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write(path: str | os.PathLike, data: str | bytes, encoding: str = "utf-8") -> Path:
    """Write `data` (text or bytes) to `path` atomically (see `atomic_path`), flushed to disk
    before the rename. Returns `path` as a Path."""
    raw = data.encode(encoding) if isinstance(data, str) else data
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def file_sha256(path: str | os.PathLike, block: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes, read in `block`-byte pieces."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            h.update(chunk)
    return h.hexdigest()

"""A memo of per-frame conversions, for front ends that see each frame in two consecutive pairs.
numpy only (no torch, no OpenCV), so that the refinement keeps loading without torch."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["FrameMemo"]


class FrameMemo:
    """The results of a per-frame conversion for the last `size` frames it saw.

    In a stream of steps, frame t+1 of one step is frame t of the next, so a front end that
    converts both frames of every pair (resizing, colour conversion) does half its work twice.
    ``memo.get(key, frame, convert)`` returns ``convert(frame)``, computed once per frame: an
    entry is reused only for an array with the same `key`, shape, dtype and bytes as the one it
    was computed from (a copy is kept, so a frame changed in place is converted afresh). Results
    are shared: callers must not modify them.
    """

    def __init__(self, size: int = 2) -> None:
        if int(size) < 1:
            raise ValueError(f"size: expected >= 1, got {size!r}")
        self.size = int(size)
        self.hits = 0
        self.misses = 0
        self._entries: list[tuple[object, np.ndarray, object]] = []

    def get(self, key: object, frame: np.ndarray, convert: Callable[[np.ndarray], Any]) -> Any:
        for k, seen, result in self._entries:
            if k != key or seen.shape != frame.shape or seen.dtype != frame.dtype:
                continue
            # A sparse sample first: a different frame almost always differs there already.
            if np.array_equal(seen.reshape(-1)[::97], frame.reshape(-1)[::97]) and np.array_equal(seen, frame):
                self.hits += 1
                return result
        self.misses += 1
        result = convert(frame)
        self._entries.append((key, np.array(frame, copy=True), result))
        if len(self._entries) > self.size:
            self._entries.pop(0)
        return result

    def clear(self) -> None:
        self._entries.clear()

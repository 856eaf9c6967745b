"""vo_model.memo.FrameMemo: each frame converted once, a changed frame converted afresh."""

from __future__ import annotations

import numpy as np
import pytest

from vo_model.memo import FrameMemo


def _counting():
    calls = []

    def convert(x: np.ndarray) -> float:
        calls.append(1)
        return float(x.astype(np.float64).sum())

    return convert, calls


def test_a_frame_seen_again_is_not_converted_again():
    rng = np.random.default_rng(0)
    a, b, c = (rng.integers(0, 255, (24, 32, 3), dtype=np.uint8) for _ in range(3))
    memo, (convert, calls) = FrameMemo(2), _counting()
    # A stream of pairs (a, b), (b, c): b is converted once.
    assert memo.get("rgb", a, convert) == float(a.sum())
    assert memo.get("rgb", b, convert) == float(b.sum())
    assert memo.get("rgb", b, convert) == float(b.sum())
    assert memo.get("rgb", c, convert) == float(c.sum())
    assert len(calls) == 3 and (memo.hits, memo.misses) == (1, 3)
    # Only the last two are kept: a was dropped when c came.
    memo.get("rgb", a, convert)
    assert len(calls) == 4


def test_equal_bytes_hit_and_any_change_misses():
    a = np.arange(24 * 32, dtype=np.float32).reshape(24, 32)
    memo, (convert, calls) = FrameMemo(4), _counting()
    memo.get("depth", a, convert)
    memo.get("depth", a.copy(), convert)  # another array with the same bytes
    assert len(calls) == 1
    a[3, 5] += 1.0  # changed in place: the kept copy tells
    assert memo.get("depth", a, convert) == float(a.astype(np.float64).sum())
    assert len(calls) == 2
    memo.get("other", a, convert)  # the key is part of the identity
    memo.get("depth", a.astype(np.float64), convert)  # so are the dtype
    memo.get("depth", a[:, :16], convert)  # and the shape
    assert len(calls) == 5
    memo.clear()
    memo.get("depth", a, convert)
    assert len(calls) == 6


def test_size_must_be_positive():
    with pytest.raises(ValueError, match="size"):
        FrameMemo(0)

"""Checks on measurement arguments. Each failure names the source and the argument."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["check_stamp", "check_vector", "check_covariance", "check_positive", "check_interval", "check_samples"]


def _fail(source: str, arg: str, msg: str, exc=ValueError):
    raise exc(f"source {source!r}: {arg} {msg}")


def check_stamp(source: str, arg: str, t) -> float:
    """A finite time stamp in seconds."""
    if isinstance(t, (bool, np.bool_)) or not isinstance(t, (int, float, np.integer, np.floating)):
        _fail(source, arg, f"must be a number of seconds, got {type(t).__name__}", TypeError)
    t = float(t)
    if not math.isfinite(t):
        _fail(source, arg, f"must be finite, got {t}")
    return t


def check_interval(source: str, t0, t1) -> tuple[float, float]:
    """Two stamps with t1 after t0."""
    t0, t1 = check_stamp(source, "t0", t0), check_stamp(source, "t1", t1)
    if not t1 > t0:
        _fail(source, "t1", f"must be after t0, got t0={t0} and t1={t1}")
    return t0, t1


def check_vector(source: str, arg: str, v, n: int) -> np.ndarray:
    """A finite float vector of length n (a scalar when n == 0)."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        _fail(source, arg, f"must be numeric, got {type(v).__name__}", TypeError)
    if n == 0:
        if a.ndim != 0:
            _fail(source, arg, f"must be a scalar, got shape {a.shape}")
    elif a.shape != (n,):
        _fail(source, arg, f"must have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        _fail(source, arg, f"must be finite, got {a.tolist()}")
    return a


def check_samples(source: str, arg: str, v, width: int) -> np.ndarray:
    """A finite float array of N samples: shape (N,) when `width` is 1, else (N, width)."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        _fail(source, arg, f"must be numeric, got {type(v).__name__}", TypeError)
    want = "(N,)" if width == 1 else f"(N, {width})"
    if (width == 1 and a.ndim != 1) or (width > 1 and (a.ndim != 2 or a.shape[1] != width)):
        _fail(source, arg, f"must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        _fail(source, arg, "must be finite")
    return a


def check_positive(source: str, arg: str, v, allow_zero: bool = False) -> float:
    """A finite positive scalar (sigma, variance, range)."""
    x = float(check_vector(source, arg, v, 0))
    if x < 0 or (x == 0 and not allow_zero):
        _fail(source, arg, f"must be {'>= 0' if allow_zero else '> 0'}, got {x}")
    return x


def check_covariance(source: str, arg: str, c, n: int) -> np.ndarray:
    """A finite, symmetric, positive-definite n x n matrix (returned symmetrised, as float)."""
    try:
        a = np.asarray(c, dtype=float)
    except (TypeError, ValueError):
        _fail(source, arg, f"must be a numeric {n}x{n} matrix, got {type(c).__name__}", TypeError)
    if a.shape != (n, n):
        _fail(source, arg, f"must have shape ({n}, {n}), got {a.shape}")
    rows = a.tolist()
    flat = [v for r in rows for v in r]
    if not all(math.isfinite(v) for v in flat):
        _fail(source, arg, "must be finite")
    scale = max(abs(v) for v in flat)
    if any(abs(rows[i][j] - rows[j][i]) > 1e-9 * scale for i in range(n) for j in range(i)):
        _fail(source, arg, "must be symmetric")
    if not _positive_definite(rows, a):
        _fail(source, arg, f"must be positive definite, eigenvalues {np.linalg.eigvalsh(a).tolist()}")
    return 0.5 * (a + a.T)


def _positive_definite(rows: list[list[float]], a: np.ndarray) -> bool:
    """Sylvester's criterion (leading minors > 0) for symmetric 1x1..3x3; Cholesky above."""
    n = len(rows)
    if n > 3:
        try:
            np.linalg.cholesky(a)
        except np.linalg.LinAlgError:
            return False
        return True
    m1 = rows[0][0]
    if n == 1:
        return m1 > 0
    (p, q), (r, s) = rows[0][:2], rows[1][:2]
    m2 = p * s - q * r
    if n == 2:
        return m1 > 0 and m2 > 0
    (a0, b0, c0), (d0, e0, f0), (g0, h0, i0) = rows
    m3 = a0 * (e0 * i0 - f0 * h0) - b0 * (d0 * i0 - f0 * g0) + c0 * (d0 * h0 - e0 * g0)
    return m1 > 0 and m2 > 0 and m3 > 0

"""Gyro samples kept over the history window, and their preintegration between two stamps."""

from __future__ import annotations

from bisect import bisect_left, bisect_right, insort

__all__ = ["GyroBuffer"]


class GyroBuffer:
    """Time-sorted rate-gyro samples.

    A sample (t_i, w_i) stands for the mean yaw rate over (t_{i-1}, t_i]; the first sample covers
    one sample period before it. The integral of the rate over [a, b] is then the sum of each
    sample's rate times its overlap with [a, b]; it is defined only when the samples cover the whole
    interval (an IMU that stopped reporting gives no yaw measurement, not a wrong one).
    """

    def __init__(self) -> None:
        self.t: list[float] = []
        self.w: list[float] = []

    def __len__(self) -> int:
        return len(self.t)

    def segment_start(self, i: int) -> float:
        """Start of the interval sample i covers."""
        if i > 0:
            return self.t[i - 1]
        if len(self.t) > 1:
            return self.t[0] - (self.t[1] - self.t[0])
        return self.t[0]

    def add(self, t: float, w: float) -> float:
        """Insert a sample; returns the earliest stamp whose integral it changes."""
        if not self.t or t > self.t[-1]:
            self.t.append(t)
            self.w.append(w)
            i = len(self.t) - 1
        else:
            i = bisect_left(self.t, t)
            insort(self.t, t)
            self.w.insert(i, w)
        # The new sample changes its own segment, the next sample's segment start, and, when first,
        # the extrapolated start of the series.
        return self.segment_start(i) if i > 0 else min(self.segment_start(0), t)

    def integrate(self, a: float, b: float, tol: float = 1e-6) -> tuple[float, float] | None:
        """(integral of the rate over [a, b] in rad, its duration in s), or None when the samples
        do not cover [a, b]. A last sample up to `tol` before b is held to b (float stamps)."""
        t, w = self.t, self.w
        n = len(t)
        if n < 2 or t[-1] < b - tol or self.segment_start(0) > a + tol:
            return None
        i = bisect_right(t, a)  # first sample whose segment ends after a
        total = 0.0
        lo = a
        while i < n and lo < b:
            hi = t[i] if t[i] < b else b
            total += w[i] * (hi - lo)
            lo = hi
            i += 1
        if lo < b:
            total += w[-1] * (b - lo)
        return total, b - a

    def prune(self, before: float) -> None:
        """Forget samples whose segments end before `before`, keeping one for segment starts."""
        k = bisect_left(self.t, before) - 1
        if k > 0:
            del self.t[:k]
            del self.w[:k]

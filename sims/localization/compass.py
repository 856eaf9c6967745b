"""Headings for `fusion.Estimator` from the Manhattan-world compass (`vo_model.manhattan`).

The compass reads the camera's heading modulo 90 degrees in the scene's own axes, which the
localizer's start frame does not know. `CompassHeading` learns that offset from the first
`settle` readings (the reading minus the estimated heading, averaged modulo 90 degrees with the
readings' inverse variances, while the estimate is still the gyro's short-term one, about 0.1 deg
a step) and from then on turns each reading into an absolute heading in the start frame: the
reading minus the offset, on the quarter turn nearest the estimate. The offset's own variance goes
into every heading's variance.

Frames: headings in radians, counter-clockwise, in the episode's start frame (REP-103).
"""

from __future__ import annotations

import math

import numpy as np

from vo_model.manhattan import CompassReading, wrap_quarter

__all__ = ["CompassHeading", "SETTLE_READINGS"]

SETTLE_READINGS = 5  # readings averaged into the offset before any heading is given


class CompassHeading:
    """The offset between the scene's axes and the start frame, and headings from readings."""

    def __init__(self, settle: int = SETTLE_READINGS) -> None:
        if isinstance(settle, bool) or not isinstance(settle, int) or settle < 1:
            raise ValueError(f"settle must be an int >= 1, got {settle!r}")
        self.settle = settle
        self.reset()

    def reset(self) -> None:
        """Forget the offset (a new episode)."""
        self._sum = 0j  # sum of w exp(4 i (reading - heading)), w = 1 / variance
        self._weight = 0.0
        self._count = 0
        self.offset: float | None = None  # rad, in [-pi/4, pi/4), once settled
        self.offset_var = math.nan

    def heading(self, reading: CompassReading, estimate: float, estimate_var: float = 0.0
                ) -> tuple[float, float] | None:
        """(heading rad, variance rad^2) for the estimator from one `reading`, given the current
        heading `estimate` (rad, start frame) and its variance; None while the offset settles or
        when the reading is not one. While settling, the reading counts towards the offset with
        its variance plus `estimate_var`."""
        if not reading.ok or not math.isfinite(reading.yaw) or not math.isfinite(estimate):
            return None
        var = reading.sigma ** 2
        if self.offset is None:
            w = 1.0 / (var + max(float(estimate_var), 0.0))
            self._sum += w * np.exp(4j * (reading.yaw - estimate))
            self._weight += w
            self._count += 1
            if self._count >= self.settle:
                self.offset = wrap_quarter(float(np.angle(self._sum)) / 4.0)
                self.offset_var = 1.0 / self._weight
            return None
        base = reading.yaw - self.offset
        yaw = estimate + wrap_quarter(base - estimate)  # the quarter turn nearest the estimate
        return float(math.remainder(yaw, 2.0 * math.pi)), var + self.offset_var


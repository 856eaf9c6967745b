"""Headings for `fusion.Estimator` from the Manhattan-world compass (`vo_model.manhattan`).

The compass reads the camera's heading modulo 90 degrees in the scene's own axes, which the
localizer's start frame does not know. `CompassHeading` learns that offset from the readings
themselves: each reading minus the estimated heading is a candidate offset, and once `settle`
candidates agree (within 3 sigma of each other, sigma the two readings' and estimates' combined
standard deviation) their inverse-variance mean modulo 90 degrees is the offset. Agreement, not
the first reading alone, because a view can read a wrong mode (a checkerboard floor's diagonals
lie 45 degrees off its axes), and an offset 45 degrees off would make every later reading
disagree. `FusedLocalizer` reads the start frame too, whose heading is known exactly; the
estimate at the next readings is still the gyro's short-term one (about 0.1 deg a step), so two
agreeing readings settle it early in the episode, before the gyro's bias has moved the heading.
From then on each reading becomes an absolute heading in the start frame: the reading minus the
offset, on the quarter turn nearest the estimate, with the offset's variance added to the
reading's.

Frames: headings in radians, counter-clockwise, in the episode's start frame (REP-103).
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Any

import numpy as np

from vo_model.manhattan import CompassReading, wrap_quarter

__all__ = ["CompassHeading", "CompassUse", "MAX_CANDIDATES", "SETTLE_READINGS"]

SETTLE_READINGS = 2  # agreeing readings that settle the offset
MAX_CANDIDATES = 60  # readings kept while settling (the oldest go first)


class CompassUse(str, Enum):
    """When `FusedLocalizer` reads the compass.

    NO_DEPTH (the default of `LocalizerSpec` with the refinement): on the steps whose frame pair
    has RGB but no depth, where nothing else gives the heading an absolute reference (with depth,
    the RGB-D alignment's yaw, 0.04-0.08 deg a step, leaves little to add for the compass's cost:
    13.5 ms a frame on the 600 val frames, about 5 ms a step in `benchmarks/bench_episode.py`).
    ALWAYS: on every step with RGB. OFF: never."""

    OFF = "off"
    NO_DEPTH = "no_depth"
    ALWAYS = "always"

    @classmethod
    def of(cls, value: Any) -> CompassUse:
        """A CompassUse from itself, its value, or a bool (False: OFF, True: ALWAYS)."""
        if isinstance(value, bool):
            return cls.ALWAYS if value else cls.OFF
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"compass must be one of {', '.join(m.value for m in cls)} or a bool, "
                             f"got {value!r}") from None


class CompassHeading:
    """The offset between the scene's axes and the start frame, and headings from readings."""

    def __init__(self, settle: int = SETTLE_READINGS) -> None:
        if isinstance(settle, bool) or not isinstance(settle, int) or settle < 1:
            raise ValueError(f"settle must be an int >= 1, got {settle!r}")
        self.settle = settle
        self.reset()

    def reset(self) -> None:
        """Forget the offset (a new episode)."""
        self._candidates: list[tuple[float, float]] = []  # (reading - estimate, its variance)
        self.offset: float | None = None  # rad, in [-pi/4, pi/4), once settled
        self.offset_var = math.nan

    def _try_settle(self) -> None:
        a = np.array([c[0] for c in self._candidates])
        v = np.array([c[1] for c in self._candidates])
        agree = np.abs(wrap_quarter(a[:, None] - a[None, :])) <= 3.0 * np.sqrt(v[:, None] + v[None, :])
        best = int(np.argmax(agree.sum(axis=1)))
        members = agree[best]
        if int(members.sum()) < self.settle:
            return
        w = 1.0 / v[members]
        self.offset = wrap_quarter(float(np.angle(np.sum(w * np.exp(4j * a[members])))) / 4.0)
        self.offset_var = 1.0 / float(np.sum(w))
        self._candidates = []

    def heading(self, reading: CompassReading, estimate: float, estimate_var: float = 0.0
                ) -> tuple[float, float] | None:
        """(heading rad, variance rad^2) for the estimator from one `reading`, given the current
        heading `estimate` (rad, start frame) and its variance; None while the offset settles or
        when the reading is not one. While settling, the reading is a candidate offset with its
        variance plus `estimate_var`."""
        if not reading.ok or not math.isfinite(reading.yaw) or not math.isfinite(estimate):
            return None
        var = reading.sigma ** 2
        if self.offset is None:
            self._candidates.append((wrap_quarter(reading.yaw - estimate), var + max(float(estimate_var), 0.0)))
            del self._candidates[:-MAX_CANDIDATES]
            self._try_settle()
            return None
        base = reading.yaw - self.offset
        yaw = estimate + wrap_quarter(base - estimate)  # the quarter turn nearest the estimate
        return float(math.remainder(yaw, 2.0 * math.pi)), var + self.offset_var

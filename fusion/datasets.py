"""Real robot logs for the estimator: the CMU Plaza range-only data sets shipped in the gtsam wheel.

Plaza1 and Plaza2 (Djugash and Singh) were recorded on a ground vehicle driving on a plaza with
four UWB beacons at surveyed positions. The wheel tables (`gtsam/Data/Plaza{1,2}_.mat`) hold:

- GT: time (s), x (m), y (m), heading (rad) of the GPS ground truth, one row at the start and one
  at each dead-reckoning stamp. Plaza2's heading points backwards (it differs from the direction
  of travel by pi); `load_plaza` adds pi so that every heading follows REP-103 on both logs.
- DR: time (s), distance travelled (m), heading change (rad) since the previous DR stamp (the
  first row: since the first GT stamp). One clock with GT and TD; no offset.
- TD: time (s), sender id, beacon id, range (m). Plaza1's rows are not in time order; they are
  sorted here.
- TL: beacon id, x (m), y (m) in the GT frame.

The ranges read long: measured = s x true with s about 1.07 (about +2.8 m at the plaza's
distances), after which the residual is close to Gaussian with a standard deviation of about
0.5 m. `calibrate_ranges` fits s and that residual on one log; `RangeCalibration.apply` corrects
the ranges of the other (calibrate on one log, test on the other).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import se2
from .measurements import wheel_increment

__all__ = ["PLAZA_LOGS", "RangeCalibration", "RangeLog", "calibrate_ranges", "dead_reckoning", "inject_nlos",
           "load_plaza", "plaza_data_dir", "true_ranges"]

PLAZA_LOGS = ("Plaza1", "Plaza2")
# Plaza2's GT heading is that of the vehicle's rear (checked against its direction of travel).
_HEADING_OFFSET = {"Plaza1": 0.0, "Plaza2": np.pi}


@dataclass(frozen=True)
class RangeLog:
    """One range-only log in the world (GT) frame. Units: seconds, metres, radians.

    gt: (N, 4) rows of t, x, y, yaw of the ground truth; gt[0] is the start, gt[1:] lie at the
    DR stamps. dr: (N - 1, 3) rows of t, distance, dyaw; row k covers (gt[k, 0], dr[k, 0]].
    ranges: (K, 3) rows of t, beacon id, range, sorted by time. beacons: id -> (x, y).
    """

    name: str
    gt: np.ndarray
    dr: np.ndarray
    ranges: np.ndarray
    beacons: dict[int, np.ndarray]

    @property
    def start(self) -> tuple[float, np.ndarray]:
        """Stamp and (x, y, yaw) of the first ground-truth pose."""
        return float(self.gt[0, 0]), self.gt[0, 1:4].copy()

    def beacon_xy(self, ids: np.ndarray) -> np.ndarray:
        """(K, 2) positions of the beacons `ids`."""
        return np.array([self.beacons[int(i)] for i in ids]).reshape(-1, 2)


def plaza_data_dir() -> Path:
    """The `Data` folder of the installed gtsam wheel, which holds the Plaza tables."""
    import gtsam

    return Path(os.path.dirname(gtsam.__file__)) / "Data"


def load_plaza(name: str, data_dir: str | os.PathLike | None = None) -> RangeLog:
    """Load `name` ("Plaza1" or "Plaza2") from `data_dir` (default: the installed gtsam's Data)."""
    from scipy.io import loadmat

    if name not in PLAZA_LOGS:
        raise ValueError(f"load_plaza: name must be one of {PLAZA_LOGS}, got {name!r}")
    path = Path(data_dir) if data_dir is not None else plaza_data_dir()
    path = path / f"{name}_.mat"
    if not path.is_file():
        raise FileNotFoundError(f"load_plaza: {path} not found (the gtsam wheel ships it under gtsam/Data)")
    m = loadmat(path)
    gt = np.array(m["GT"], dtype=float)
    gt[:, 3] = se2.wrap_angle(gt[:, 3] + _HEADING_OFFSET[name])
    dr = np.array(m["DR"], dtype=float)
    td = np.array(m["TD"], dtype=float)
    td = td[np.argsort(td[:, 0], kind="stable")]
    beacons = {int(row[0]): np.array(row[1:3], dtype=float) for row in m["TL"]}
    return RangeLog(name, gt, dr, td[:, [0, 2, 3]].copy(), beacons)


def dead_reckoning(log: RangeLog) -> np.ndarray:
    """(N, 3) poses at the GT stamps from the start pose and the DR rows alone, each row an arc
    (`wheel_increment`): what odometry-only fusion must reproduce."""
    poses = np.empty((len(log.gt), 3))
    poses[0] = log.gt[0, 1:4]
    unit = np.eye(2)
    for k, (_, s, th) in enumerate(log.dr):
        z, _ = wheel_increment(s, th, unit, 1.0)
        poses[k + 1] = se2.compose(poses[k], z)
    return poses


def true_ranges(log: RangeLog) -> np.ndarray:
    """Distance from the ground truth, linearly interpolated to each range stamp, to its beacon."""
    t = log.ranges[:, 0]
    xy = np.column_stack([np.interp(t, log.gt[:, 0], log.gt[:, 1]), np.interp(t, log.gt[:, 0], log.gt[:, 2])])
    return np.hypot(*(xy - log.beacon_xy(log.ranges[:, 1])).T)


@dataclass(frozen=True)
class RangeCalibration:
    """Model measured = scale * true + e, e ~ N(0, sigma^2) (metres)."""

    scale: float
    sigma: float

    def apply(self, measured: np.ndarray) -> tuple[np.ndarray, float]:
        """Corrected ranges and their standard deviation: measured / scale, sigma / scale."""
        return np.asarray(measured, dtype=float) / self.scale, self.sigma / self.scale


def calibrate_ranges(log: RangeLog) -> RangeCalibration:
    """Least-squares scale through the origin, s = sum(m r) / sum(r r) over measured m and true r,
    and the standard deviation of the residual m - s r."""
    r = true_ranges(log)
    m = log.ranges[:, 2]
    s = float(m @ r / (r @ r))
    return RangeCalibration(s, float(np.std(m - s * r, ddof=1)))


def inject_nlos(ranges: np.ndarray, rng: np.random.Generator, fraction: float = 0.05,
                low: float = 3.0, high: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """Non-line-of-sight outliers: a random `fraction` of the rows get `low`..`high` metres added
    to their range (a blocked direct path only ever makes a range longer). Returns the new
    (K, 3) rows and the boolean mask of the corrupted ones."""
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"inject_nlos: fraction must be in [0, 1], got {fraction!r}")
    if not 0.0 <= low <= high:
        raise ValueError(f"inject_nlos: need 0 <= low <= high, got low={low!r}, high={high!r}")
    out = np.array(ranges, dtype=float)
    mask = rng.random(len(out)) < fraction
    out[mask, 2] += rng.uniform(low, high, int(mask.sum()))
    return out, mask

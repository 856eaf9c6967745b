"""The CMU Plaza logs through `fusion.Estimator` and through a plain-gtsam iSAM2 reference.

Run: python -m fusion.plaza [--logs Plaza1 Plaza2] [--backends ekf isam2 fixed_lag] [--steps N]
     [--nlos FRACTION] [--seed S]
Prints, per log, the ATE of dead reckoning, of each backend with the ranges, of the reference, and
their wall time. Ranges are corrected with the scale fitted on the *other* log.

Both sides get the same measurements and noise: each DR row is a wheel reading (arc length,
heading change) with the estimator's default slip-proportional covariance; each range, divided by
the calibrated scale, has the calibrated standard deviation. The estimator takes every range at
its own stamp (`add_range`) and reports its online estimate after each DR row. The reference is
what a gtsam user writes: one Pose2 per DR stamp, BetweenFactorPose2 for the rows, each range as a
RangeFactor2D (Huber loss) from the DR pose nearest in time to a beacon variable held at its
surveyed position by a tight prior, one iSAM2 update per row, and the newest pose read after it.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from . import metrics, se2
from .config import EstimatorConfig
from .datasets import (PLAZA_LOGS, RangeCalibration, RangeLog, calibrate_ranges, dead_reckoning, inject_nlos,
                       load_plaza)
from .estimator import Estimator
from .graph import isam2_params
from .measurements import wheel_increment

__all__ = ["RANGE_GATE", "START_SIGMA", "PlazaRun", "other_log", "plaza_config", "run_estimator", "run_gtsam_reference"]

START_SIGMA = (0.1, 0.1, 0.05)  # m, m, rad: how well the start pose is known (it is GT's)
BEACON_SIGMA = 1e-3  # m: the reference's prior on the surveyed beacon positions
HUBER_K = 1.345  # the reference's Huber threshold, in standard deviations (95 % efficiency)
# Chi-square quantile of the range gate (3.29 sigma). At the default 0.9999 (3.89 sigma), with the
# pose known to about a metre along the beacon, NLOS ranges 3-4 m long pass the gate.
RANGE_GATE = 0.999


def plaza_config(backend: str, **settings) -> EstimatorConfig:
    """The estimator configuration of the Plaza runs: defaults, and the range gate above."""
    return EstimatorConfig(backend=backend, gate_quantiles={"range": RANGE_GATE}, **settings)


@dataclass(frozen=True)
class PlazaRun:
    """One pass over a log. poses: (N, 3) online estimates at the GT stamps (the start pose
    first); step_seconds: (N - 1,) wall time of each DR row (its ranges, the row, the query);
    accepted: per range row, whether it was fused (None for the reference, which has no gate);
    recoveries: the estimator's gate recoveries (`EstimatorConfig.gate_recovery`)."""

    label: str
    poses: np.ndarray
    step_seconds: np.ndarray
    accepted: np.ndarray | None = None
    recoveries: tuple = ()

    def ate(self, log: RangeLog) -> float:
        """Translation RMSE (m) against the ground truth, without alignment."""
        return metrics.ate(self.poses, log.gt[: len(self.poses), 1:4]).trans_rmse


def other_log(name: str) -> str:
    """The log that calibrates `name`'s ranges."""
    return PLAZA_LOGS[1 - PLAZA_LOGS.index(name)]


def _wheel(config: EstimatorConfig, s: float, th: float) -> tuple[np.ndarray, np.ndarray]:
    """Increment and 3x3 covariance of one DR row under the estimator's default wheel model."""
    return wheel_increment(s, th, config.wheel_covariance(s, th), config.wheel_lateral_var(s, th))


def run_estimator(log: RangeLog, config: EstimatorConfig, calibration: RangeCalibration | None,
                  ranges: np.ndarray | None = None, steps: int | None = None) -> PlazaRun:
    """Feed the DR rows (`add_wheel`) and, when `calibration` is given, the range rows (`ranges`,
    default the log's; `add_range` at their own stamps, in time order) to a new Estimator."""
    n = len(log.dr) if steps is None else min(steps, len(log.dr))
    rows = log.ranges if ranges is None else ranges
    t_start, start = log.start
    est = Estimator(config)
    est.reset(t=t_start, pose=start, cov=np.diag(np.square(START_SIGMA)))
    if calibration is not None:
        dist, sigma = calibration.apply(rows[:, 2])
        anchors = log.beacon_xy(rows[:, 1])
    else:
        dist, sigma, anchors = None, 0.0, None
    accepted = np.zeros(len(rows), dtype=bool)
    poses = np.empty((n + 1, 3))
    poses[0] = start
    seconds = np.empty(n)
    j = 0
    prev = t_start
    for k in range(n):
        t, s, th = (float(v) for v in log.dr[k])
        a = time.perf_counter()
        while dist is not None and j < len(rows) and rows[j, 0] <= t:
            accepted[j] = est.add_range(float(rows[j, 0]), anchors[j], float(dist[j]), sigma)
            j += 1
        est.add_wheel(prev, t, s, th)
        poses[k + 1] = est.state().pose
        seconds[k] = time.perf_counter() - a
        prev = t
    label = config.backend.value + (" + ranges" if calibration is not None else " (odometry only)")
    return PlazaRun(label, poses, seconds, accepted[:j] if calibration is not None else None,
                    tuple(est.recoveries))


def run_gtsam_reference(log: RangeLog, calibration: RangeCalibration, config: EstimatorConfig | None = None,
                        ranges: np.ndarray | None = None, steps: int | None = None) -> PlazaRun:
    """Plain gtsam iSAM2 on the same measurements and noise (see the module docstring); its
    relinearisation, wildfire and factorisation settings are those of the estimator's graph backends."""
    import gtsam
    from gtsam.symbol_shorthand import L, X

    config = config if config is not None else EstimatorConfig(backend="isam2")
    n = len(log.dr) if steps is None else min(steps, len(log.dr))
    rows = log.ranges if ranges is None else ranges
    dist, sigma = calibration.apply(rows[:, 2])
    stamps = np.concatenate([[log.gt[0, 0]], log.dr[:n, 0]])
    # Each range goes to the DR pose nearest in time.
    nearest = np.clip(np.searchsorted(stamps, rows[:, 0]), 1, len(stamps) - 1)
    nearest -= (rows[:, 0] - stamps[nearest - 1]) < (stamps[nearest] - rows[:, 0])
    nearest = np.maximum(nearest, 1)  # a range before the first DR row joins the first DR pose
    isam = gtsam.ISAM2(isam2_params(config))
    range_noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(HUBER_K),
                                                 gtsam.noiseModel.Isotropic.Sigma(1, sigma))
    _, start = log.start
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    a = np.eye(3)
    a[0:2, 0:2] = se2.rot2(-start[2])
    cov0 = a @ np.diag(np.square(START_SIGMA)) @ a.T
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*start), gtsam.noiseModel.Gaussian.Covariance(cov0)))
    values.insert(X(0), gtsam.Pose2(*start))
    beacon_noise = gtsam.noiseModel.Isotropic.Sigma(2, BEACON_SIGMA)
    for b, xy in log.beacons.items():
        graph.add(gtsam.PriorFactorPoint2(L(b), xy, beacon_noise))
        values.insert(L(b), xy)
    isam.update(graph, values)
    poses = np.empty((n + 1, 3))
    poses[0] = start
    seconds = np.empty(n)
    order = np.argsort(nearest, kind="stable")
    j = 0
    pose = start.copy()
    for k in range(n):
        _, s, th = log.dr[k]
        t0 = time.perf_counter()
        z, cov = _wheel(config, float(s), float(th))
        a[0:2, 0:2] = se2.rot2(-z[2])
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        graph.add(gtsam.BetweenFactorPose2(X(k), X(k + 1), gtsam.Pose2(*z),
                                           gtsam.noiseModel.Gaussian.Covariance(a @ cov @ a.T)))
        pose = se2.compose(pose, z)
        values.insert(X(k + 1), gtsam.Pose2(*pose))
        while j < len(order) and nearest[order[j]] == k + 1:
            i = order[j]
            graph.add(gtsam.RangeFactor2D(X(k + 1), L(int(rows[i, 1])), float(dist[i]), range_noise))
            j += 1
        isam.update(graph, values)
        p = isam.calculateEstimatePose2(X(k + 1))
        poses[k + 1] = pose = np.array([p.x(), p.y(), p.theta()])
        seconds[k] = time.perf_counter() - t0
    return PlazaRun("plain gtsam iSAM2", poses, seconds)


def _row(label: str, ate: float, seconds: np.ndarray | None) -> str:
    if seconds is None:
        return f"| {label:28s} | {ate:8.2f} |          - |            - |            - |"
    tenth = max(1, len(seconds) // 10)
    return (f"| {label:28s} | {ate:8.2f} | {seconds.sum():10.1f} | {seconds[:tenth].mean() * 1e3:12.2f} | "
            f"{seconds[-tenth:].mean() * 1e3:12.2f} |")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", nargs="+", default=list(PLAZA_LOGS), choices=PLAZA_LOGS)
    ap.add_argument("--backends", nargs="+", default=["ekf", "isam2", "fixed_lag"],
                    choices=["ekf", "isam2", "fixed_lag"])
    ap.add_argument("--steps", type=int, default=None, help="DR rows per log (default: all)")
    ap.add_argument("--nlos", type=float, default=0.0,
                    help="fraction of ranges made NLOS outliers (+3-15 m), default 0")
    ap.add_argument("--seed", type=int, default=0, help="seed of the NLOS injection (default 0)")
    args = ap.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        ap.error("--steps must be >= 1")
    if not 0.0 <= args.nlos <= 1.0:
        ap.error("--nlos must be in [0, 1]")
    for name in args.logs:
        log = load_plaza(name)
        cal = calibrate_ranges(load_plaza(other_log(name)))
        rows, mask = inject_nlos(log.ranges, np.random.default_rng(args.seed), args.nlos)
        n = len(log.dr) if args.steps is None else min(args.steps, len(log.dr))
        print(f"\n{name}: {n} DR rows, {int(np.sum(rows[:, 0] <= log.dr[n - 1, 0]))} ranges "
              f"({int(mask.sum())} made NLOS); range scale {cal.scale:.4f} and sigma {cal.sigma:.3f} m "
              f"from {other_log(name)}\n")
        print(f"| {'run':28s} | ATE m    | wall s     | ms/row first | ms/row last  |")
        print(f"|{'-' * 30}|---------:|-----------:|-------------:|-------------:|")
        dr = dead_reckoning(log)[: n + 1]
        print(_row("dead reckoning", metrics.ate(dr, log.gt[: n + 1, 1:4]).trans_rmse, None))
        for backend in args.backends:
            run = run_estimator(log, plaza_config(backend), cal, rows, n)
            print(_row(run.label, run.ate(log), run.step_seconds))
            if args.nlos > 0:
                used = mask[: len(run.accepted)]
                print(f"|   gate: {int(np.sum(~run.accepted & used))} of {int(used.sum())} NLOS rejected, "
                      f"{int(np.sum(~run.accepted & ~used))} of {int(np.sum(~used))} clean rejected, "
                      f"{len(run.recoveries)} gate recoveries |")
        ref = run_gtsam_reference(log, cal, ranges=rows, steps=n)
        print(_row(ref.label, ref.ate(log), ref.step_seconds))
    print("\nms/row first, last: mean wall time of one DR row over the first and the last tenth of the log")


if __name__ == "__main__":
    main()

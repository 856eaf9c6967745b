"""Cost of the accelerometer in the Estimator: the 1 s step (VO + wheel + N IMU samples +
`state()`) with the samples' accelerations and a zero-velocity update at the step's end, against
the same step without them, per backend, in the same process.

Run: python benchmarks/bench_inertial.py [--steps N] [--imu N]
Prints the median microseconds per step of both streams, their ratio, and the ratio to the
plain-numpy 3-state EKF cycle of bench_fusion.py (the same baseline); then the accelerometer
stream with each step's readings in one `Estimator.batch()` and its samples in one
`add_imu_samples` call, and its ratio to the one-call-per-reading stream. The target: every backend's
step with accelerations <= 1000 us at 100 IMU samples. The gyro-only stream is the one
bench_fusion.py times; that its figures did not change is checked by running bench_fusion.py
before and after a change, back to back.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, os.fspath(Path(__file__).resolve().parents[1]))  # this checkout's fusion, not an installed one
sys.path.insert(0, os.fspath(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from bench_fusion import plain_ekf_cycle  # noqa: E402

from fusion import Estimator, EstimatorConfig  # noqa: E402


def step_times(backend: str, steps: int, imu_per_step: int, accel: bool, batched: bool = False) -> list[float]:
    """Seconds per 1 s step: the IMU samples (with accelerations when `accel`), VO, wheel, a
    zero-velocity update at the step's end (when `accel`) and state(). `batched`: the step's
    readings inside one `Estimator.batch()`, the samples as one `add_imu_samples` call."""
    est = Estimator(EstimatorConfig(backend=backend))
    est.reset()
    if accel:
        est.add_stationary(0.0)
    rng = np.random.default_rng(0)
    cov = np.diag([1e-4, 1e-4, 1e-4])
    h = 1.0 / imu_per_step
    # Python floats, as robot code passes them (numpy scalars take the estimator's slower checks).
    tau = [float(i * h) for i in range(1, imu_per_step + 1)]
    # A FORWARD action's acceleration along s(tau) = tau - sin(2 pi tau) / (2 pi), 0.25 m.
    ax = [0.25 * 2.0 * math.pi * math.sin(2.0 * math.pi * (x - 0.5 * h)) for x in tau]
    # The samples are drawn before the clock starts: the step times the estimator, not the RNG.
    gyro = (0.1 + 0.001 * rng.standard_normal((steps, imu_per_step))).tolist()
    noise = (0.3 * rng.standard_normal((steps, imu_per_step, 2))).tolist()
    vo = np.array([0.25, 0.0, 0.1]) + 0.005 * rng.standard_normal((steps, 3))
    arrays = [(k + np.array(tau), np.array(gyro[k]), np.array(ax)[:, None] * [1.0, 0.0] + np.array(noise[k]))
              for k in range(steps)] if batched else []
    out = []
    t = 0.0
    for k in range(steps):
        w, n = gyro[k], noise[k]
        start = time.perf_counter()
        if batched:
            with est.batch():
                ts, gz, acc = arrays[k]
                est.add_imu_samples(ts, gz, acc if accel else None)
                est.add_odometry(t, t + 1.0, vo[k], cov)
                est.add_wheel(t, t + 1.0, 0.25, 0.1)
                if accel:
                    est.add_stationary(t + 1.0)
        else:
            for i in range(imu_per_step):
                if accel:
                    est.add_imu(t + tau[i], w[i], (ax[i] + n[i][0], n[i][1]))
                else:
                    est.add_imu(t + tau[i], w[i])
            est.add_odometry(t, t + 1.0, vo[k], cov)
            est.add_wheel(t, t + 1.0, 0.25, 0.1)
            if accel:
                est.add_stationary(t + 1.0)
        est.state()
        out.append(time.perf_counter() - start)
        t += 1.0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300, help="1 s steps per backend and stream (default 300)")
    ap.add_argument("--imu", type=int, default=100, help="IMU samples per step (default 100)")
    args = ap.parse_args()
    if args.steps < 20 or args.imu < 1:
        ap.error("--steps must be >= 20 and --imu >= 1")
    us = 1e6
    base = statistics.median(plain_ekf_cycle(5000)) * us
    print(f"baseline: plain-numpy 3-state EKF cycle {base:.1f} us")
    print(f"{'backend':10s} {'gyro-only us':>12s} {'with accel us':>14s} {'accel/gyro':>10s} {'x baseline':>10s} "
          f"{'batched us':>10s} {'batched/accel':>13s}")
    for backend in ["ekf", "isam2", "fixed_lag"]:
        plain = statistics.median(step_times(backend, args.steps, args.imu, accel=False)[10:]) * us
        accel = statistics.median(step_times(backend, args.steps, args.imu, accel=True)[10:]) * us
        batched = statistics.median(step_times(backend, args.steps, args.imu, accel=True, batched=True)[10:]) * us
        print(f"{backend:10s} {plain:12.1f} {accel:14.1f} {accel / plain:10.2f} {accel / base:10.2f} "
              f"{batched:10.1f} {batched / accel:13.2f}")
    print(f"target: every backend's step with accelerations <= 1000 us at {args.imu} IMU samples "
          "('batched': the step inside Estimator.batch(), the samples in one add_imu_samples call)")


if __name__ == "__main__":
    main()

"""Per-call cost of the Estimator facades against a plain-numpy 3-state EKF cycle, and of the
iSAM2 backend against plain gtsam iSAM2 on the same factors.

Run: python benchmarks/bench_fusion.py [--steps N] [--imu N]
Prints median microseconds per call and the ratio to the baselines measured in the same run:
the numpy EKF cycle for every call; for the iSAM2 step, a loop that builds the factors the
backend holds for the same stream (two BetweenFactorPose2, the bias random walk, the linear gyro
factor) directly with gtsam, updates iSAM2 and reads the newest pose and its marginal; for the
fixed-lag smoother, its own first steps (its cost must stay flat as the history grows).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, os.fspath(Path(__file__).resolve().parents[1]))  # this checkout's fusion, not an installed one

import gtsam  # noqa: E402
import numpy as np  # noqa: E402
from gtsam.symbol_shorthand import B, X  # noqa: E402

from fusion import Estimator, EstimatorConfig, se2, wheel_increment  # noqa: E402
from fusion.graph import isam2_params  # noqa: E402


def plain_ekf_cycle(n: int) -> list[float]:
    """The baseline: predict + update of a 3-state pose EKF with an SE(2) increment as motion
    input and a position measurement, written directly in numpy."""
    x = np.zeros(3)
    P = np.eye(3) * 1e-4
    Q = np.diag([1e-4, 1e-4, 1e-4])
    R = np.eye(2) * 1e-2
    H = np.zeros((2, 3))
    H[0, 0] = H[1, 1] = 1.0
    u = np.array([0.25, 0.0, 0.1])
    I3 = np.eye(3)
    out = []
    for _ in range(n):
        t = time.perf_counter()
        c, s = np.cos(x[2]), np.sin(x[2])
        F = np.array([[1.0, 0.0, -s * u[0] - c * u[1]], [0.0, 1.0, c * u[0] - s * u[1]], [0.0, 0.0, 1.0]])
        x = np.array([x[0] + c * u[0] - s * u[1], x[1] + s * u[0] + c * u[1], x[2] + u[2]])
        x[2] = (x[2] + np.pi) % (2 * np.pi) - np.pi
        P = F @ P @ F.T + Q
        y = x[:2] + 0.01 - x[:2]
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ y
        IKH = I3 - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        out.append(time.perf_counter() - t)
    return out


def facade_calls(backend: str, steps: int, imu_per_step: int, wheel: bool = True) -> dict[str, list[float]]:
    """Time each facade call over a 1 s-per-step stream: VO, wheel, IMU samples and state().

    With imu_per_step=0 and wheel=False, add_odometry is timed on its own: each call then makes
    one node, one prediction and one update. In the full stream it also preintegrates the step's
    gyro samples and applies them, since the odometry closes the interval."""
    est = Estimator(EstimatorConfig(backend=backend))
    est.reset()
    rng = np.random.default_rng(0)
    cov = np.diag([1e-4, 1e-4, 1e-4])
    times: dict[str, list[float]] = {"add_odometry": [], "add_wheel": [], "add_imu": [], "state": [], "step": []}
    t = 0.0
    for _ in range(steps):
        step_start = time.perf_counter()
        h = 1.0 / max(imu_per_step, 1)
        for i in range(1, imu_per_step + 1):
            w = 0.1 + 0.001 * rng.standard_normal()
            a = time.perf_counter()
            est.add_imu(t + i * h, w)
            times["add_imu"].append(time.perf_counter() - a)
        d = np.array([0.25, 0.0, 0.1]) + 0.005 * rng.standard_normal(3)
        a = time.perf_counter()
        est.add_odometry(t, t + 1.0, d, cov)
        times["add_odometry"].append(time.perf_counter() - a)
        if wheel:
            a = time.perf_counter()
            est.add_wheel(t, t + 1.0, 0.25, 0.1)
            times["add_wheel"].append(time.perf_counter() - a)
        a = time.perf_counter()
        est.state()
        times["state"].append(time.perf_counter() - a)
        times["step"].append(time.perf_counter() - step_start)
        t += 1.0
    return times


def stream(steps: int, imu_per_step: int):
    """The readings facade_calls feeds, step by step: (gyro rates, VO increment)."""
    rng = np.random.default_rng(0)
    for _ in range(steps):
        w = [0.1 + 0.001 * rng.standard_normal() for _ in range(imu_per_step)]
        yield w, np.array([0.25, 0.0, 0.1]) + 0.005 * rng.standard_normal(3)


def plain_isam2_steps(steps: int, imu_per_step: int) -> list[float]:
    """Seconds per step of plain gtsam iSAM2 with the factors the isam2 backend builds for the
    facade_calls stream, the same settings, and the same query (newest pose and marginal)."""
    c = EstimatorConfig(backend="isam2")
    isam = gtsam.ISAM2(isam2_params(c))
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    prior = np.square(c.prior_sigma)
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), gtsam.noiseModel.Diagonal.Variances(prior)))
    graph.add(gtsam.PriorFactorVector(B(0), np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, c.gyro_bias_sigma)))
    values.insert(X(0), gtsam.Pose2())
    values.insert(B(0), np.zeros(1))
    isam.update(graph, values)
    vo_noise = gtsam.noiseModel.Gaussian.Covariance(np.diag([1e-4, 1e-4, 1e-4]))
    lateral = (c.wheel_lateral_sigma * 0.25 + c.wheel_sigma_floor) ** 2
    zw, cw = wheel_increment(0.25, 0.1, c.wheel_covariance(0.25, 0.1), lateral)
    a = np.eye(3)
    a[0:2, 0:2] = se2.rot2(-zw[2])
    wheel_noise = gtsam.noiseModel.Gaussian.Covariance(a @ cw @ a.T)
    walk_noise = gtsam.noiseModel.Isotropic.Sigma(1, c.gyro_bias_walk * np.sqrt(c.gyro_bias_segment))
    h = 1.0 / max(imu_per_step, 1)
    gyro_noise = gtsam.noiseModel.Isotropic.Sigma(1, c.gyro_noise_density)
    j0, j1, jb = np.array([[0.0, 0.0, -1.0]]), np.array([[0.0, 0.0, 1.0]]), np.array([[1.0]])
    pose = np.zeros(3)
    out = []
    for k, (w, d) in enumerate(stream(steps, imu_per_step), start=1):
        t = time.perf_counter()
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(*d), vo_noise))
        graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(*zw), wheel_noise))
        graph.add(gtsam.BetweenFactorVector(B(k - 1), B(k), np.zeros(1), walk_noise))
        if imu_per_step:
            z = sum(w) * h
            point = gtsam.Values()
            point.insert(X(k - 1), gtsam.Pose2(0.0, 0.0, pose[2]))
            point.insert(X(k), gtsam.Pose2(0.0, 0.0, pose[2] + z))
            point.insert(B(k), np.zeros(1))
            graph.add(gtsam.LinearContainerFactor(
                gtsam.JacobianFactor(X(k - 1), j0, X(k), j1, B(k), jb, np.zeros(1), gyro_noise), point))
        pose = se2.compose(pose, d)
        values.insert(X(k), gtsam.Pose2(*pose))
        values.insert(B(k), np.zeros(1))
        isam.update(graph, values)
        isam.calculateEstimatePose2(X(k))
        isam.marginalCovariance(X(k))
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300, help="1 s steps per backend (default 300)")
    ap.add_argument("--imu", type=int, default=100, help="IMU samples per step (default 100)")
    args = ap.parse_args()
    if args.steps < 100:
        ap.error("--steps must be >= 100")
    us = 1e6
    base = statistics.median(plain_ekf_cycle(5000)) * us
    print(f"baseline: plain-numpy 3-state EKF cycle  {base:8.1f} us  (1.00x)")
    print(f"{'backend':10s} {'call':24s} {'median us':>10s} {'x baseline':>10s}")
    steps: dict[str, list[float]] = {}
    for backend in ["ekf", "isam2", "fixed_lag"]:
        alone = facade_calls(backend, args.steps, 0, wheel=False)["add_odometry"]
        rows = {"add_odometry (alone)": alone}
        for name, ts in facade_calls(backend, args.steps, args.imu).items():
            rows[f"{name} (full step)" if name in ("add_odometry", "state") else name] = ts
        for name, ts in rows.items():
            m = statistics.median(ts[10:]) * us
            print(f"{backend:10s} {name:24s} {m:10.1f} {m / base:10.2f}")
        steps[backend] = rows["step"]
    tail = slice(args.steps - 50, args.steps)
    plain = plain_isam2_steps(args.steps, args.imu)
    print(f"\nplain gtsam iSAM2 step (same factors)  median {statistics.median(plain[10:]) * us:8.1f} us, "
          f"last 50 steps {statistics.median(plain[tail]) * us:8.1f} us")
    for label, part in [("median", slice(10, None)), ("last 50 steps", tail)]:
        ratio = statistics.median(steps["isam2"][part]) / statistics.median(plain[part])
        print(f"isam2 step / plain gtsam step, {label:13s} {ratio:5.2f}x")
    lag = steps["fixed_lag"]
    flat = statistics.median(lag[tail]) / statistics.median(lag[10:60])
    print(f"fixed_lag step, last 50 / steps 10-60       {flat:5.2f}x")
    for backend, ts in steps.items():
        print(f"{backend:10s} 1 s step: median {statistics.median(ts[10:]) * us:7.1f} us, "
              f"last 50 steps {statistics.median(ts[tail]) * us:7.1f} us")
    print("targets: ekf add_odometry <= 3x baseline; add_imu <= 5 us; every backend step <= 1000 us at "
          f"{args.steps} steps; isam2 <= 3x plain gtsam; fixed_lag flat (last/first ~ 1)")


if __name__ == "__main__":
    main()

"""Per-call cost of the Estimator facades against a plain-numpy 3-state EKF cycle.

Run: python benchmarks/bench_fusion.py [--repeats N]
Prints median microseconds per call and the ratio to the baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from fusion import Estimator, EstimatorConfig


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300, help="1 s steps per backend (default 300)")
    ap.add_argument("--imu", type=int, default=100, help="IMU samples per step (default 100)")
    args = ap.parse_args()
    us = 1e6
    base = statistics.median(plain_ekf_cycle(5000)) * us
    print(f"baseline: plain-numpy 3-state EKF cycle  {base:8.1f} us  (1.00x)")
    print(f"{'backend':10s} {'call':24s} {'median us':>10s} {'x baseline':>10s}")
    for backend in ["ekf", "isam2", "fixed_lag"]:
        alone = facade_calls(backend, args.steps, 0, wheel=False)["add_odometry"]
        rows = {"add_odometry (alone)": alone}
        for name, ts in facade_calls(backend, args.steps, args.imu).items():
            rows[f"{name} (full step)" if name in ("add_odometry", "state") else name] = ts
        for name, ts in rows.items():
            m = statistics.median(ts[10:]) * us
            print(f"{backend:10s} {name:24s} {m:10.1f} {m / base:10.2f}")
    print("targets: ekf add_odometry <= 3x baseline; add_imu <= 5 us; every backend step <= 1000 us")


if __name__ == "__main__":
    main()

"""A fusion demo: a simulated robot with noisy visual odometry, wheel odometry and a biased gyro.

Run: python -m fusion.demo [--steps N] [--seed S]
Prints the trajectory error of raw VO integration and of each fused configuration and backend.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from . import metrics, se2
from .config import EstimatorConfig
from .estimator import Estimator

VO_SIGMA = np.array([0.02, 0.02, 0.03])  # m, m, rad per step
GYRO_BIAS = 0.02  # rad/s
GYRO_SIGMA = 0.01  # rad/s per sample, 100 Hz
WHEEL_SCALE_ERROR = 1.03  # encoders over-report distance by 3 %


def simulate(steps: int, rng: np.random.Generator):
    """True poses and the readings of one 1 s step each: VO increment, wheel (distance, dyaw), gyro."""
    pose = np.zeros(3)
    truth, vo, wheel, gyro = [pose.copy()], [], [], []
    for _ in range(steps):
        turn = rng.choice([0.0, 0.0, 0.0, 0.5, -0.5])
        d = np.array([0.25 if turn == 0.0 else 0.0, 0.0, turn]) + rng.normal(0, [0.02, 0.01, 0.02])
        pose = se2.compose(pose, d)
        truth.append(pose.copy())
        vo.append(d + rng.normal(0, VO_SIGMA))
        dist = float(np.hypot(d[0], d[1])) * WHEEL_SCALE_ERROR
        wheel.append((dist + rng.normal(0, 0.01), d[2] + rng.normal(0, 0.03)))
        gyro.append(d[2] + GYRO_BIAS + rng.normal(0, GYRO_SIGMA, 100))
    return np.array(truth), vo, wheel, gyro


def run(backend: str, sensors: set[str], data) -> tuple[np.ndarray, float]:
    truth, vo, wheel, gyro = data
    est = Estimator(EstimatorConfig(backend=backend, gyro_noise_density=GYRO_SIGMA * 0.1))
    est.reset()
    cov = np.diag(VO_SIGMA ** 2)
    poses = [est.state().pose]
    start = time.perf_counter()
    for k in range(len(vo)):
        t0, t1 = float(k), float(k + 1)
        if "imu" in sensors:
            for i, w in enumerate(gyro[k]):
                est.add_imu(t0 + (i + 1) * 0.01, float(w))
        if "vo" in sensors:
            est.add_odometry(t0, t1, vo[k], cov)
        if "wheel" in sensors:
            est.add_wheel(t0, t1, *wheel[k])
        poses.append(est.state().pose)
    return np.array(poses), (time.perf_counter() - start) / len(vo)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=200, help="1 s steps to simulate (default 200)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    args = ap.parse_args(argv)
    if args.steps < 2:
        ap.error("--steps must be >= 2")
    data = simulate(args.steps, np.random.default_rng(args.seed))
    truth = data[0]
    raw = [np.zeros(3)]
    for d in data[1]:
        raw.append(se2.compose(raw[-1], d))
    rows = [("raw VO (integrated)", "-", np.array(raw), 0.0)]
    for backend in ["ekf", "isam2", "fixed_lag"]:
        for sensors in [{"vo"}, {"vo", "imu"}, {"vo", "wheel", "imu"}, {"wheel", "imu"}]:
            poses, per_step = run(backend, sensors, data)
            rows.append(("+".join(sorted(sensors)), backend, poses, per_step))
    print(f"{args.steps} steps of 1 s, seed {args.seed}; errors against the true trajectory\n")
    print(f"| {'sensors':20s} | {'backend':9s} | ATE RMSE m | final error m | RPE yaw deg | ms/step |")
    print(f"|{'-' * 22}|{'-' * 11}|-----------:|--------------:|------------:|--------:|")
    for name, backend, poses, per_step in rows:
        a = metrics.ate(poses, truth)
        r = metrics.rpe(poses, truth)
        print(f"| {name:20s} | {backend:9s} | {a.trans_rmse:10.3f} | {a.trans_errors[-1]:13.3f} | "
              f"{np.degrees(r.yaw_rmse):11.2f} | {per_step * 1e3:7.2f} |")


if __name__ == "__main__":
    main()

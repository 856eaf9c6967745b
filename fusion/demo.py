"""A fusion demo: a simulated robot with noisy visual odometry, wheel odometry and a biased gyro.

Run: python -m fusion.demo [--steps N] [--seed S] [--seeds K]
Prints the trajectory error of raw VO integration and of each fused configuration and backend, as
means with standard errors over K seeds (default 10): on a single seed, noise can rank the rows
the other way round.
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


SENSOR_SETS = [{"vo"}, {"vo", "imu"}, {"vo", "wheel", "imu"}, {"wheel", "imu"}]


def run(backend: str, sensors: set[str], data) -> tuple[np.ndarray, float]:
    """Fuse `sensors` of `data` with `backend`; the pose after each step and seconds per step."""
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


def table(steps: int, seeds: list[int]) -> list[tuple[str, str, np.ndarray]]:
    """Per row (sensors, backend): an (n_seeds, 4) array of ATE RMSE (m), final error (m), RPE
    yaw RMSE (rad) and seconds per step, one row per seed."""
    rows: dict[tuple[str, str], list] = {}
    for seed in seeds:
        data = simulate(steps, np.random.default_rng(seed))
        truth = data[0]
        raw = [np.zeros(3)]
        for d in data[1]:
            raw.append(se2.compose(raw[-1], d))
        runs = [(("raw VO (integrated)", "-"), np.array(raw), 0.0)]
        for backend in ["ekf", "isam2", "fixed_lag"]:
            for sensors in SENSOR_SETS:
                poses, per_step = run(backend, sensors, data)
                runs.append((("+".join(sorted(sensors)), backend), poses, per_step))
        for key, poses, per_step in runs:
            a = metrics.ate(poses, truth)
            r = metrics.rpe(poses, truth)
            rows.setdefault(key, []).append([a.trans_rmse, a.trans_errors[-1], r.yaw_rmse, per_step])
    return [(name, backend, np.array(v)) for (name, backend), v in rows.items()]


def _mean_se(x: np.ndarray) -> str:
    """'mean +- standard error of the mean' (no error with a single value)."""
    if len(x) == 1:
        return f"{x[0]:.3f}"
    return f"{x.mean():.3f} +- {x.std(ddof=1) / np.sqrt(len(x)):.3f}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=200, help="1 s steps to simulate (default 200)")
    ap.add_argument("--seed", type=int, default=0, help="first random seed (default 0)")
    ap.add_argument("--seeds", type=int, default=10, help="number of seeds, seed .. seed + N - 1 (default 10)")
    args = ap.parse_args(argv)
    if args.steps < 2:
        ap.error("--steps must be >= 2")
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    seeds = list(range(args.seed, args.seed + args.seeds))
    rows = table(args.steps, seeds)
    spread = "mean +- standard error over" if len(seeds) > 1 else "one run,"
    print(f"{args.steps} steps of 1 s; {spread} seeds {seeds[0]}..{seeds[-1]}; errors against the true trajectory\n")
    print(f"| {'sensors':20s} | {'backend':9s} | {'ATE RMSE m':15s} | {'final error m':15s} | "
          f"{'RPE yaw deg':15s} | ms/step |")
    print(f"|{'-' * 22}|{'-' * 11}|{'-' * 16}:|{'-' * 16}:|{'-' * 16}:|--------:|")
    for name, backend, v in rows:
        print(f"| {name:20s} | {backend:9s} | {_mean_se(v[:, 0]):>15s} | {_mean_se(v[:, 1]):>15s} | "
              f"{_mean_se(np.degrees(v[:, 2])):>15s} | {v[:, 3].mean() * 1e3:7.2f} |")
    if len(seeds) > 1:
        print("\nOne seed can say the opposite of the mean (try --seeds 1): compare rows by their means and errors.")


if __name__ == "__main__":
    main()

"""Where the heading error of fused without the refinement comes from, step by step.

Runs the first N val episodes (seed 0, the list of `python -m sims.experiments.consistency`) with
fused (no refinement; --accel: with the accelerometer, the row "fused+accel" of
results/consistency) and compares, on every step, each heading source with the truth:

- the VOT's increment against the true increment, in units of its own sigma (z), split by action
  and by whether the step or the one before it bumped into something;
- the rate gyro integrated over the step with the simulator's true bias, and with the bias the
  estimator holds at that step (the difference is what the bias estimate costs);
- the estimator's heading error and its NEES over (x, y, yaw) in the start frame.

The simulator's true gyro bias is read from the environment (`PointNavEnv._imu.gyro_bias`), which
no localizer sees. Prints a summary and one line per episode; writes nothing else.

    python results/consistency/trace_heading.py --episodes 30 --accel > results/consistency/fused_accel/heading_trace.txt
"""

from __future__ import annotations

import argparse
from multiprocessing import Pool

import numpy as np

COLUMNS = ["episode", "step", "action", "collided", "collided_before", "vo_ex", "vo_ey", "vo_eyaw",
           "vo_sx", "vo_sy", "vo_syaw", "gyro_true_bias_eyaw", "gyro_est_bias_eyaw", "bias_true", "bias_est",
           "ex", "ey", "eyaw", "sx", "sy", "syaw", "nees"]


def trace_episode(job: tuple[int, int, bool]) -> list[list[float]]:
    """One episode's rows (COLUMNS; m, rad, rad/s)."""
    episode_id, n, accel = job
    from fusion import se2
    from fusion.se2 import wrap_angle
    from sims.experiments.runner import _process_env
    from sims.localization import LocalizationMode, LocalizerSpec, build_localizer
    from sims.localization.refined import integrated_gyro_yaw
    from sims.nav.episodes import episode_list
    from sims.nav.policy import MapPlanPolicy
    from sims.world.config import SimConfig
    from sims.world.types import Action, Split

    episode = episode_list(Split.VAL, n, seed=0)[episode_id]
    env = _process_env(SimConfig())
    loc = build_localizer(LocalizerSpec(LocalizationMode.FUSED, refine=False, accel=accel), env)
    obs = env.reset(episode)
    start = np.asarray(episode.start, dtype=float)
    goal = se2.inverse_transform_point(start, episode.goal)
    loc.reset(goal)
    policy = MapPlanPolicy(env.camera, None)
    policy.reset(goal)
    collided, prev, rows = False, start.copy(), []
    for k in range(500):
        action = policy.act(obs, loc.pose(), loc.goal(), collided)
        step = env.step(action)
        if action == Action.STOP:
            break
        loc.update(step, obs)
        true = env.true_pose.copy()
        d = se2.between(prev, true)
        vo, vo_cov = loc.vo_prediction()
        ev = np.asarray(vo, dtype=float) - d
        ev[2] = wrap_angle(ev[2])
        e = np.asarray(loc.pose(), dtype=float) - se2.compose(se2.inverse(start), true)
        e[2] = wrap_angle(e[2])
        cov = np.asarray(loc.covariance(), dtype=float)
        bias = loc._est.state().gyro_bias
        true_bias = env._imu.gyro_bias
        rows.append([episode_id, k, int(action), int(step.collided), int(collided), *ev,
                     *np.sqrt(np.diag(vo_cov)), wrap_angle(integrated_gyro_yaw(step, true_bias) - d[2]),
                     wrap_angle(integrated_gyro_yaw(step, bias) - d[2]), true_bias, bias, *e,
                     *np.sqrt(np.diag(cov)), float(e @ np.linalg.solve(cov, e))])
        prev, collided, obs = true, step.collided, step.obs
    return rows


def summarize(r: np.ndarray) -> None:
    c = {name: r[:, i] for i, name in enumerate(COLUMNS)}
    z = r[:, 5:8] / r[:, 8:11]
    deg = np.degrees

    def line(name: str, m: np.ndarray) -> None:
        print(f"{name:34s} {int(m.sum()):5d} steps: VOT heading error mean {deg(c['vo_eyaw'][m]).mean():+.3f} deg; "
              f"z rms x / y / yaw {' / '.join(f'{v:.2f}' for v in np.sqrt((z[m] ** 2).mean(0)))}; "
              f"|z yaw| > 2 on {100 * np.mean(np.abs(z[m, 2]) > 2):.1f} %")

    print("The VOT's increments against the truth (z: error / the VOT's sigma; 1.00 rms and 4.6 % beyond 2 is honest)")
    line("every step", np.ones(len(r), bool))
    for code, name in ((1, "FORWARD"), (2, "LEFT"), (3, "RIGHT")):
        line(name, c["action"] == code)
    line("a step that bumped", c["collided"] == 1)
    line("the step after a bump", (c["collided_before"] == 1) & (c["collided"] == 0))
    line("no bump on it or the step before", (c["collided_before"] == 0) & (c["collided"] == 0))
    err = deg(c["bias_est"] - c["bias_true"])
    print(f"gyro bias estimate - truth: rms {np.sqrt(np.mean(err ** 2)):.3f} deg/s over every step")
    print("\nper episode: steps, bumps, at the end: bias error (deg/s), heading error (deg); summed over the"
          "\nepisode: VOT heading error, gyro heading error with the estimated bias, with the true bias (deg);"
          "\nNEES mean and its share of the summed NEES")
    total = c["nees"].sum()
    for i in np.unique(c["episode"]):
        m = c["episode"] == i
        print(f"  {int(i):3d} {int(m.sum()):4d} {int(c['collided'][m].sum()):4d}  {err[m][-1]:+.3f}  "
              f"{deg(c['eyaw'][m][-1]):+6.1f}  {deg(c['vo_eyaw'][m].sum()):+6.1f}  "
              f"{deg(c['gyro_est_bias_eyaw'][m].sum()):+6.1f}  {deg(c['gyro_true_bias_eyaw'][m].sum()):+5.1f}  "
              f"{c['nees'][m].mean():5.1f}  {100 * c['nees'][m].sum() / total:4.1f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=30, help="first N val episodes, seed 0 (default 30)")
    ap.add_argument("--accel", action="store_true", help="fused+accel (default: fused)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    args = ap.parse_args()
    jobs = [(i, args.episodes, args.accel) for i in range(args.episodes)]
    with Pool(args.workers) as pool:
        rows = [row for rs in pool.imap(trace_episode, jobs) for row in rs]
    print(f"fused{'+accel' if args.accel else ''} without the refinement, {args.episodes} val episodes (seed 0)\n")
    summarize(np.array(rows, dtype=float))


if __name__ == "__main__":
    main()

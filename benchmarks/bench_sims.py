"""Throughput of the simulator and of VO data collection, against the raw render measured in the same run.

Run: python benchmarks/bench_sims.py [--repeats N] [--steps N] [--samples N]

Baseline: pybullet's TinyRenderer drawing one 341x192 RGB-D frame (`PointNavEnv.render_rgbd`,
noise-free). Then, each as steps per second and as its cost in baseline renders:
- a full `PointNavEnv.step` (render, RGB and depth noise, actuation noise, collisions, IMU, wheels);
- that step plus `MapPlanPolicy` with oracle localization (when sims.nav.policy and sims.localization
  import);
and VO collection (`sims.collect`, 160x80 frames) in samples per second with 1 and 2 workers,
against a 160x80 render. Renders and steps take turns within each of `--repeats` repeats and the
figures are medians (ratios per repeat, then the median), so a load that changes during the run
affects baseline and candidates alike.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

sys.path.insert(0, os.fspath(Path(__file__).resolve().parents[1]))

import numpy as np

from sims.data.collection import CollectParams, collect
from sims.world.config import SimConfig
from sims.world.env import PointNavEnv
from sims.nav.episodes import episode_list
from sims.world.robot import relative
from sims.world.types import Action

ACTIONS = (Action.LEFT, Action.LEFT, Action.FORWARD, Action.RIGHT)  # varied views, few collisions


def timed(run: Callable[[int], None], n: int) -> float:
    """Rate n / seconds of one `run(n)`."""
    t = time.perf_counter()
    run(n)
    return n / (time.perf_counter() - t)


def render_loop(env: PointNavEnv) -> Callable[[int], None]:
    """Noise-free RGB-D renders, turning on the spot so every frame differs."""
    env.reset(episode_list("train", 1, seed=0)[0])
    pose = env.true_pose

    def run(k: int) -> None:
        for i in range(k):
            env.render_rgbd((pose[0], pose[1], pose[2] + 0.1 * i))

    return run


def step_loop(env: PointNavEnv) -> Callable[[int], None]:
    """Full environment steps."""
    env.reset(episode_list("train", 1, seed=0)[0])

    def run(k: int) -> None:
        for i in range(k):
            env.step(ACTIONS[i % len(ACTIONS)])

    return run


def policy_loop(env: PointNavEnv) -> Callable[[int], None] | None:
    """Env step + MapPlanPolicy.act + OracleLocalizer.update; None if either is not available."""
    try:
        from sims.localization import OracleLocalizer
        from sims.nav.policy import MapPlanPolicy
    except ImportError as err:
        print(f"(policy step skipped: {err})")
        return None
    episodes = iter(episode_list("train", 200, seed=0))
    policy = MapPlanPolicy(env.camera)
    loc = OracleLocalizer(lambda: env.true_pose)
    state = {}

    def start() -> None:
        ep = next(episodes)
        state["obs"] = env.reset(ep)
        goal = relative(np.asarray(ep.start), np.array([*ep.goal, 0.0]))[:2]
        loc.reset(goal)
        policy.reset(goal)
        state["collided"] = False

    def run(k: int) -> None:
        for _ in range(k):
            action = policy.act(state["obs"], loc.pose(), loc.goal(), state["collided"])
            if action is Action.STOP:
                start()  # the episode is over; a new one starts (counted in this step)
                continue
            prev = state["obs"]
            result = env.step(action)
            loc.update(result, prev)
            state["obs"], state["collided"] = result.obs, result.collided

    start()
    return run


def interleaved(loops: dict[str, Callable[[int], None]], repeats: int, n: int) -> dict[str, list[float]]:
    """Rates of every loop, taking turns within each repeat so that all of them see the same
    machine load; one untimed warm-up call each (the first renders of a scene upload textures)."""
    for run in loops.values():
        run(3)
    rates: dict[str, list[float]] = {name: [] for name in loops}
    for _ in range(repeats):
        for name, run in loops.items():
            rates[name].append(timed(run, n))
    return rates


def collection_rate(samples: int, workers: int, shard_size: int) -> tuple[float, str]:
    """Samples per second of a fresh collection (process start-up included) and a digest of its
    shards, to confirm the worker count does not change the data."""
    params = CollectParams(split="train", samples=samples, shard_size=shard_size, seed=0)
    with tempfile.TemporaryDirectory(prefix="bench_collect_") as tmp:
        t = time.perf_counter()
        manifest = collect(params, tmp, workers=workers, progress=False)
        elapsed = time.perf_counter() - t
    return samples / elapsed, ",".join(e["sha256"][:8] for e in manifest["shards"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats for renders and steps")
    parser.add_argument("--steps", type=int, default=60, help="renders / steps per repeat")
    parser.add_argument("--samples", type=int, default=200, help="samples per collection run")
    parser.add_argument("--collect-repeats", type=int, default=1, help="collection runs per worker count")
    args = parser.parse_args()

    envs = [PointNavEnv(SimConfig()) for _ in range(3)] + [PointNavEnv(SimConfig().with_camera_size(160, 80))]
    loops = {"render": render_loop(envs[0]), "step": step_loop(envs[1])}
    policy = policy_loop(envs[2])
    if policy is not None:
        loops["policy"] = policy
    loops["render_small"] = render_loop(envs[3])
    rates = interleaved(loops, args.repeats, args.steps)
    for env in envs:
        env.close()
    # ratios per repeat, then the median: robust to load that changes between repeats
    cost = {name: statistics.median(r / x for r, x in zip(rates["render"], rates[name])) for name in rates}
    fps = {name: statistics.median(r) for name, r in rates.items()}
    print(f"baseline render 341x192           : {fps['render']:8.1f} fps")
    print(f"full env step 341x192             : {fps['step']:8.1f} steps/s   cost {cost['step']:5.2f} x render")
    if "policy" in fps:
        print(f"env step + policy (oracle loc.)   : {fps['policy']:8.1f} steps/s   "
              f"cost {cost['policy']:5.2f} x render")
    print(f"render 160x80 (collection size)   : {fps['render_small']:8.1f} fps   "
          f"cost {cost['render_small']:5.2f} x the 341x192 render")

    shard_size = max(1, args.samples // 4)
    digests = {}
    for workers in (1, 2):
        runs = [collection_rate(args.samples, workers, shard_size) for _ in range(args.collect_repeats)]
        rate, digests[workers] = statistics.median(r for r, _ in runs), runs[0][1]
        # each sample needs one new render (frame t is the previous sample's frame t+1)
        print(f"collect 160x80, {workers} worker(s)       : {rate:8.1f} samples/s   "
              f"{rate / fps['render_small']:5.2f} x the 160x80 render rate")
    print(f"shards identical for 1 and 2 workers: {digests[1] == digests[2]}  (os.cpu_count() = {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.2f})")


if __name__ == "__main__":
    main()

"""Speed-up of VO data collection on Ray: 1 against 2 local Ray workers, with the local executor
measured in the same run.

Run: python benchmarks/bench_scaleout.py [--repeats N] [--samples N] [--shards N]

Each configuration writes a fresh collection of --samples 160x80 samples in --shards shards, timed
from the call to `sims.collect.collect` to its return. Configurations: local 1 worker (this
process; the baseline), local pool of 2 processes (their start-up included), Ray with 1 worker,
Ray with 2 workers. For Ray the start-up is timed apart: a local instance with that many CPUs is
started and each of its worker processes imports the simulator, then the collection runs on it
(a user of `python -m sims.collect --executor ray` pays both). They take turns within each
repeat, so a load that changes during the run affects all of them; the speed-ups are ratios per
repeat, then the median. Needs the `distributed` extra.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.fspath(Path(__file__).resolve().parents[1]))

from sims.data.collection import CollectParams, collect  # noqa: E402
from sims.executor import Executor, import_ray  # noqa: E402

CONFIGS = {"local x1": (Executor.LOCAL, 1), "local x2": (Executor.LOCAL, 2),
           "ray x1": (Executor.RAY, 1), "ray x2": (Executor.RAY, 2)}


def _warm_worker() -> int:
    import sims.world.env  # noqa: F401  (what a shard task imports first)

    time.sleep(1.0)  # held, so that each warm-up task starts its own worker process
    return os.getpid()


def start_ray(workers: int) -> float:
    """Start a local Ray instance with `workers` CPUs and warm its workers; seconds it took."""
    ray = import_ray()
    t = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, logging_level="WARNING")
    pids = ray.get([ray.remote(num_cpus=1)(_warm_worker).remote() for _ in range(workers)])
    assert len(set(pids)) == workers, pids
    return time.perf_counter() - t - 1.0


def timed_collection(params: CollectParams, executor: Executor, workers: int) -> tuple[float, str]:
    """Seconds of one fresh collection and a digest of its shards."""
    with tempfile.TemporaryDirectory(prefix="bench_scaleout_") as tmp:
        t = time.perf_counter()
        manifest = collect(params, tmp, workers=workers, progress=False, executor=executor)
        elapsed = time.perf_counter() - t
    return elapsed, ",".join(e["sha256"][:8] for e in manifest["shards"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per configuration (default 3)")
    parser.add_argument("--samples", type=int, default=1200, help="samples per collection (default 1200)")
    parser.add_argument("--shards", type=int, default=8, help="shards per collection (default 8)")
    args = parser.parse_args()
    params = CollectParams(split="train", samples=args.samples, shard_size=-(-args.samples // args.shards), seed=0)
    ray = import_ray()
    seconds: dict[str, list[float]] = {name: [] for name in CONFIGS}
    startup: dict[str, list[float]] = {name: [] for name, (ex, _) in CONFIGS.items() if ex is Executor.RAY}
    digests: dict[str, str] = {}
    for r in range(args.repeats):
        for name, (executor, workers) in CONFIGS.items():
            if executor is Executor.RAY:
                startup[name].append(start_ray(workers))
            try:
                s, digests[name] = timed_collection(params, executor, workers)
            finally:
                if executor is Executor.RAY:
                    ray.shutdown()
            seconds[name].append(s)
            up = f" (+ {startup[name][-1]:.1f} s start-up)" if name in startup else ""
            print(f"repeat {r + 1}/{args.repeats} {name:9s}: {s:6.1f} s{up}", file=sys.stderr)
    print(f"\ncollection of {args.samples} samples at 160x80 in {args.shards} shards, {args.repeats} repeats "
          f"(medians; os.cpu_count() = {os.cpu_count()}, load average {os.getloadavg()[0]:.2f})")
    base = seconds["local x1"]
    for name in CONFIGS:
        med = statistics.median(seconds[name])
        ratio = statistics.median(b / s for b, s in zip(base, seconds[name]))
        up = f"   start-up {statistics.median(startup[name]):4.1f} s" if name in startup else ""
        print(f"  {name:9s}: {med:6.1f} s  {args.samples / med:6.1f} samples/s  {ratio:5.2f}x local x1{up}")
    speedup = statistics.median(a / b for a, b in zip(seconds["ray x1"], seconds["ray x2"]))
    total = statistics.median((a + sa) / (b + sb) for a, sa, b, sb in zip(
        seconds["ray x1"], startup["ray x1"], seconds["ray x2"], startup["ray x2"]))
    print(f"Ray speed-up, 1 -> 2 workers: {speedup:.2f}x on a started instance, {total:.2f}x with start-up")
    print(f"shards identical across all configurations: {len(set(digests.values())) == 1}")


if __name__ == "__main__":
    main()

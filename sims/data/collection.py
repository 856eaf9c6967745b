"""Collect VO training pairs in the simulator: `python -m sims.collect --split train --samples N --out DIR`.

Each sample is one action of a shortest-path episode (random start, sampled goal, as in
sims.nav.episodes): the frames before and after, the action, the true SE(2) increment, the collision
flag, the step's IMU samples and wheel reading (schema in vo_model.schema). The expert (sims.nav.expert) is greedy on
the geodesic distance map from the goal and reads the TRUE pose and map, which data collection may do;
the actuation is noisy, so the increments scatter around the nominal motion as they do at test time.
STOP is never stored.

Frames are rendered at the stored size by default. With `--render-size`, the camera renders at
that size and each frame is shrunk to the stored one exactly as the navigation loop's VO front end
shrinks its camera's frames (rows cropped to the stored aspect, RGB area-averaged, depth
nearest-sampled; `vo_model.imageops.model_input`), so a model trained on the collection sees what
it will see in the loop: smoother, less noisy frames than a point-sampled render at the small size
(21 grey levels apart on average at 80x40 from 341x192). The shrunk frames' optical axis is where
the shrink puts the render's, not at (W/2, H/2 - 1): `vo_model.evaluate_refine` and
`evaluate_compass` assume a render at the stored size.

Work is split into shards of `--shard-size` samples. Shard k depends only on (seed, split, k) and
the parameters: it draws its own scenes from the split's seed range and its own noise, so shards
run in parallel (`--workers` processes, or one Ray task each with `--executor ray`), the output is
the same for any executor and worker count, and a re-run skips the shards already written. Each
shard is written under a temporary name and renamed when complete, so an interrupted run leaves
only whole shards (and temporary files that the next run removes).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing as mp
import os
import re
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from sims.data.writer import COMPRESSION, depth_mm, shard_entry, write_manifest, write_shard_file
from sims.executor import Executor, add_executor_args, check_executor_args, run_unordered
from sims.nav.episodes import sample_episode
from sims.nav.expert import ShortestPathFollower
from sims.world.config import SimConfig
from sims.world.env import PointNavEnv
from sims.world.scene import scene_geometry, scene_seeds
from sims.world.types import Observation, Split
from vo_model.files import TEMP_SUFFIX
from vo_model.schema import DEPTH_SCALE, EPISODE_STRIDE, MANIFEST_NAME, SCHEMA_VERSION, field_shapes



class CollectionMismatch(ValueError):
    """The output directory holds a collection made with other parameters."""


@dataclass(frozen=True)
class CollectParams:
    """Everything that determines the content of a collection (sizes in pixels, distances in m)."""

    split: str = "train"
    samples: int = 1000
    shard_size: int = 1000
    seed: int = 0
    width: int = 160
    height: int = 80
    noise_free: bool = False
    episodes_per_scene: int = 4  # consecutive episodes in one scene: a scene build costs ~10 steps
    max_episode_steps: int = 500  # Habitat's episode limit
    goal_radius: float = 0.3  # the episode ends (STOP, not stored) within this geodesic distance
    compression: str = "gzip"  # a key of COMPRESSION
    render_size: tuple[int, int] | None = None  # (width, height) the camera renders at; None: (width, height)

    def __post_init__(self) -> None:
        Split(self.split)
        if self.render_size is not None:
            rw, rh = (int(v) for v in self.render_size)
            if rw < self.width or rh < self.height:
                raise ValueError(f"render_size must be at least the stored {self.width}x{self.height}, "
                                 f"got {rw}x{rh}")
            if round(rw * self.height / self.width) > rh:
                raise ValueError(f"render_size {rw}x{rh} is wider than the stored aspect "
                                 f"{self.width}x{self.height}: its rows cannot be cropped to it")
            object.__setattr__(self, "render_size", (rw, rh))
        if self.compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(COMPRESSION)}, got {self.compression!r}")
        for name in ("samples", "shard_size", "width", "height", "episodes_per_scene", "max_episode_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")

    def sim_config(self) -> SimConfig:
        """The simulator's configuration; its camera renders at `render_size` when one is set."""
        cfg = SimConfig().with_camera_size(*(self.render_size or (self.width, self.height)))
        return cfg.without_noise() if self.noise_free else cfg

    def shard_key(self) -> dict:
        """The parameters that fix a shard's content: all but `samples`, which only sets how many
        shards there are (and the size of the last), so a collection can be extended later.
        `render_size` is left out when unset, so collections made before it existed keep their
        fingerprint."""
        key = asdict(self)
        del key["samples"]
        if self.render_size is None:
            del key["render_size"]
        else:
            key["render_size"] = list(self.render_size)
        return key

    def fingerprint(self) -> str:
        """Short hash of `shard_key`, the simulator configuration and the schema version."""
        key = {**self.shard_key(), "config": asdict(self.sim_config()), "schema_version": SCHEMA_VERSION}
        return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class ShardJob:
    index: int
    samples: int


def shard_plan(params: CollectParams) -> list[ShardJob]:
    """Shards 0..n-1 of `shard_size` samples each; the last one takes the remainder."""
    n = math.ceil(params.samples / params.shard_size)
    return [ShardJob(k, min(params.shard_size, params.samples - k * params.shard_size)) for k in range(n)]


def shard_name(split: str, index: int) -> str:
    return f"{split}-{index:05d}.h5"


# ---------------------------------------------------------------------------------------------
# One shard


def _shard_rng(params: CollectParams, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([params.seed, Split(params.split).code, index]))


def shrink_frames(obs: Observation, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """RGB (height, width, 3) uint8 and depth (height, width) float32 metres of `obs` as the VO
    front end takes them: rows centre-cropped to the aspect width / height, RGB area-averaged (then
    rounded back to uint8), depth nearest-sampled (`vo_model.imageops.model_input`)."""
    from vo_model.imageops import crop_to_aspect, model_input

    rgb = model_input("rgb", crop_to_aspect(obs.rgb, width, height), (height, width)).numpy()
    depth = model_input("depth", crop_to_aspect(obs.depth, width, height), (height, width)).numpy()
    return np.rint(rgb * 255.0).clip(0, 255).astype(np.uint8), depth.astype(np.float32)


def generate_samples(params: CollectParams, index: int,
                     count: int) -> Iterator[dict[str, np.ndarray | int | float]]:
    """The first `count` samples of shard `index`, one dict per executed action (schema fields)."""
    split = Split(params.split)
    seeds = scene_seeds(split)
    rng = _shard_rng(params, index)
    cfg = params.sim_config()

    def frames(o: Observation) -> tuple[np.ndarray, np.ndarray]:
        if params.render_size is None:
            return o.rgb, o.depth
        return shrink_frames(o, params.width, params.height)

    produced = 0
    local_episode = 0
    # A fresh environment per shard, so no state carries over from whatever ran before in the process.
    with PointNavEnv(cfg) as env:
        while produced < count:
            scene_seed = int(seeds[int(rng.integers(len(seeds)))])
            _, _, inflated = scene_geometry(scene_seed, cfg)
            for _ in range(params.episodes_per_scene):
                episode_id = index * EPISODE_STRIDE + local_episode
                local_episode += 1
                try:
                    episode = sample_episode(inflated, rng, episode_id=episode_id, split=split,
                                             scene_seed=scene_seed)
                except ValueError:
                    break  # a scene without a valid start/goal pair: draw another scene
                obs = env.reset(episode, seed=int(rng.integers(2**62)))
                rgb_t, depth_t = frames(obs)
                follower = ShortestPathFollower(inflated, episode.goal)
                for step_index in range(params.max_episode_steps):
                    pose = env.true_pose
                    if follower.distance((pose[0], pose[1])) < params.goal_radius:
                        break
                    action = follower.act(pose)
                    result = env.step(action)
                    follower.observe(action, result.collided, float(pose[2]))
                    rgb_t1, depth_t1 = frames(result.obs)
                    yield {
                        "rgb_t": rgb_t, "depth_t": depth_mm(depth_t),
                        "rgb_t1": rgb_t1, "depth_t1": depth_mm(depth_t1),
                        "action": int(action), "increment": result.true_delta, "collided": result.collided,
                        "imu_gyro_z": result.imu.gyro_z, "imu_accel_xy": result.imu.accel_xy,
                        "wheel": np.array([result.wheel.distance, result.wheel.dyaw]),
                        "pose_t0": pose, "scene_seed": scene_seed, "episode_id": episode_id, "step": step_index,
                    }
                    produced += 1
                    if produced >= count:
                        return
                    rgb_t, depth_t = rgb_t1, depth_t1


def write_shard(out: Path, params: CollectParams, job: ShardJob,
                progress: Callable[[int], None] | None = None) -> dict:
    """Collect shard `job` into `out` (temporary name, renamed when complete); its manifest entry."""
    cfg = params.sim_config()
    final = out / shard_name(params.split, job.index)
    attrs = {"schema_version": SCHEMA_VERSION, "split": params.split, "shard_index": job.index,
             "seed": params.seed, "fingerprint": params.fingerprint(), "width": params.width,
             "height": params.height, "imu_samples": cfg.imu_samples_per_step,
             "imu_dt": cfg.robot.step_duration / cfg.imu_samples_per_step, "depth_scale": DEPTH_SCALE,
             "config": json.dumps(asdict(cfg)), "params": json.dumps(params.shard_key())}
    write_shard_file(final, attrs, field_shapes(params.height, params.width, cfg.imu_samples_per_step),
                     job.samples, generate_samples(params, job.index, job.samples), params.compression,
                     progress)
    return shard_entry(final, job.index, job.samples)


def shard_is_complete(path: Path, params: CollectParams, job: ShardJob) -> bool:
    """Whether `path` is a finished shard of `job` with these parameters. A shard of other
    parameters raises CollectionMismatch rather than being overwritten."""
    import h5py

    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            fingerprint = str(f.attrs["fingerprint"])
            n = int(f["action"].shape[0])
    except (OSError, KeyError):
        return False  # unreadable: not one of ours, or damaged outside this tool; rewrite it
    if fingerprint != params.fingerprint():
        raise CollectionMismatch(f"{os.fspath(path)!r} was collected with other parameters "
                                 f"(fingerprint {fingerprint}, now {params.fingerprint()}); use another --out")
    return n == job.samples


# ---------------------------------------------------------------------------------------------
# The whole collection

_PROGRESS_QUEUE = None


def _init_worker(queue) -> None:
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = queue


def _report(n: int) -> None:
    _PROGRESS_QUEUE.put(n)


def _pool_task(args: tuple[str, CollectParams, ShardJob]) -> dict:
    out, params, job = args
    return write_shard(Path(out), params, job, progress=_report)


def _shard_task(args: tuple[str, CollectParams, ShardJob]) -> dict:
    """One shard as a Ray task: written where the task runs, so on a cluster OUT must be a
    folder every node mounts."""
    out, params, job = args
    return write_shard(Path(out), params, job)


def _write_manifest(out: Path, params: CollectParams, entries: dict[int, dict], planned: int) -> dict:
    shards = [entries[k] for k in sorted(entries)]
    return write_manifest(out, {
        "schema_version": SCHEMA_VERSION, "split": params.split, "seed": params.seed,
        "fingerprint": params.fingerprint(), "params": asdict(params),
        "config": asdict(params.sim_config()), "planned_shards": planned,
        "complete": len(shards) == planned, "samples": sum(e["samples"] for e in shards), "shards": shards,
    })


def collect(params: CollectParams, out: str | os.PathLike, workers: int | None = None, progress: bool = True,
            executor: Executor | str = Executor.LOCAL, address: str | None = None) -> dict:
    """Write the collection `params` into `out` and return its manifest. Complete shards already
    there are kept; stale temporary files are removed first.

    `executor` LOCAL runs `workers` processes (None: 1); RAY runs one Ray task per shard, at most
    `workers` at once (None: every CPU of the Ray instance), on the cluster at `address` (see
    sims.executor.run_unordered) -- there `out` must be a folder every node mounts."""
    from tqdm import tqdm

    executor = Executor(executor)
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*" + TEMP_SUFFIX):
        stale.unlink()
    old = {}
    if (out / MANIFEST_NAME).is_file():
        with open(out / MANIFEST_NAME, encoding="utf-8") as f:
            previous = json.load(f)
        if previous.get("fingerprint") != params.fingerprint():
            raise CollectionMismatch(f"{os.fspath(out)!r} holds a collection with other parameters "
                                     f"({previous.get('params')}); use another --out")
        old = {e["file"]: e for e in previous.get("shards", [])}

    plan = shard_plan(params)
    entries: dict[int, dict] = {}
    todo = []
    for job in plan:
        path = out / shard_name(params.split, job.index)
        if shard_is_complete(path, params, job):
            entry = old.get(path.name)
            if entry is None or entry["bytes"] != path.stat().st_size or entry["samples"] != job.samples:
                entry = shard_entry(path, job.index, job.samples)
            entries[job.index] = entry
        else:
            todo.append(job)
    _write_manifest(out, params, entries, len(plan))

    bar = tqdm(total=params.samples, initial=sum(e["samples"] for e in entries.values()), unit="sample",
               desc=f"collect {params.split}", disable=not progress, dynamic_ncols=True)
    try:
        if executor is Executor.RAY and todo:
            _run_ray(out, params, todo, workers, address, bar, entries, len(plan))
        elif workers is None or workers == 1 or len(todo) <= 1:
            for job in todo:
                entries[job.index] = write_shard(out, params, job, progress=bar.update)
                _write_manifest(out, params, entries, len(plan))
        else:
            _run_pool(out, params, todo, min(workers, len(todo)), bar, entries, len(plan))
    finally:
        bar.close()
    return _write_manifest(out, params, entries, len(plan))


def _run_ray(out: Path, params: CollectParams, todo: list[ShardJob], workers: int | None,
             address: str | None, bar, entries: dict[int, dict], planned: int) -> None:
    tasks = [(os.fspath(out.resolve()), params, job) for job in todo]
    for _, entry in run_unordered(_shard_task, tasks, Executor.RAY, workers, address):
        if not (out / entry["file"]).is_file():
            raise RuntimeError(f"shard {entry['file']} was written by a Ray worker where {os.fspath(out)!r} "
                               "is not this machine's folder: on a cluster, --out must be a folder "
                               "every node mounts")
        entries[entry["index"]] = entry
        _write_manifest(out, params, entries, planned)
        bar.update(entry["samples"])


def _run_pool(out: Path, params: CollectParams, todo: list[ShardJob], workers: int, bar,
              entries: dict[int, dict], planned: int) -> None:
    # fork where the platform has it: no re-import of the caller's main module (scripts fed on stdin,
    # notebooks) and no start-up cost; shards build all their state themselves, so nothing inherited
    # changes the data. A worker that dies raises BrokenProcessPool here instead of hanging the run.
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    queue = ctx.Queue()
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(queue,)) as pool:
        pending = {pool.submit(_pool_task, (os.fspath(out), params, job)) for job in todo}
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                while not queue.empty():
                    bar.update(queue.get())
                for future in done:
                    entry = future.result()
                    entries[entry["index"]] = entry
                    _write_manifest(out, params, entries, planned)
        except BaseException:
            for future in pending:
                future.cancel()
            raise
    while not queue.empty():
        bar.update(queue.get())


# ---------------------------------------------------------------------------------------------
# Command line


def _size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 160x80, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _int_at_least(minimum: int, what: str):
    """An argparse type: an integer >= minimum."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {what} integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected a {what} integer, got {value}")
        return value
    return parse


_positive = _int_at_least(1, "positive")
_non_negative = _int_at_least(0, "non-negative")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sims.collect",
        description="Collect VO training pairs (RGB-D before/after one action, true SE(2) increment, "
                    "IMU and wheel readings) by running a shortest-path expert with noisy actuation "
                    "in procedural scenes of one split. Output: HDF5 shards and manifest.json in --out "
                    "(schema: vo_model/schema.py). Re-running the same command resumes: complete shards are "
                    "kept, the rest are written; the result does not depend on --workers.",
        epilog="Each sample: rgb_t, depth_t (uint16 mm), rgb_t1, depth_t1, action, true increment "
               "(dx, dy, dyaw; REP-103, body frame at t0), collided, IMU samples, wheel reading, pose_t0, "
               "scene_seed, episode_id, step; read it back with vo_model.schema.PairCollection(DIR). Example: "
               "python -m sims.collect --split train --samples 100000 --out data/vo_train --workers 2 "
               "(on a Ray cluster: --executor ray --ray-address auto, with --out on a shared folder)")
    add = parser.add_argument
    add("--split", required=True, choices=[s.value for s in Split],
        help="which split's scene seeds to use (train 0-9999, val 10000-10999, test 11000-11999)")
    add("--samples", required=True, type=_positive, help="total number of samples (actions)")
    add("--out", required=True, type=Path, help="output directory (created if needed)")
    add_executor_args(parser, "shard")
    add("--shard-size", type=_positive, default=1000,
        help="samples per shard, the unit of work and of resuming (default: 1000)")
    add("--seed", type=_non_negative, default=0,
        help="master seed; shard k draws from a seed derived from (seed, split, k) (default: 0)")
    add("--size", type=_size, default=(160, 80), metavar="WxH",
        help="frame size in pixels; the camera renders at this size, HFOV 70 deg kept (default: 160x80)")
    add("--render-size", type=_size, default=None, metavar="WxH",
        help="render at this size and shrink each frame to --size as the navigation loop's VO front "
             "end does (rows cropped to the aspect, RGB area-averaged, depth nearest-sampled), e.g. "
             "--size 80x40 --render-size 341x192 for pairs that look like the loop's (default: render "
             "at --size)")
    add("--noise-free", action="store_true",
        help="switch off every noise source (actuation, RGB, depth, IMU, wheels)")
    add("--compression", choices=sorted(COMPRESSION), default="gzip",
        help="HDF5 filter of the image datasets (gzip level 4: smallest; lzf: ~2x faster "
             "to write and read, ~17%% larger; default: gzip)")
    add("--episodes-per-scene", type=_positive, default=4,
        help="consecutive episodes drawn in one scene (default: 4)")
    add("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    check_executor_args(parser, args)
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {os.fspath(args.out)!r} exists and is not a directory")
    try:
        params = CollectParams(split=args.split, samples=args.samples, shard_size=args.shard_size,
                               seed=args.seed, width=args.size[0], height=args.size[1],
                               noise_free=args.noise_free, episodes_per_scene=args.episodes_per_scene,
                               compression=args.compression, render_size=args.render_size)
    except ValueError as err:
        parser.error(f"--render-size: {err}")
    try:
        manifest = collect(params, args.out, workers=args.workers, progress=not args.quiet,
                           executor=args.executor, address=args.ray_address)
    except CollectionMismatch as err:
        parser.error(str(err))
    print(f"{manifest['samples']} samples in {len(manifest['shards'])} shards -> {os.fspath(args.out)}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

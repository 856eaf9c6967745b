"""Where independent tasks run: this process, a process pool on this machine, or Ray tasks on a
local Ray instance or a cluster, and the command-line arguments that choose one. A leaf of
sims: data collection and the experiments both use it.

The work handed to an executor is a pure function of its argument (one episode with one
localization mode, one collection shard), so every executor gives the same results for the same
seeds; only the order in which tasks finish differs, and `run_unordered` yields each result with
the index of its task so that callers can put them back in order.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator
from enum import Enum
from functools import partial
from typing import Any, TypeVar

__all__ = ["Executor", "ExecutorUnavailable", "RAY_INSTALL_HINT", "import_ray", "run_unordered",
           "add_executor_args", "check_executor_args"]

T = TypeVar("T")
R = TypeVar("R")

RAY_INSTALL_HINT = "pip install '.[distributed]' (or: pip install 'ray>=2.9')"


class Executor(str, Enum):
    """How tasks are spread out."""

    LOCAL = "local"  # this process (1 worker) or a process pool of this machine
    RAY = "ray"  # Ray tasks: a local Ray instance, or the cluster at an address


class ExecutorUnavailable(RuntimeError):
    """The executor asked for cannot run here (its library is not installed)."""


def import_ray():
    """The `ray` module, or ExecutorUnavailable saying how to install it."""
    try:
        import ray
    except ImportError as err:
        raise ExecutorUnavailable(f"the ray executor needs Ray, which is not installed: "
                                  f"{RAY_INSTALL_HINT}") from err
    return ray


def _call(fn: Callable[[T], R], item: T) -> R:
    return fn(item)


def _call_indexed(fn: Callable[[T], R], pair: tuple[int, T]) -> tuple[int, R]:
    index, item = pair
    return index, fn(item)


def run_unordered(fn: Callable[[T], R], items: Iterable[T], executor: Executor | str = Executor.LOCAL,
                  workers: int | None = None, address: str | None = None,
                  start_method: str = "spawn") -> Iterator[tuple[int, R]]:
    """Apply `fn` to every item and yield `(index, result)` as tasks finish.

    `fn` must be a module-level function (it is pickled by reference) and pure: its result may
    depend only on its argument. `workers`: processes for LOCAL (default 1: everything runs in
    this process, in order); for RAY the most tasks in flight at once (default: every CPU the Ray
    instance has) and, when this call starts the local instance itself, its CPU count.
    `address`: the Ray cluster to join ("auto", "HEAD_IP:6379", ...); None joins the one in
    the RAY_ADDRESS environment variable, else starts a local instance for this call.
    An exception in a task is raised here, and tasks not yet started are cancelled.
    """
    executor = Executor(executor)
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if executor is Executor.RAY:
        yield from _run_ray(fn, items, workers, address)
        return
    if address is not None:
        raise ValueError("address is only used by the ray executor")
    if workers is None or workers == 1:
        for index, item in enumerate(items):
            yield index, fn(item)
        return
    with mp.get_context(start_method).Pool(workers) as pool:
        yield from pool.imap_unordered(partial(_call_indexed, fn), enumerate(items))


def _run_ray(fn: Callable[[T], R], items: Iterable[T], workers: int | None,
             address: str | None) -> Iterator[tuple[int, R]]:
    ray = import_ray()
    owns = not ray.is_initialized()
    if owns:
        options: dict[str, Any] = {"address": address, "include_dashboard": False,
                                   "logging_level": logging.WARNING}
        if address is None and not os.environ.get("RAY_ADDRESS"):
            options["num_cpus"] = workers or os.cpu_count() or 1
        ray.init(**options)
    pending: dict[Any, int] = {}
    try:
        in_flight = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        # One CPU per task, as each task is single-threaded (Ray sets OMP_NUM_THREADS to match).
        # A task whose worker process dies is retried: the functions run here are pure.
        remote = ray.remote(num_cpus=1, max_retries=2)(_call)
        queue = iter(enumerate(items))

        def fill() -> None:
            for index, item in queue:
                pending[remote.remote(fn, item)] = index
                if len(pending) >= in_flight:
                    return

        fill()
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                index = pending.pop(ref)
                yield index, ray.get(ref)
            fill()
    finally:
        for ref in pending:
            ray.cancel(ref)
        if owns:
            ray.shutdown()


def add_executor_args(ap: argparse.ArgumentParser, unit: str) -> None:
    """--executor, --ray-address and --workers; `unit` names what one task is (episode, shard)."""
    ap.add_argument("--executor", choices=[e.value for e in Executor], default=Executor.LOCAL.value,
                    help=f"where the {unit}s run: 'local' (this machine, --workers processes) or "
                         f"'ray' (Ray tasks, one per {unit}; needs the distributed extra: "
                         "pip install '.[distributed]'). Results do not depend on it (default local)")
    ap.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="with --executor ray: the cluster to join, e.g. 'auto' on a node of a "
                         "cluster started with `ray start`, or HEAD_IP:6379 (default: "
                         "$RAY_ADDRESS, else a local Ray instance)")
    ap.add_argument("--workers", type=int, default=None,
                    help=f"local: processes (default 1); ray: the most {unit}s in flight at once "
                         "(default: every CPU of the Ray instance)")


def check_executor_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--workers >= 1; --ray-address only with --executor ray; Ray importable when asked for."""
    if args.workers is not None and args.workers < 1:
        ap.error("--workers must be >= 1")
    args.executor = Executor(args.executor)
    if args.executor is not Executor.RAY:
        if args.ray_address is not None:
            ap.error("--ray-address needs --executor ray")
        return
    try:
        import_ray()
    except ExecutorUnavailable as err:
        ap.error(f"--executor ray: {err}")

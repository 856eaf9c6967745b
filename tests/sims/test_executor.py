"""Executors: the same episodes and shards whether they run in this process, a process pool or Ray
tasks, and a clear exit when Ray is asked for but not installed."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

pytest.importorskip("pybullet")
h5py = pytest.importorskip("h5py")

from sims.data import collection as collect_mod  # noqa: E402
from sims import experiments  # noqa: E402
from sims.experiments import run as run_mod  # noqa: E402
from sims.data.collection import CollectParams, collect  # noqa: E402
from vo_model.schema import MANIFEST_NAME  # noqa: E402
from sims.executor import Executor, ExecutorUnavailable, import_ray, run_unordered  # noqa: E402

try:
    import ray
except ImportError:
    ray = None
    print("\ntests/sims/test_executor.py: ray is not installed (pip install '.[distributed]'); "
          "the Ray comparisons are skipped", file=sys.stderr)
needs_ray = pytest.mark.skipif(ray is None, reason="ray is not installed: pip install '.[distributed]'")

EPISODE_ARGS = ["--episodes", "2", "--localization", "wheel_imu", "fused", "--max-steps", "20", "--no-plots"]
PARAMS = CollectParams(split="train", samples=30, shard_size=10, seed=5, width=48, height=24)


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance (2 CPUs) for the module; run_unordered joins it and leaves it up."""
    if ray is None:
        pytest.skip("ray is not installed: pip install '.[distributed]'")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield
    ray.shutdown()


def episodes_of(out) -> list[dict]:
    return json.loads((out / "results.json").read_text())["episodes_detail"]


def test_local_executor_yields_every_index_once():
    assert sorted(run_unordered(abs, [-3, 1, -2])) == [(0, 3), (1, 1), (2, 2)]
    assert sorted(run_unordered(abs, [-3, 1, -2], workers=2)) == [(0, 3), (1, 1), (2, 2)]
    with pytest.raises(ValueError, match="workers"):
        list(run_unordered(abs, [1], workers=0))
    with pytest.raises(ValueError, match="address"):
        list(run_unordered(abs, [1], address="auto"))


@needs_ray
def test_ray_executor_yields_every_index_once_and_raises_task_errors(ray_instance):
    assert sorted(run_unordered(abs, range(-5, 0), Executor.RAY, workers=2)) == [(i, 5 - i) for i in range(5)]
    with pytest.raises(Exception, match="could not convert"):
        list(run_unordered(float, ["1", "x"], Executor.RAY))


@needs_ray
def test_two_episodes_on_ray_equal_the_local_run(ray_instance, tmp_path):
    assert run_mod.main([*EPISODE_ARGS, "--out", str(tmp_path / "local")]) == 0
    assert run_mod.main([*EPISODE_ARGS, "--out", str(tmp_path / "ray"), "--executor", "ray"]) == 0
    local, on_ray = episodes_of(tmp_path / "local"), episodes_of(tmp_path / "ray")
    assert [(e["mode"], e["episode_id"]) for e in on_ray] == [(e["mode"], e["episode_id"]) for e in local]
    assert on_ray == local
    # the two modes saw different noise and estimates: the comparison is not between empty runs
    assert local[0]["ate"] != local[2]["ate"] and all(e["num_steps"] > 5 for e in local)


@needs_ray
def test_experiment_on_ray_equals_the_local_run(ray_instance, tmp_path):
    argv = ["--episodes", "2", "--max-steps", "25", "--rows", "oracle", "wheel_imu"]
    assert experiments.main([*argv, "--out", str(tmp_path / "local")]) == 0
    assert experiments.main([*argv, "--out", str(tmp_path / "ray"), "--executor", "ray"]) == 0
    local = (tmp_path / "local" / "table.md").read_text()
    assert (tmp_path / "ray" / "table.md").read_text() == local and "| wheel_imu | 2 |" in local

    def records(out):
        lines = (out / "episodes.jsonl").read_text().splitlines()[1:]
        return sorted((json.loads(x) for x in lines), key=lambda r: (r["row"], r["episode_id"]))

    assert records(tmp_path / "ray") == records(tmp_path / "local")


@needs_ray
def test_collection_on_ray_equals_the_local_one(ray_instance, tmp_path):
    local = collect(PARAMS, tmp_path / "local", workers=1, progress=False)
    on_ray = collect(PARAMS, tmp_path / "ray", progress=False, executor=Executor.RAY)
    assert on_ray["complete"] and on_ray["samples"] == PARAMS.samples
    assert [e["sha256"] for e in on_ray["shards"]] == [e["sha256"] for e in local["shards"]]
    with h5py.File(tmp_path / "ray" / "train-00002.h5") as f:
        assert f["action"].shape == (10,) and np.all(np.isin(f["action"][()], [1, 2, 3]))
    manifest = json.loads((tmp_path / "ray" / MANIFEST_NAME).read_text())
    assert manifest["complete"] and len(manifest["shards"]) == 3


@pytest.fixture
def without_ray(monkeypatch):
    """`import ray` fails, as on a machine without the distributed extra."""
    monkeypatch.setitem(sys.modules, "ray", None)


def test_import_ray_says_how_to_install(without_ray):
    with pytest.raises(ExecutorUnavailable, match=r"pip install '\.\[distributed\]'"):
        import_ray()


@pytest.mark.parametrize("main, argv", [
    (run_mod.main, ["--episodes", "1"]),
    (experiments.main, ["--episodes", "1", "--rows", "oracle"]),
    (collect_mod.main, ["--split", "train", "--samples", "2"]),
], ids=["run", "experiments", "collect"])
def test_ray_executor_without_ray_exits_2_with_the_install_command(main, argv, without_ray, tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        main([*argv, "--out", str(tmp_path / "out"), "--executor", "ray"])
    assert err.value.code == 2
    message = capsys.readouterr().err
    assert "--executor ray" in message and "pip install '.[distributed]'" in message
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, expected", [
    (["--backend", "ray"], "--executor local|ray"),
    (["--backend", "kalman"], "invalid fusion backend 'kalman'"),
    (["--ray-address", "auto"], "--ray-address needs --executor ray"),
    (["--workers", "0"], "--workers must be >= 1"),
])
def test_executor_argument_errors_name_the_flag(argv, expected, tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        run_mod.main(["--episodes", "1", "--out", str(tmp_path / "out"), *argv])
    assert err.value.code == 2 and expected in capsys.readouterr().err

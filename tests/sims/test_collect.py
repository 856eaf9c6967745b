"""VO data collection: schema and units of the shards, determinism across worker counts, resuming
after an interruption, the reader, and the command line."""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import shutil
import subprocess
import sys
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pybullet")
h5py = pytest.importorskip("h5py")

from sims.data import collection as collect_mod
from sims.data.collection import CollectParams, ShortestPathFollower, collect, main, shard_name
from sims.world.config import SimConfig
from vo_model.schema import MANIFEST_NAME, PairCollection, field_shapes, open_shards
from sims.world.env import PointNavEnv
from sims.nav.episodes import episode_list
from sims.world.scene import scene_geometry, scene_seeds
from sims.world.types import Action

# three shards, so that with two workers one of them writes two shards in turn
PARAMS = CollectParams(split="train", samples=15, shard_size=5, seed=3, width=64, height=32)
TURN = math.radians(30.0)


def noise_bound(mean: float, var: float) -> float:
    """Largest actuation-noise offset the truncated normal can draw (mean + 3 sigma, scaled)."""
    noise = SimConfig().actuation
    return noise.multiplier * (abs(mean) + noise.truncation_sigma * math.sqrt(var)) + 1e-6


def shard_bytes(root) -> dict[str, str]:
    manifest = json.loads((root / MANIFEST_NAME).read_text())
    return {e["file"]: e["sha256"] for e in manifest["shards"]}


def count_writes(monkeypatch) -> list[int]:
    """Record the index of every shard that `collect` writes from now on."""
    written: list[int] = []
    real_write = collect_mod.write_shard

    def write(out, params, job, progress=None):
        written.append(job.index)
        return real_write(out, params, job, progress)

    monkeypatch.setattr(collect_mod, "write_shard", write)
    return written


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("one_worker")
    collect(PARAMS, out, workers=1, progress=False)
    return out


def test_schema_shapes_dtypes_and_units(one_worker):
    with PairCollection(one_worker) as ds:
        assert len(ds) == PARAMS.samples
        assert ds.image_size == (64, 32)
        shapes = field_shapes(32, 64, SimConfig().imu_samples_per_step)
        with h5py.File(one_worker / shard_name("train", 0), "r") as f:
            for name, (shape, dtype) in shapes.items():
                assert f[name].shape == (PARAMS.shard_size, *shape), name
                assert f[name].dtype == dtype, name
            assert f["rgb_t"].chunks == (1, 32, 64, 3)
            assert f["depth_t"].compression is not None
            assert f.attrs["imu_dt"] == pytest.approx(0.01)
        sample = ds[0]
        assert sample["rgb_t"].shape == (32, 64, 3) and sample["rgb_t"].dtype == np.uint8
        assert sample["depth_t"].dtype == np.float32  # the reader converts millimetres to metres
        with h5py.File(one_worker / shard_name("train", 0), "r") as f:
            raw = f["depth_t"][...]
        assert raw.max() <= 10_000 and raw.max() > 500  # mm: within the 10 m range, not metres
        depth = ds.batch(range(len(ds)), fields=["depth_t1"])["depth_t1"]
        valid = depth[depth > 0]
        assert valid.min() >= 0.1 - 0.01 and valid.max() <= 10.0

        action = ds.array("action")
        inc = ds.array("increment").astype(np.float64)
        collided = ds.array("collided")
        assert set(np.unique(action)) <= {int(Action.FORWARD), int(Action.LEFT), int(Action.RIGHT)}
        fwd = (action == Action.FORWARD) & ~collided
        fwd_noise, turn_noise = SimConfig().actuation.forward, SimConfig().actuation.turn
        assert fwd.any()
        assert np.all(np.abs(inc[fwd, 0] - 0.25)
                      <= noise_bound(fwd_noise.translation_mean[0], fwd_noise.translation_var[0]))
        turns = action != Action.FORWARD
        assert turns.any()
        signs = np.where(action[turns] == Action.LEFT, 1.0, -1.0)
        assert np.all(np.abs(inc[turns, 2] - signs * TURN) <= noise_bound(turn_noise.yaw_mean, turn_noise.yaw_var))
        assert np.all(np.abs(ds.array("wheel")[fwd, 0] - 0.25) < 0.15)
        gyro = ds.array("imu_gyro_z")
        # the gyro integrates to the heading change, up to noise and bias
        assert np.all(np.abs(gyro.sum(axis=1) * 0.01 - inc[:, 2]) < 0.05)
        steps, episodes = ds.array("step"), ds.array("episode_id")
        for e in np.unique(episodes):
            s = steps[episodes == e]
            assert np.array_equal(s, np.arange(s[0], s[0] + len(s)))
        assert set(np.unique(ds.array("scene_seed"))) <= set(scene_seeds("train"))


def test_consecutive_samples_share_frames(one_worker):
    with PairCollection(one_worker) as ds:
        a, b = ds[0], ds[1]
        assert a["episode_id"] == b["episode_id"]
        assert np.array_equal(a["rgb_t1"], b["rgb_t"])
        assert np.allclose(a["depth_t1"], b["depth_t"])


def test_noise_free_increments_are_exact(tmp_path):
    params = replace(PARAMS, samples=8, shard_size=8, noise_free=True, seed=5)
    collect(params, tmp_path, progress=False)
    with PairCollection(tmp_path) as ds:
        action, inc, collided = ds.array("action"), ds.array("increment"), ds.array("collided")
    fwd = (action == Action.FORWARD) & ~collided
    assert fwd.any()
    assert np.allclose(inc[fwd], [0.25, 0.0, 0.0], atol=1e-5)
    for a, sign in ((Action.LEFT, 1.0), (Action.RIGHT, -1.0)):
        assert np.allclose(inc[action == a], [0.0, 0.0, sign * TURN], atol=1e-5)


def test_same_seed_same_shards_for_any_worker_count(one_worker, tmp_path):
    manifest = collect(PARAMS, tmp_path, workers=2, progress=False)
    assert manifest["complete"] and manifest["samples"] == PARAMS.samples
    assert shard_bytes(tmp_path) == shard_bytes(one_worker)
    other = collect(replace(PARAMS, seed=4, samples=5), tmp_path / "other", progress=False)
    assert other["shards"][0]["sha256"] != shard_bytes(one_worker)[shard_name("train", 0)]


def test_resume_after_interruption_writes_only_missing_shards(one_worker, tmp_path, monkeypatch):
    real_generate = collect_mod.generate_samples

    def interrupted(params, index, count):
        for n, sample in enumerate(real_generate(params, index, count)):
            if index == 1 and n == 3:
                raise KeyboardInterrupt
            yield sample

    monkeypatch.setattr(collect_mod, "generate_samples", interrupted)
    with pytest.raises(KeyboardInterrupt):
        collect(PARAMS, tmp_path, progress=False)
    first, second, third = (tmp_path / shard_name("train", k) for k in range(3))
    # the interrupted shard's temporary file is removed on the way out; one that a killed process
    # left behind (no chance to clean up) is removed by the next run
    assert first.is_file() and not second.exists() and not third.exists()
    assert not list(tmp_path.glob("*" + collect_mod.TEMP_SUFFIX))
    stale = tmp_path / f".{second.name}.killed{collect_mod.TEMP_SUFFIX}"
    stale.write_bytes(b"partial")
    manifest = json.loads((tmp_path / MANIFEST_NAME).read_text())
    assert not manifest["complete"] and [e["file"] for e in manifest["shards"]] == [first.name]
    with pytest.raises(ValueError, match="not complete"):
        PairCollection(tmp_path)
    with PairCollection(tmp_path, allow_incomplete=True) as partial:
        assert len(partial) == PARAMS.shard_size

    monkeypatch.setattr(collect_mod, "generate_samples", real_generate)
    written = count_writes(monkeypatch)
    mtime = first.stat().st_mtime_ns
    manifest = collect(PARAMS, tmp_path, progress=False)
    assert written == [1, 2]
    assert first.stat().st_mtime_ns == mtime
    assert not stale.exists()
    assert manifest["complete"] and [e["file"] for e in manifest["shards"]] == [first.name, second.name, third.name]
    assert shard_bytes(tmp_path) == shard_bytes(one_worker)
    shards = open_shards(tmp_path, verify=True)
    assert [len(s) for s in shards] == [PARAMS.shard_size] * 3
    for s in shards:
        s.close()


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="the patch reaches workers by fork")
def test_a_dying_worker_fails_the_run_instead_of_hanging(tmp_path, monkeypatch):
    def die(params, index, count):
        os._exit(3)
        yield {}

    monkeypatch.setattr(collect_mod, "generate_samples", die)
    with pytest.raises(BrokenProcessPool):
        collect(PARAMS, tmp_path, workers=2, progress=False)
    assert not list(tmp_path.glob("*.h5"))


def test_a_larger_sample_count_extends_the_collection(one_worker, tmp_path, monkeypatch):
    out = tmp_path / "extended"
    shutil.copytree(one_worker, out)
    written = count_writes(monkeypatch)
    manifest = collect(replace(PARAMS, samples=PARAMS.samples + 2), out, progress=False)
    assert written == [3] and manifest["complete"] and manifest["samples"] == PARAMS.samples + 2
    before = shard_bytes(one_worker)
    assert {k: v for k, v in shard_bytes(out).items() if k in before} == before


def test_other_parameters_in_the_same_directory_are_refused(one_worker):
    with pytest.raises(SystemExit) as err:
        main(["--split", "train", "--samples", "15", "--shard-size", "5", "--seed", "9", "--size", "64x32",
              "--out", str(one_worker), "--quiet"])
    assert err.value.code == 2


def test_reader_batch_keeps_the_requested_order(one_worker):
    with PairCollection(one_worker) as ds:
        idx = [9, 2, 12, 7, 2]
        batch = ds.batch(idx, fields=["step", "episode_id", "rgb_t"])
        for k, i in enumerate(idx):
            assert batch["step"][k] == ds[i]["step"]
            assert np.array_equal(batch["rgb_t"][k], ds[i]["rgb_t"])
        with pytest.raises(IndexError):
            ds[len(ds)]


@pytest.mark.parametrize("argv", [
    ["--split", "nope", "--samples", "4"],
    ["--split", "train", "--samples", "0"],
    ["--split", "train", "--samples", "4", "--workers", "0"],
    ["--split", "train", "--samples", "4", "--size", "64by32"],
    ["--split", "train", "--samples", "4", "--shard-size", "-1"],
    ["--split", "train", "--samples", "4", "--seed", "x"],
    ["--split", "train"],
])
def test_bad_arguments_exit_2(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        main([*argv, "--out", str(tmp_path / "out")])
    assert err.value.code == 2
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_command_line_help_and_error_codes(tmp_path, capsys):
    done = subprocess.run([sys.executable, "-m", "sims.collect", "--help"], capture_output=True, text=True)
    assert done.returncode == 0 and "--shard-size" in done.stdout and "resumes" in done.stdout
    # The error case in this process (the entry point itself is the --help run above).
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit) as err:
        main(["--split", "val", "--samples", "2", "--out", str(tmp_path / "file")])
    assert err.value.code == 2 and "not a directory" in capsys.readouterr().err


def test_follower_reaches_the_goal():
    cfg = replace(SimConfig(), render=False)
    with PointNavEnv(cfg) as env:
        for episode in episode_list("val", 3, seed=1):
            _, _, inflated = scene_geometry(episode.scene_seed, cfg)
            env.reset(episode)
            follower = ShortestPathFollower(inflated, episode.goal)
            for _ in range(500):
                pose = env.true_pose
                if follower.distance((pose[0], pose[1])) < 0.3:
                    break
                action = follower.act(pose)
                follower.observe(action, env.step(action).collided, float(pose[2]))
            pose = env.true_pose
            assert follower.distance((pose[0], pose[1])) < 0.3, episode


def test_render_size_stores_frames_shrunk_as_the_vo_front_end_shrinks_them():
    from sims.data.collection import generate_samples, shrink_frames
    from sims.localization.vo import VoFrontEnd
    from sims.world.types import Observation

    small = CollectParams(split="val", samples=3, shard_size=3, seed=2, width=80, height=40, render_size=(341, 192))
    big = CollectParams(split="val", samples=3, shard_size=3, seed=2, width=341, height=192)
    shrunk = list(generate_samples(small, 0, 3))
    rendered = list(generate_samples(big, 0, 3))
    # The camera size does not enter the shard's random draws: the same actions and motion.
    np.testing.assert_array_equal([s["increment"] for s in shrunk], [s["increment"] for s in rendered])
    front = VoFrontEnd()  # the shipped VOT takes 80x40
    for s, r in zip(shrunk, rendered):
        assert s["rgb_t1"].shape == (40, 80, 3) and s["rgb_t1"].dtype == np.uint8
        assert s["depth_t1"].shape == (40, 80) and s["depth_t1"].dtype == np.uint16
        depth_m = r["depth_t1"].astype(np.float32) / 1000.0
        rgb, depth = shrink_frames(Observation(0.0, r["rgb_t1"], depth_m), 80, 40)
        np.testing.assert_array_equal(s["rgb_t1"], rgb)
        np.testing.assert_allclose(s["depth_t1"] / 1000.0, depth, atol=6e-4)
        # What the loop's front end feeds the VOT from the big frame, to within the rounding of
        # RGB to uint8 and of depth to millimetres.
        loop_rgb = front._model_input("rgb", r["rgb_t1"]).numpy()
        loop_depth = front._model_input("depth", depth_m).numpy()
        assert np.abs(loop_rgb - s["rgb_t1"] / 255.0).max() <= 0.5 / 255 + 1e-6
        np.testing.assert_allclose(loop_depth, s["depth_t1"] / 1000.0, atol=6e-4)
    # Shrinking averages the render's pixel noise: the stored frames are not a plain 80x40 render.
    plain = next(generate_samples(replace(big, width=80, height=40), 0, 1))
    assert np.abs(plain["rgb_t1"].astype(float) - shrunk[0]["rgb_t1"]).mean() > 5.0  # ~21 grey levels


def test_render_size_keeps_old_fingerprints_and_checks_its_shape():
    assert "render_size" not in PARAMS.shard_key()
    with_render = replace(PARAMS, render_size=(128, 64))
    assert with_render.fingerprint() != PARAMS.fingerprint()
    assert with_render.shard_key()["render_size"] == [128, 64]
    with pytest.raises(ValueError, match="render_size"):
        replace(PARAMS, render_size=(32, 16))
    with pytest.raises(ValueError, match="render_size"):
        replace(PARAMS, render_size=(128, 40))  # wider than 2:1, rows cannot be cropped to it

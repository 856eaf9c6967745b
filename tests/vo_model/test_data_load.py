"""VODataset.load: the frames of every shard, in order, in arrays allocated once."""

import tracemalloc

import h5py
import numpy as np
import pytest

from vo_model import VODataset, write_synthetic_collection
from vo_model.data import find_shards


def test_load_concatenates_the_shards_in_order_up_to_the_limit(tmp_path):
    root = write_synthetic_collection(tmp_path / "c", samples=30, width=16, height=8, shards=3, seed=3)
    data = VODataset.load(root, 16, 8, chunk=4, limit=25)
    expect = {}
    for path in find_shards(root):
        with h5py.File(path, "r") as f:
            for key in ("rgb_t", "depth_t1", "action"):
                expect.setdefault(key, []).append(f[key][:])
    expect = {k: np.concatenate(v)[:25] for k, v in expect.items()}
    assert len(data) == 25 and data.frame_size == (16, 8)
    np.testing.assert_array_equal(data.arrays["rgb_t"], expect["rgb_t"])  # same size: unchanged
    np.testing.assert_array_equal(data.arrays["depth_t1"], expect["depth_t1"])
    np.testing.assert_array_equal(data.arrays["action"], expect["action"])
    assert data.arrays["rgb_t"].dtype == np.uint8 and data.arrays["depth_t1"].dtype == np.uint16
    assert len(VODataset.load(root, 16, 8, limit=10).arrays["scene"]) == 10  # the first shard alone


def test_load_peaks_near_the_collection_size(tmp_path):
    root = write_synthetic_collection(tmp_path / "c", samples=400, width=80, height=40, shards=8, seed=1)
    frame_bytes = 400 * (2 * 80 * 40 * 3 + 2 * 80 * 40 * 2)
    tracemalloc.start()
    try:
        data = VODataset.load(root, 80, 40, chunk=50)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    held = sum(a.nbytes for a in data.arrays.values())
    assert held == pytest.approx(frame_bytes, rel=0.05)
    # One shard's chunk in flight on top of the arrays: far from the two copies a concatenation
    # of per-shard parts would hold at its end.
    assert peak < 1.4 * held


def test_load_names_a_shard_without_frames(tmp_path):
    root = write_synthetic_collection(tmp_path / "c", samples=6, width=16, height=8, shards=2)
    with h5py.File(find_shards(root)[1], "a") as f:
        del f["rgb_t1"]
    with pytest.raises(ValueError, match="train-00001.h5 lacks dataset"):
        VODataset.load(root, 16, 8)

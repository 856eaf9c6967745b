import numpy as np
import pytest
import torch

from vo_model import VODataset, write_synthetic_collection
from vo_model.stream import ShardDataset


@pytest.mark.parametrize("size", [(64, 32), (32, 16)])
def test_shard_dataset_batches_equal_the_in_memory_reader(tmp_path, size):
    root = write_synthetic_collection(tmp_path / "d", 30, width=64, height=32, shards=3, seed=3)
    mem = VODataset.load(root, *size)
    lazy = ShardDataset(root, *size)
    assert len(lazy) == 30 and lazy.frame_size == size
    idx = np.array([29, 0, 10, 9, 10, 21])  # across shards, unsorted, with a repeat
    a, b = mem.batch(idx), lazy.batch(idx)
    assert sorted(a) == sorted(b)
    assert all(torch.equal(a[k], b[k]) and a[k].dtype == b[k].dtype for k in a)
    ma, sa = mem.target_stats()
    mb, sb = lazy.target_stats()
    assert np.array_equal(ma, mb) and np.array_equal(sa, sb)
    assert np.array_equal(mem.arrays["scene"], lazy.arrays["scene"])


def test_shard_dataset_limit_and_range(tmp_path):
    root = write_synthetic_collection(tmp_path / "d", 30, width=32, height=16, shards=3)
    lazy = ShardDataset(root, 32, 16, limit=15)
    assert len(lazy) == 15 and lazy.batch([14])["delta"].shape == (1, 3)
    with pytest.raises(IndexError):
        lazy.batch([15])
    lazy.close()

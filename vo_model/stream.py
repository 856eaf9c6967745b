"""A VO pair collection read from its HDF5 shards batch by batch, for collections larger than memory.

``ShardDataset`` offers what training and evaluation use of ``vo_model.data.VODataset`` (``len``,
``arrays`` with the small per-sample arrays, ``target_stats``, ``batch``) but keeps only the labels
and vector readings in memory; the frames of a batch are read from the shards when the batch is
asked for (the collections are chunked one sample per chunk, so a sample costs one chunk read per
image) and resized to the model's frame size the way ``VODataset.load`` resizes them. Units and
keys of a batch are those of ``VODataset.batch``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence

import numpy as np
import torch

from .data import _get, _open_shard, find_shards, read_labels, target_stats
from .imageops import resize_depth, resize_rgb

__all__ = ["ShardDataset"]

_FRAMES = ("rgb_t", "rgb_t1", "depth_t", "depth_t1")


class ShardDataset:
    """Collection directories (or shard files) `roots`, served at `width` x `height` pixels per
    frame. `limit`: use at most this many samples (the first ones, in shard order)."""

    def __init__(self, roots: str | os.PathLike | Iterable[str | os.PathLike], width: int,
                 height: int, limit: int | None = None) -> None:
        import h5py

        if isinstance(roots, (str, os.PathLike)):
            roots = [roots]
        roots = list(roots)
        self.source = ", ".join(os.fspath(r) for r in roots)
        self.width, self.height = int(width), int(height)
        self._files: list = []
        self._datasets: list[dict] = []  # h5py handles per shard: a lookup by name costs ~50 us
        starts: list[int] = []
        small: dict[str, list[np.ndarray]] = {k: [] for k in ("action", "delta", "collided", "imu",
                                                              "wheel", "scene")}
        total = 0
        for path in (p for r in roots for p in find_shards(r)):
            if limit is not None and total >= limit:
                break
            f = _open_shard(h5py, path)
            try:
                n = int(f["action"].shape[0])
                if limit is not None:
                    n = min(n, limit - total)
                k = int(_get(f, "imu_gyro_z").shape[1])
                dt = float(f.attrs.get("imu_dt", 1.0 / max(k, 1)))
                for key, value in read_labels(f, n, dt).items():
                    small[key].append(value)
                for key in _FRAMES:
                    if key not in f:
                        raise KeyError(key)
            except KeyError as e:
                f.close()
                raise ValueError(f"data: shard {path} lacks dataset {e}") from None
            self._files.append(f)
            self._datasets.append({key: f[key] for key in _FRAMES})
            starts.append(total)
            total += n
        if not self._files:
            raise ValueError(f"data: no samples in {self.source}")
        self._starts = np.asarray(starts + [total], np.int64)
        self.arrays = {k: np.concatenate(v, 0) for k, v in small.items()}

    def __len__(self) -> int:
        return len(self.arrays["action"])

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) of the frames a batch holds."""
        return self.width, self.height

    def target_stats(self) -> tuple[np.ndarray, np.ndarray]:
        return target_stats(self.arrays["delta"], self.arrays["action"])

    def close(self) -> None:
        for f in self._files:
            f.close()
        self._files, self._datasets = [], []

    def _read(self, index: np.ndarray) -> dict[str, np.ndarray]:
        """Frames of samples `index` (in that order) at the stored size."""
        shard = np.searchsorted(self._starts, index, side="right") - 1
        first = self._datasets[0]
        out = {key: np.empty((len(index), *first[key].shape[1:]), first[key].dtype)
               for key in _FRAMES}
        for j, (s, i) in enumerate(zip(shard, index)):
            ds = self._datasets[s]
            local = int(i - self._starts[s])
            # One sample at a time: h5py's point selections are far slower than single reads.
            for key in _FRAMES:
                ds[key].read_direct(out[key], np.s_[local:local + 1], np.s_[j:j + 1])
        return out

    def batch(self, index: Sequence[int] | np.ndarray, device: str | torch.device = "cpu"
              ) -> dict[str, torch.Tensor]:
        """Samples `index` as model inputs: RGB uint8 (B, h, w, 3), depth float32 metres,
        action int64, delta float32 (B, 3), imu (B, 5), wheel (B, 2)."""
        idx = np.asarray(index, np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= len(self)):
            raise IndexError(f"ShardDataset: index out of range 0..{len(self) - 1}")
        raw = self._read(idx)
        out: dict[str, torch.Tensor] = {}
        for key in ("rgb_t", "rgb_t1"):
            x = torch.from_numpy(raw[key])
            if tuple(x.shape[1:3]) != (self.height, self.width):
                x = resize_rgb(x.permute(0, 3, 1, 2).float(), self.height, self.width)
                x = x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1)
            out[key] = x
        for key in ("depth_t", "depth_t1"):
            x = torch.from_numpy(raw[key].astype(np.int32)).float()
            x = resize_depth(x[:, None], self.height, self.width)[:, 0]
            out[key] = x / 1000.0
        a = self.arrays
        for key in ("action", "delta", "imu", "wheel"):
            out[key] = torch.from_numpy(a[key][idx])
        return {k: v.to(device, non_blocking=True) for k, v in out.items()}

"""The in-memory training set of the VO pair collections written by ``python -m sims.collect``
(format: ``vo_model.schema``, shared with the writer; no import of sims).

A collection is a directory with ``manifest.json`` and HDF5 shards (``<split>-<k:05d>.h5``; other
``*.h5`` names are read too when there is no manifest). Per shard, N samples:
rgb_t, rgb_t1 (N, H, W, 3) uint8; depth_t, depth_t1 (N, H, W) uint16 millimetres (0 = no reading);
action (N,) int (1 FORWARD, 2 LEFT, 3 RIGHT); increment (N, 3) float32 (dx m, dy m, dyaw rad: body
at t1 in the body frame at t0); collided (N,) bool; imu_gyro_z (N, K) rad/s; imu_accel_xy (N, K, 2)
m/s^2 (body frame); wheel (N, 2) (distance m, dyaw rad); scene_seed (N,) int; file attribute
imu_dt (s per IMU sample). The names delta, imu_gyro, imu_accel and scene are accepted as aliases.

The whole collection is loaded into memory at the model's frame size (RGB area-averaged, depth
nearest-neighbour), so training reads batches by fancy indexing without HDF5 in the loop.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import torch

from .config import IMU_DIM, NUM_ACTIONS
from .imageops import resize_depth, resize_rgb
from .schema import DEPTH_SCALE, MANIFEST_NAME, SCHEMA_VERSION, read_manifest

__all__ = ["VODataset", "imu_features", "find_shards", "read_labels", "target_stats",
           "pooled_target_stats", "write_synthetic_collection"]

_ALIASES = {
    "increment": ("increment", "delta"),
    "imu_gyro_z": ("imu_gyro_z", "imu_gyro"),
    "imu_accel_xy": ("imu_accel_xy", "imu_accel"),
    "scene_seed": ("scene_seed", "scene"),
}
# Fallback prior std (m, m, rad) for an action without training samples.
_DEFAULT_STD = (0.05, 0.05, 0.05)


def find_shards(root: str | os.PathLike) -> list[Path]:
    """Shard files of a collection: those listed in its manifest, else every ``*.h5``."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise ValueError(f"data: {root} is not a directory or shard file")
    man = root / MANIFEST_NAME
    if man.is_file():
        entries = read_manifest(root).get("shards", [])
        paths = [root / e["file"] for e in sorted(entries, key=lambda e: e.get("index", 0))]
        missing = [p.name for p in paths if not p.is_file()]
        if missing:
            raise ValueError(f"data: shards {missing[:3]} listed in {man} are missing")
    else:
        paths = sorted(root.glob("*.h5"))
    if not paths:
        raise ValueError(f"data: no shards in {root}")
    return paths


def imu_features(gyro: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
    """IMU token input (N, 5): integrated gyro over the step (rad), accelerometer mean x, y and
    std x, y (m/s^2), from gyro (N, K) rad/s and accel (N, K, 2) m/s^2 sampled every `dt` s."""
    g = np.asarray(gyro, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    out = np.concatenate([g.sum(1, keepdims=True) * dt, a.mean(1), a.std(1)], 1)
    assert out.shape[1] == IMU_DIM
    return out.astype(np.float32)


def _open_shard(h5py, path: Path):
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise ValueError(f"data: cannot open shard {path}: {e}") from None


def _get(f, name: str):
    for alias in _ALIASES.get(name, (name,)):
        if alias in f:
            return f[alias]
    raise KeyError(name)


def read_labels(f, n: int, dt: float) -> dict[str, np.ndarray]:
    """The per-sample arrays of the first `n` samples of an open shard `f` (everything but the
    frames): action, delta, collided, imu features (`imu_features`, IMU interval `dt` s), wheel,
    scene. KeyError names a missing dataset."""
    return {"action": f["action"][:n].astype(np.int64),
            "delta": _get(f, "increment")[:n].astype(np.float32),
            "collided": f["collided"][:n].astype(bool),
            "imu": imu_features(_get(f, "imu_gyro_z")[:n], _get(f, "imu_accel_xy")[:n], dt),
            "wheel": f["wheel"][:n].astype(np.float32),
            "scene": _get(f, "scene_seed")[:n].astype(np.int64)}


def target_stats(delta: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-action mean and std (4, 3) of increments (m, m, rad); std floored at 1e-3."""
    mean = np.zeros((NUM_ACTIONS, 3), np.float32)
    std = np.tile(np.asarray(_DEFAULT_STD, np.float32), (NUM_ACTIONS, 1))
    for a in range(NUM_ACTIONS):
        sel = delta[action == a]
        if len(sel) >= 2:
            mean[a] = sel.mean(0)
            std[a] = np.maximum(sel.std(0), 1e-3)
    return mean, std


def pooled_target_stats(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std (3,) of all increments, repeated for every action (4, 3): the target statistics
    of a model that does not see the action."""
    if len(delta) < 2:
        return np.zeros((NUM_ACTIONS, 3), np.float32), np.tile(
            np.asarray(_DEFAULT_STD, np.float32), (NUM_ACTIONS, 1))
    mean = delta.mean(0).astype(np.float32)
    std = np.maximum(delta.std(0), 1e-3).astype(np.float32)
    return np.tile(mean, (NUM_ACTIONS, 1)), np.tile(std, (NUM_ACTIONS, 1))


class VODataset:
    """A collection in memory at frame size (width, height). Arrays (N first): rgb_t, rgb_t1
    uint8 (N, h, w, 3); depth_t, depth_t1 uint16 mm (N, h, w); action int64; delta float32 (N, 3);
    collided bool; imu float32 (N, 5); wheel float32 (N, 2); scene int64."""

    KEYS = ("rgb_t", "rgb_t1", "depth_t", "depth_t1", "action", "delta", "collided", "imu", "wheel",
            "scene")

    def __init__(self, arrays: dict[str, np.ndarray], source: str = "") -> None:
        n = len(arrays["action"])
        bad = [k for k in self.KEYS if k not in arrays or len(arrays[k]) != n]
        if bad:
            raise ValueError(f"VODataset {source}: missing or mis-sized arrays {bad}")
        self.arrays = arrays
        self.source = source

    @classmethod
    def load(cls, roots: str | os.PathLike | Iterable[str | os.PathLike], width: int, height: int,
             chunk: int = 512, progress: bool = False, limit: int | None = None) -> VODataset:
        """Read one or more collection directories (or shard files) at `width` x `height`.

        The frames go straight into arrays allocated once for the whole collection (a first pass
        reads each shard's length), so the peak memory is the collection's size, not twice it."""
        import h5py

        if isinstance(roots, (str, os.PathLike)):
            roots = [roots]
        paths = [p for r in roots for p in find_shards(r)]
        counts: list[tuple[Path, int]] = []
        total = 0
        for path in paths:
            if limit is not None and total >= limit:
                break
            with _open_shard(h5py, path) as f:
                try:
                    n = int(f["action"].shape[0])
                except KeyError as e:
                    raise ValueError(f"data: shard {path} lacks dataset {e}") from None
            n = n if limit is None else min(n, limit - total)
            counts.append((path, n))
            total += n
        frames = {key: np.empty((total, height, width, 3), np.uint8) for key in ("rgb_t", "rgb_t1")}
        frames.update({key: np.empty((total, height, width), np.uint16) for key in ("depth_t", "depth_t1")})
        labels: dict[str, list[np.ndarray]] = {}
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(counts), desc="loading shards", unit="shard")
        at = 0
        for path, n in counts:
            with _open_shard(h5py, path) as f:
                try:
                    k = int(_get(f, "imu_gyro_z").shape[1])
                    dt = float(f.attrs.get("imu_dt", 1.0 / max(k, 1)))
                    for s in range(0, n, chunk):
                        e = min(n, s + chunk)
                        for key in ("rgb_t", "rgb_t1"):
                            x = torch.from_numpy(f[key][s:e]).permute(0, 3, 1, 2).float()
                            x = resize_rgb(x, height, width)
                            frames[key][at + s:at + e] = (x.round().clamp(0, 255).to(torch.uint8)
                                                          .permute(0, 2, 3, 1).numpy())
                        for key in ("depth_t", "depth_t1"):
                            x = torch.from_numpy(f[key][s:e].astype(np.int32))[:, None]
                            frames[key][at + s:at + e] = (resize_depth(x.float(), height, width)[:, 0]
                                                          .numpy().astype(np.uint16))
                    for key, value in read_labels(f, n, dt).items():
                        labels.setdefault(key, []).append(value)
                except KeyError as e:
                    raise ValueError(f"data: shard {path} lacks dataset {e}") from None
            at += n
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        arrays = {**frames, **{k: np.concatenate(v, 0) for k, v in labels.items()}}
        return cls(arrays, source=", ".join(os.fspath(r) for r in roots))

    def __len__(self) -> int:
        return len(self.arrays["action"])

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) of the frames in memory."""
        h, w = self.arrays["rgb_t"].shape[1:3]
        return w, h

    def subset(self, index: np.ndarray) -> VODataset:
        return VODataset({k: v[index] for k, v in self.arrays.items()}, self.source)

    def split_by_scene(self, val_fraction: float = 0.1) -> tuple[VODataset, VODataset]:
        """(train, val) with the last `val_fraction` of the sorted scene ids held out."""
        scenes = np.unique(self.arrays["scene"])
        if len(scenes) < 2:
            raise ValueError(f"{self.source}: one scene only; give a separate validation set")
        n_val = max(1, int(round(len(scenes) * val_fraction)))
        val_mask = np.isin(self.arrays["scene"], scenes[-n_val:])
        return self.subset(np.flatnonzero(~val_mask)), self.subset(np.flatnonzero(val_mask))

    def target_stats(self) -> tuple[np.ndarray, np.ndarray]:
        return target_stats(self.arrays["delta"], self.arrays["action"])

    def batch(self, index: Sequence[int] | np.ndarray, device: str | torch.device = "cpu"
              ) -> dict[str, torch.Tensor]:
        """Samples `index` as model inputs: RGB uint8 (B, h, w, 3), depth float32 metres,
        action int64, delta float32 (B, 3), imu (B, 5), wheel (B, 2)."""
        idx = np.asarray(index)
        a = self.arrays
        out = {
            "rgb_t": torch.from_numpy(a["rgb_t"][idx]),
            "rgb_t1": torch.from_numpy(a["rgb_t1"][idx]),
            "depth_t": torch.from_numpy(a["depth_t"][idx].astype(np.float32) / DEPTH_SCALE),
            "depth_t1": torch.from_numpy(a["depth_t1"][idx].astype(np.float32) / DEPTH_SCALE),
            "action": torch.from_numpy(a["action"][idx]),
            "delta": torch.from_numpy(a["delta"][idx]),
            "imu": torch.from_numpy(a["imu"][idx]),
            "wheel": torch.from_numpy(a["wheel"][idx]),
        }
        return {k: v.to(device, non_blocking=True) for k, v in out.items()}


def write_synthetic_collection(root: str | os.PathLike, samples: int, width: int = 80,
                               height: int = 40, shards: int = 1, scenes: int = 4, seed: int = 0,
                               imu_samples: int = 10) -> Path:
    """Write a small collection in the sims.collect schema with random frames and plausible labels
    (for tests and smoke runs; nothing in it is learnable beyond the action prior)."""
    import h5py

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    per = [samples // shards + (1 if i < samples % shards else 0) for i in range(shards)]
    entries = []
    nominal = {1: (0.25, 0.0, 0.0), 2: (0.0, 0.0, np.pi / 6), 3: (0.0, 0.0, -np.pi / 6)}
    for k, n in enumerate(per):
        name = f"train-{k:05d}.h5"
        action = rng.integers(1, 4, n).astype(np.uint8)
        inc = np.array([nominal[int(x)] for x in action], np.float32)
        inc += rng.normal(0, 0.02, (n, 3)).astype(np.float32)
        with h5py.File(root / name, "w") as f:
            f.attrs["imu_dt"] = 1.0 / imu_samples
            f.attrs["width"], f.attrs["height"] = width, height
            f["rgb_t"] = rng.integers(0, 256, (n, height, width, 3), dtype=np.uint8)
            f["rgb_t1"] = rng.integers(0, 256, (n, height, width, 3), dtype=np.uint8)
            f["depth_t"] = rng.integers(100, 5000, (n, height, width)).astype(np.uint16)
            f["depth_t1"] = rng.integers(100, 5000, (n, height, width)).astype(np.uint16)
            f["action"] = action
            f["increment"] = inc
            f["collided"] = rng.random(n) < 0.05
            f["imu_gyro_z"] = (inc[:, 2:3] + rng.normal(0, 0.01, (n, imu_samples))).astype(np.float32)
            f["imu_accel_xy"] = rng.normal(0, 0.1, (n, imu_samples, 2)).astype(np.float32)
            f["wheel"] = (inc[:, [0, 2]] * 1.02).astype(np.float32)
            f["scene_seed"] = rng.integers(0, scenes, n).astype(np.int32) + 1000
        entries.append({"file": name, "index": k, "samples": n})
    (root / MANIFEST_NAME).write_text(json.dumps(
        {"schema_version": SCHEMA_VERSION, "split": "train", "complete": True, "samples": samples,
         "planned_shards": shards, "shards": entries}, indent=1))
    return root

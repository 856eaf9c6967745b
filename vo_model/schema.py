"""The VO pair-collection format: written by `python -m sims.collect`, read by `vo_model.data`
(training, in memory) and by `PairCollection` here (numpy, lazily from the shards).

No torch and no sims in this module: both the simulator's writer and the model's reader import it.

A collection is a directory with `manifest.json` and HDF5 shards `<split>-<k:05d>.h5`. Each shard
holds N samples; sample i is one executed action (never STOP) of a shortest-path episode. Frames
follow REP-103 (x forward, y left, z up, yaw counter-clockwise); "body frame at t0" is the robot
body frame before the action, "map frame" the scene's world frame.

Datasets of a shard (H, W: image height and width; K: IMU samples per step):

| name           | dtype   | shape        | units / meaning                                                  |
|----------------|---------|--------------|------------------------------------------------------------------|
| rgb_t          | uint8   | (N, H, W, 3) | RGB before the action (noisy unless collected with noise off)    |
| depth_t        | uint16  | (N, H, W)    | z-depth along the optical axis before the action, mm; 0 = none   |
| rgb_t1         | uint8   | (N, H, W, 3) | RGB after the action                                             |
| depth_t1       | uint16  | (N, H, W)    | depth after the action, mm; 0 = none                             |
| action         | uint8   | (N,)         | the discrete action: 1 FORWARD, 2 LEFT, 3 RIGHT                        |
| increment      | float32 | (N, 3)       | true (dx m, dy m, dyaw rad): body at t1 in the body frame at t0  |
| collided       | bool    | (N,)         | the motion was blocked by an obstacle                            |
| imu_gyro_z     | float32 | (N, K)       | rate gyro about body z, rad/s (noise and bias included)          |
| imu_accel_xy   | float32 | (N, K, 2)    | accelerometer, body frame at each sample, m/s^2                  |
| wheel          | float32 | (N, 2)       | wheel odometry (arc length m, heading change rad) over the step  |
| pose_t0        | float64 | (N, 3)       | true body pose (x m, y m, yaw rad) at t0 in the map frame        |
| scene_seed     | int32   | (N,)         | scene id (the seed of the procedural scene)                                       |
| episode_id     | int64   | (N,)         | shard_index * EPISODE_STRIDE + episode number within the shard   |
| step           | int32   | (N,)         | index of the action within its episode (0 = first after reset)   |

IMU sample k of a step covers [t0 + k dt, t0 + (k + 1) dt], dt = attribute `imu_dt` (s); a step
lasts K * dt seconds. Image datasets are chunked one sample per chunk and compressed (gzip level 4
by default; lzf or none on request), so a random sample costs one chunk read per image. Depth is
the camera's (noisy) depth quantised to whole millimetres. File attributes: schema_version, split, shard_index,
seed, fingerprint (hash of the collection parameters), width, height, imu_samples, imu_dt,
depth_scale (stored units per metre, 1000), config (the SimConfig as JSON), params (JSON).

The manifest (`manifest.json`) holds schema_version, split, seed, params (sims.data.CollectParams
as a dict: sizes, seed, noise switch, compression, ...), fingerprint, config (the SimConfig),
planned_shards, complete (all planned shards written), samples (total over the listed shards), and
per shard: file, index, samples, bytes, sha256. It is rewritten after every finished shard, so it
always lists exactly the complete shards.
"""

from __future__ import annotations

import bisect
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from .files import file_sha256

__all__ = ["SCHEMA_VERSION", "MANIFEST_NAME", "DEPTH_SCALE", "EPISODE_STRIDE", "IMAGE_FIELDS", "FieldSpec",
           "FIELDS", "field_shapes", "read_manifest", "Shard", "open_shards", "PairCollection"]

SCHEMA_VERSION = 1
MANIFEST_NAME = "manifest.json"
DEPTH_SCALE = 1000.0  # stored depth units per metre (uint16 millimetres: up to 65.5 m)
EPISODE_STRIDE = 1_000_000  # episode ids of shard k are k * EPISODE_STRIDE + local episode number
IMAGE_FIELDS = ("rgb_t", "depth_t", "rgb_t1", "depth_t1")


@dataclass(frozen=True)
class FieldSpec:
    """One per-sample dataset: its dtype and per-sample shape (symbols H, W, K resolved later)."""

    name: str
    dtype: str
    shape: tuple[str | int, ...]


FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec("rgb_t", "uint8", ("H", "W", 3)),
    FieldSpec("depth_t", "uint16", ("H", "W")),
    FieldSpec("rgb_t1", "uint8", ("H", "W", 3)),
    FieldSpec("depth_t1", "uint16", ("H", "W")),
    FieldSpec("action", "uint8", ()),
    FieldSpec("increment", "float32", (3,)),
    FieldSpec("collided", "bool", ()),
    FieldSpec("imu_gyro_z", "float32", ("K",)),
    FieldSpec("imu_accel_xy", "float32", ("K", 2)),
    FieldSpec("wheel", "float32", (2,)),
    FieldSpec("pose_t0", "float64", (3,)),
    FieldSpec("scene_seed", "int32", ()),
    FieldSpec("episode_id", "int64", ()),
    FieldSpec("step", "int32", ()),
)


def field_shapes(height: int, width: int, imu_samples: int) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Per-sample (shape, dtype) of every dataset for images of `height` x `width` pixels and
    `imu_samples` IMU samples per step."""
    sizes = {"H": int(height), "W": int(width), "K": int(imu_samples)}
    return {f.name: (tuple(sizes[d] if isinstance(d, str) else d for d in f.shape), np.dtype(f.dtype))
            for f in FIELDS}


def read_manifest(root: str | os.PathLike) -> dict:
    """The manifest of collection `root`; FileNotFoundError with a clear message if it is absent."""
    path = Path(root) / MANIFEST_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{os.fspath(root)!r} has no {MANIFEST_NAME}: not a collection written "
                                f"by sims.collect (or one that has not started)")
    with open(path, encoding="utf-8") as f:
        manifest = json.load(f)
    if manifest.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{os.fspath(path)!r}: schema_version {manifest.get('schema_version')!r}, "
                         f"this reader reads {SCHEMA_VERSION}")
    return manifest


class Shard:
    """Read access to one shard file. The HDF5 file opens on first use and again after a fork, so
    a `Shard` can be handed to data-loader worker processes."""

    def __init__(self, path: str | os.PathLike, depth_in_metres: bool = True) -> None:
        self.path = Path(path)
        self.depth_in_metres = depth_in_metres
        self._file = None
        self._pid = -1
        self._len = int(self.file["action"].shape[0])

    @property
    def file(self):
        """The open h5py.File (read-only)."""
        import h5py

        if self._file is None or self._pid != os.getpid():
            self._file = h5py.File(self.path, "r")
            self._pid = os.getpid()
        return self._file

    @property
    def attrs(self) -> dict:
        return dict(self.file.attrs)

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        if not -self._len <= i < self._len:
            raise IndexError(f"sample {i} out of range for {self._len} samples in {self.path.name}")
        return self.read(np.array([i % self._len]), squeeze=True)

    def read(self, indices: Sequence[int] | np.ndarray, fields: Sequence[str] | None = None,
             squeeze: bool = False) -> dict[str, np.ndarray]:
        """Samples `indices` (any order, repeats allowed) stacked per field; depth as float32
        metres when `depth_in_metres`, else uint16 millimetres."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        # h5py wants strictly increasing indices: read the unique sorted ones, then reorder
        uniq, inverse = np.unique(idx, return_inverse=True)
        out = {}
        for name in fields or [f.name for f in FIELDS]:
            arr = self.file[name][uniq][inverse]
            if name.startswith("depth") and self.depth_in_metres:
                arr = arr.astype(np.float32) / np.float32(DEPTH_SCALE)
            out[name] = arr[0] if squeeze else arr
        return out

    def array(self, name: str) -> np.ndarray:
        """The whole dataset `name` of this shard (meant for the small per-sample arrays)."""
        return self.file[name][...]

    def close(self) -> None:
        if self._file is not None and self._pid == os.getpid():
            self._file.close()
        self._file = None


def open_shards(root: str | os.PathLike, *, allow_incomplete: bool = False, verify: bool = False,
                depth_in_metres: bool = True) -> list[Shard]:
    """The shards listed in `root`'s manifest, in shard order.

    An unfinished collection raises ValueError unless `allow_incomplete`. `verify` checks every
    shard's size and sha256 against the manifest (reads every byte)."""
    root = Path(root)
    manifest = read_manifest(root)
    if not manifest.get("complete") and not allow_incomplete:
        raise ValueError(f"{os.fspath(root)!r}: the collection is not complete "
                         f"({len(manifest['shards'])} of {manifest['planned_shards']} shards); "
                         f"re-run sims.collect with the same arguments, or pass allow_incomplete=True")
    shards = []
    for entry in sorted(manifest["shards"], key=lambda e: e["index"]):
        path = root / entry["file"]
        if not path.is_file():
            raise FileNotFoundError(f"shard {entry['file']!r} listed in the manifest is missing "
                                    f"from {os.fspath(root)!r}")
        if verify and (path.stat().st_size != entry["bytes"] or file_sha256(path) != entry["sha256"]):
            raise ValueError(f"shard {entry['file']!r} does not match its manifest entry (size or sha256)")
        shards.append(Shard(path, depth_in_metres=depth_in_metres))
    return shards


class PairCollection:
    """All samples of a collection as one indexable sequence of dicts of numpy arrays.

    `ds[i]` gives every field of sample i (see the module docstring; depth in float32 metres by
    default), `ds.batch(indices)` a dict of stacked arrays, `ds.array(name)` one field over the
    whole collection (e.g. "action", "increment" for statistics). No torch here;
    `vo_model.data.VODataset` is the in-memory training set built from the same shards.
    """

    def __init__(self, root: str | os.PathLike, *, allow_incomplete: bool = False, verify: bool = False,
                 depth_in_metres: bool = True) -> None:
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.shards = open_shards(self.root, allow_incomplete=allow_incomplete, verify=verify,
                                  depth_in_metres=depth_in_metres)
        self._starts = np.cumsum([0] + [len(s) for s in self.shards])

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the stored frames, pixels."""
        p = self.manifest["params"]
        return int(p["width"]), int(p["height"])

    def __len__(self) -> int:
        return int(self._starts[-1])

    def locate(self, i: int) -> tuple[int, int]:
        """(shard number, index within the shard) of global sample `i`."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample {i} out of range for {len(self)} samples")
        i %= len(self)
        k = bisect.bisect_right(self._starts, i) - 1
        return k, int(i - self._starts[k])

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        k, j = self.locate(int(i))
        return self.shards[k][j]

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        for shard in self.shards:
            for j in range(len(shard)):
                yield shard[j]

    def batch(self, indices: Sequence[int] | np.ndarray,
              fields: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Samples `indices` stacked per field, in the given order (one read per shard touched)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1) % max(len(self), 1)
        shard_of = np.searchsorted(self._starts, idx, side="right") - 1
        parts: dict[str, list[np.ndarray]] = {}
        order = []
        for k in np.unique(shard_of):
            sel = np.nonzero(shard_of == k)[0]
            order.append(sel)
            for name, arr in self.shards[k].read(idx[sel] - self._starts[k], fields).items():
                parts.setdefault(name, []).append(arr)
        if not order:
            return {}
        back = np.argsort(np.concatenate(order), kind="stable")
        return {name: np.concatenate(arrs)[back] for name, arrs in parts.items()}

    def array(self, name: str) -> np.ndarray:
        """Field `name` of every sample, concatenated over the shards."""
        return np.concatenate([s.array(name) for s in self.shards])

    def close(self) -> None:
        for s in self.shards:
            s.close()

    def __enter__(self) -> PairCollection:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

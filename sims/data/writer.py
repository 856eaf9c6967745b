"""Writing one HDF5 shard and the manifest of a VO collection, in the format of `vo_model.schema`.

Both files are written under a temporary name and renamed when complete (`vo_model.files`), so an
interrupted collection leaves only whole shards and a manifest that lists exactly those.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Iterable, Mapping

import numpy as np

from vo_model.files import atomic_path, atomic_write, file_sha256
from vo_model.schema import DEPTH_SCALE, IMAGE_FIELDS, MANIFEST_NAME

__all__ = ["COMPRESSION", "depth_mm", "write_shard_file", "shard_entry", "write_manifest"]

# HDF5 filters of the image datasets. Noisy RGB compresses poorly: on 160x80 frames gzip 4 stores
# ~79 KB a sample against 125 KB raw (~2.3 ms to write, ~1.1 ms to read one sample), lzf ~93 KB
# at half those times.
COMPRESSION = {"gzip": ("gzip", 4), "lzf": ("lzf", None), "none": (None, None)}


def depth_mm(depth: np.ndarray) -> np.ndarray:
    """float32 metres -> uint16 millimetres (0 stays 0 = no reading)."""
    return np.clip(np.rint(depth * DEPTH_SCALE), 0, np.iinfo(np.uint16).max).astype(np.uint16)


def shard_entry(path: Path, index: int, samples: int) -> dict:
    """The manifest's record of a finished shard: file, index, samples, bytes, sha256."""
    return {"file": path.name, "index": index, "samples": samples,
            "bytes": path.stat().st_size, "sha256": file_sha256(path)}


def write_shard_file(path: Path, attrs: Mapping[str, object],
                     shapes: Mapping[str, tuple[tuple[int, ...], np.dtype]], count: int,
                     samples: Iterable[Mapping[str, object]], compression: str = "gzip",
                     progress: Callable[[int], None] | None = None) -> None:
    """Write `count` samples (dicts of schema fields) with file attributes `attrs` to `path`.
    `shapes` gives each field's per-sample shape and dtype (`vo_model.schema.field_shapes`)."""
    import h5py

    codec, level = COMPRESSION[compression]
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs.update(dict(attrs))
            dsets = {}
            for key, (shape, dtype) in shapes.items():
                if key in IMAGE_FIELDS:
                    # one sample per chunk: a random sample read decompresses exactly its own frames
                    dsets[key] = f.create_dataset(key, (count, *shape), dtype=dtype, chunks=(1, *shape),
                                                  compression=codec, compression_opts=level)
                else:
                    dsets[key] = np.zeros((count, *shape), dtype=dtype)
            n = 0
            for sample in samples:
                for key, value in sample.items():
                    dsets[key][n] = value
                n += 1
                if progress is not None:
                    progress(1)
            if n != count:
                raise ValueError(f"{path.name}: {n} samples generated, {count} planned")
            for key in shapes:
                if key not in IMAGE_FIELDS:
                    f.create_dataset(key, data=dsets[key])


def write_manifest(out: Path, manifest: Mapping[str, object]) -> dict:
    """Write `manifest` as OUT/manifest.json atomically; returns it as a dict."""
    atomic_write(out / MANIFEST_NAME, json.dumps(dict(manifest), indent=1))
    return dict(manifest)


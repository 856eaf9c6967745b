"""The file helpers every writer shares: atomic replacement, the mode of what they write, and the
content hash."""

from __future__ import annotations

import hashlib
import stat

import pytest

from vo_model.files import TEMP_SUFFIX, atomic_path, atomic_write, file_sha256


def test_atomic_write_gives_the_mode_a_plain_open_would(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    written = atomic_write(tmp_path / "atomic.txt", "x")
    # Under the usual umask 022 both are 0644; the temporary file was created 0600.
    assert stat.S_IMODE(written.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode)
    assert written.read_text() == "x"


def test_an_interrupted_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "record.json"
    atomic_write(target, b"old")
    with pytest.raises(RuntimeError, match="cut"):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half of the new")
            raise RuntimeError("cut")
    assert target.read_bytes() == b"old"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(TEMP_SUFFIX)]


def test_file_sha256_matches_hashlib_across_block_boundaries(tmp_path):
    data = bytes(range(256)) * 41  # 10 496 bytes: not a multiple of the block below
    path = tmp_path / "blob.bin"
    path.write_bytes(data)
    assert file_sha256(path, block=1000) == hashlib.sha256(data).hexdigest()
    assert file_sha256(path) == hashlib.sha256(data).hexdigest()

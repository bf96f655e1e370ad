"""The one atomic-write helper: whole file or none, its mode, nothing left on error."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from reward_models.atomic import atomic_write, atomic_write_bytes, atomic_write_text


def test_writes_the_file_with_the_shared_mode_or_the_umask(tmp_path):
    path = atomic_write_bytes(tmp_path / "a.bin", b"abc")
    assert path.read_bytes() == b"abc"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "b.txt", "hello", mode=None)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "b.txt"]  # no temporary file left


def test_an_error_keeps_the_old_file_and_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "v.npz"

    def write(tmp):
        with tmp.open("wb") as fh:
            np.savez_compressed(fh, x=np.arange(3))

    atomic_write(path, write)

    def half_then_fail(tmp):
        tmp.write_bytes(b"half a file")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, half_then_fail)
    assert np.load(path)["x"].tolist() == [0, 1, 2]
    assert [p.name for p in tmp_path.iterdir()] == ["v.npz"]


def test_a_missing_folder_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        atomic_write_bytes(tmp_path / "no" / "such.bin", b"")

"""Write a file whole or not at all: into a hidden temporary file in the same folder,
flushed to disk, then renamed over the target. A reader never sees half a file, and
an error (or an interrupt) leaves the old file, if any, and no temporary file behind."""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Callable

_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0) | getattr(os, "O_NOFOLLOW", 0)


def _temporary(path: Path, permissions: int) -> tuple[Path, int]:
    """A new hidden file beside ``path``, opened for writing."""
    for _ in range(100):
        candidate = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            return candidate, os.open(candidate, _FLAGS, permissions)
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {path}")


def atomic_write(path: str | os.PathLike, write: Callable[[Path], object], mode: int | None = 0o644) -> Path:
    """Write ``path`` atomically: ``write(tmp)`` fills ``tmp``, a new empty hidden file
    beside ``path`` (so a writer that takes a file name, not a file, can be used); it
    is then flushed to disk and renamed over ``path``. Return ``path``.

    ``mode`` is the file's permission bits (0o644 by default: data and checkpoints are
    meant to be shared); ``None`` gives a new file's bits under the umask. The folder
    must exist."""
    path = Path(path)
    tmp, fd = _temporary(path, 0o600 if mode is not None else 0o666)
    os.close(fd)
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes, mode: int | None = 0o644) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data), mode)


def atomic_write_text(path: str | os.PathLike, text: str, mode: int | None = 0o644) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write_bytes(path, text.encode("utf-8"), mode)

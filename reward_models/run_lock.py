"""One run per output: an OS file lock that a second run on the same output is refused
by, with a message naming the run that holds it.

The lock is ``filelock``'s (``flock`` on POSIX), which the kernel drops when its holder
exits in any way, SIGKILL included, so a killed run never blocks a later one. Beside
it, the holder writes who it is (pid, host, start time) for the refusal message; that
file is only read when the lock is held, so a stale one left by a killed run is
harmless (the next holder replaces it).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Iterator

from reward_models.atomic import atomic_write_text


class OutputInUse(RuntimeError):
    """Another run holds the output; the message names it."""


def owner_path(lock_path: Path) -> Path:
    """Where the holder of ``lock_path`` writes who it is."""
    return lock_path.with_name(lock_path.name + ".owner")


def _describe_owner(lock_path: Path) -> str:
    try:
        owner = json.loads(owner_path(lock_path).read_text())
        return (f"pid {owner['pid']} on {owner['host']}, started {owner['started']}"
                + (f" ({owner['command']})" if owner.get("command") else ""))
    except (OSError, ValueError, KeyError, TypeError):  # the holder has not written it yet
        return "a run that has not yet said who it is"


@contextlib.contextmanager
def hold_output(lock_path: str | os.PathLike, what: str, hint: str) -> Iterator[None]:
    """Hold ``lock_path`` while the block runs, or raise :class:`OutputInUse` at once
    naming the holder: ``"<what> is in use by <holder>; <hint>"``."""
    from filelock import FileLock, Timeout

    lock_path = Path(lock_path)
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(lock_path)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise OutputInUse(f"{what} is in use by another run ({_describe_owner(lock_path)}; lock file "
                          f"{lock_path}); {hint}") from None
    owner = owner_path(lock_path)
    try:
        record = {"pid": os.getpid(), "host": socket.gethostname(),
                  "started": time.strftime("%Y-%m-%d %H:%M:%S %z"), "command": " ".join(sys.argv)[:300]}
        atomic_write_text(owner, json.dumps(record), mode=None)
        yield
    finally:
        owner.unlink(missing_ok=True)
        lock.release()

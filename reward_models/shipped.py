"""The learned rewards shipped with the package: their names, files and resolution.

Each shipped reward is ``reward_models/pretrained/<name>.safetensors``, with its
evaluation scores in ``<name>.json`` beside it. A checkpoint argument is ``None``
(the caller's default), a shipped reward's bare name (``"xarm_push"``) or a path;
which shipped reward an env uses by default is :mod:`graphirl_envs.pretrained`'s
business. ``graphirl-rebuild-rewards`` rebuilds them all from scratch.
"""

from __future__ import annotations

import os
from pathlib import Path

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
REBUILD_COMMAND = "graphirl-rebuild-rewards"


def available() -> list[str]:
    """The names of the shipped rewards, sorted."""
    return sorted(p.stem for p in PRETRAINED_DIR.glob("*.safetensors"))


def is_shipped_name(checkpoint) -> bool:
    """A bare string name (no folder, no suffix) is a shipped reward's name, never a
    file; a ``Path`` (any ``os.PathLike``) is always a file."""
    if not isinstance(checkpoint, str):
        return False
    path = Path(checkpoint)
    return path.name == checkpoint and not path.suffix and checkpoint not in ("", ".", "..")


def spec_argument(checkpoint: str | os.PathLike | None) -> str | None:
    """A checkpoint argument as a gym wrapper records it in ``env.spec``: shipped names as
    they are, paths made absolute so the spec rebuilds the env from any directory (and
    as a string: a Path would make the spec non-JSON)."""
    if checkpoint is None or is_shipped_name(checkpoint):
        return checkpoint
    return str(Path(checkpoint).expanduser().absolute())


def resolve(checkpoint: str | os.PathLike) -> Path:
    """A shipped reward's name or a path, as a checkpoint file path.

    A bare name such as ``"xarm_push"`` means a shipped reward; anything with a folder
    or a suffix (``"./mine.safetensors"``, ``"runs/push"``) means a file. So a file in
    the working directory never shadows a shipped reward, nor the reverse; and a
    ``Path("xarm_push")`` is the file ``./xarm_push``.
    """
    if is_shipped_name(checkpoint):
        candidate = PRETRAINED_DIR / f"{checkpoint}.safetensors"
        if candidate.is_file():
            return candidate
        raise FileNotFoundError(
            f"no shipped reward named {checkpoint!r} (shipped: {', '.join(available()) or 'none'}); rebuild them "
            f"with `{REBUILD_COMMAND}`, or pass a path (./{checkpoint}, ./{checkpoint}.safetensors) for a file "
            f"of your own"
        )
    path = Path(checkpoint).expanduser()
    if path.is_file():
        return path
    if path.is_dir():
        raise IsADirectoryError(f"reward checkpoint {str(path)!r} is a directory, not a checkpoint file "
                                f"(pass the .safetensors file, or None for the task's shipped reward)")
    raise FileNotFoundError(f"reward checkpoint {path} does not exist")


def command_line_path(argument: str) -> str:
    """The checkpoint file a command-line argument names: a shipped reward's name means
    that reward; a bare name that is no shipped reward means a file of that name, if
    there is one (``graphirl-train-reward --output mine`` writes ``./mine``)."""
    if not is_shipped_name(argument) or (argument not in available() and Path(argument).is_file()):
        return argument
    return str(resolve(argument))

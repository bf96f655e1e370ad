"""The learned rewards shipped inside the package, and which one each env uses.

Shipped checkpoints live in ``reward_models/pretrained/<name>.safetensors`` with their
evaluation scores in ``<name>.json`` beside them:

- ``xarm_reach``, ``xarm_push``, ``xarm_peg_in_box``: trained on the hand
  demonstrations (another embodiment, randomised appearance, detector boxes);
- ``sweep_<embodiment>_from_standard``: trained on the *other three* embodiments in
  SweepToTop Standard, the default for RL in Diverse (the paper's cross-embodiment,
  cross-environment protocol); ``sweep_<embodiment>_from_diverse`` the reverse, the
  default for RL in Standard.

``python -m graphirl_envs.pretrained`` rebuilds them all from scratch (see
:mod:`graphirl_envs.rebuild_rewards`).
"""

from __future__ import annotations

from pathlib import Path

import reward_models
from graphirl_envs import SWEEP_REWARD_FROM, XARM_TASKS
from graphirl_envs import sweep_reward_name as sweep_name

PRETRAINED_DIR = Path(reward_models.__file__).resolve().parent / "pretrained"
XARM_NAMES = {task.class_name: task.reward for task in XARM_TASKS.values()}


def default_name(task) -> str:
    """The shipped reward for an (unwrapped) env."""
    kind = type(task).__name__
    for cls in type(task).__mro__:  # the goal envs are their task's subclasses
        if cls.__name__ in XARM_NAMES:
            return XARM_NAMES[cls.__name__]
    if kind == "SweepToTopEnv":
        return sweep_name(task.embodiment.name, SWEEP_REWARD_FROM[task.variant.name])
    raise ValueError(f"no pretrained reward for {kind}; pass checkpoint= a path to your own")


def available() -> list[str]:
    return sorted(p.stem for p in PRETRAINED_DIR.glob("*.safetensors"))


def is_shipped_name(checkpoint) -> bool:
    """A bare string name (no folder, no suffix) is a shipped reward's name, never a
    file; a ``Path`` (any ``os.PathLike``) is always a file."""
    if not isinstance(checkpoint, str):
        return False
    path = Path(checkpoint)
    return path.name == checkpoint and not path.suffix and checkpoint not in ("", ".", "..")


def spec_argument(checkpoint) -> str | None:
    """A checkpoint argument as the wrapper records it in ``env.spec``: shipped names as
    they are, paths made absolute so the spec rebuilds the env from any directory (and
    as a string: a Path would make the spec non-JSON)."""
    if checkpoint is None or is_shipped_name(checkpoint):
        return checkpoint
    return str(Path(checkpoint).expanduser().absolute())


def resolve(checkpoint: str | None, task=None) -> Path:
    """A checkpoint argument (None, a shipped name or a path) as a file path; ``None``
    means the shipped reward of ``task``, an unwrapped env.

    A bare name such as ``"xarm_push"`` means a shipped reward; anything with a folder
    or a suffix (``"./mine.safetensors"``, ``"runs/push"``) means a file. So a file in
    the working directory never shadows a shipped reward, nor the reverse; and a
    ``Path("xarm_push")`` is the file ``./xarm_push``.
    """
    if checkpoint is None and task is None:
        raise ValueError("resolve(None) needs the task (an unwrapped env) whose shipped reward it means")
    name = default_name(task) if checkpoint is None else checkpoint
    if is_shipped_name(name):
        candidate = PRETRAINED_DIR / f"{name}.safetensors"
        if candidate.is_file():
            return candidate
        raise FileNotFoundError(
            f"no shipped reward named {name!r} (shipped: {', '.join(available()) or 'none'}); rebuild them with "
            f"`python -m graphirl_envs.pretrained`, or pass a path (./{name}, ./{name}.safetensors) for a file "
            f"of your own"
        )
    path = Path(name).expanduser()
    if path.is_file():
        return path
    if path.is_dir():
        raise IsADirectoryError(f"reward checkpoint {str(path)!r} is a directory, not a checkpoint file "
                                f"(pass the .safetensors file, or None for the task's shipped reward)")
    raise FileNotFoundError(f"reward checkpoint {path} does not exist")


if __name__ == "__main__":
    from graphirl_envs.rebuild_rewards import main

    main()

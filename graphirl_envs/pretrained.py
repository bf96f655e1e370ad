"""Which shipped learned reward each env uses; the registry itself is :mod:`reward_models.shipped`.

Shipped checkpoints live in ``reward_models/pretrained/<name>.safetensors`` with their
evaluation scores in ``<name>.json`` beside them:

- ``xarm_reach``, ``xarm_push``, ``xarm_peg_in_box``: trained on the hand
  demonstrations (another embodiment, randomised appearance, detector boxes);
- ``sweep_<embodiment>_from_standard``: trained on the *other three* embodiments in
  SweepToTop Standard, the default for RL in Diverse (the paper's cross-embodiment,
  cross-environment protocol); ``sweep_<embodiment>_from_diverse`` the reverse, the
  default for RL in Standard.

``graphirl-rebuild-rewards`` (or ``python -m graphirl_envs.pretrained``) rebuilds them
all from scratch (see :mod:`graphirl_envs.rebuild_rewards`).
"""

from __future__ import annotations

from pathlib import Path

from graphirl_envs import SWEEP_REWARD_FROM, XARM_TASKS
from graphirl_envs import sweep_reward_name as sweep_name
from reward_models import shipped
from reward_models.shipped import PRETRAINED_DIR, available, is_shipped_name, spec_argument

__all__ = ["PRETRAINED_DIR", "XARM_NAMES", "available", "default_name", "is_shipped_name", "resolve",
           "spec_argument", "sweep_name"]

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


def resolve(checkpoint: str | None, task=None) -> Path:
    """A checkpoint argument (None, a shipped name or a path) as a file path; ``None``
    means the shipped reward of ``task``, an unwrapped env. Names and paths as
    :func:`reward_models.shipped.resolve` reads them."""
    if checkpoint is None and task is None:
        raise ValueError("resolve(None) needs the task (an unwrapped env) whose shipped reward it means")
    return shipped.resolve(default_name(task) if checkpoint is None else checkpoint)


if __name__ == "__main__":
    from graphirl_envs.rebuild_rewards import main

    main()

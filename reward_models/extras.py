"""Optional dependencies: which extra installs each, and one error that says so.

The base install runs the envs and the learned rewards (numpy); the ``train`` extra
adds torch, stable-baselines3 and the rest of training. An import or command that
needs an extra raises :class:`MissingExtraError`, whose message names the extra::

    with needs_extra("graphirl_envs.sb3"):
        import stable_baselines3

    @command("graphirl-eval-reward")
    def main(argv=None): ...   # prints the message and exits 1, without a traceback
"""

from __future__ import annotations

import functools
import sys
from contextlib import contextmanager
from typing import Callable, Iterator, Sequence

PACKAGE = "graphirl-envs"
# Top-level module -> the extra of pyproject.toml that installs it.
EXTRA_OF = {
    "torch": "train",
    "stable_baselines3": "train",
    "tensorboard": "train",
    "matplotlib": "train",
    "scipy": "train",
    "filelock": "train",
    "pytest": "test",
}


class MissingExtraError(ModuleNotFoundError):
    """An optional dependency is not installed; the message says which extra installs it."""


def missing_extra(what: str, module: str) -> MissingExtraError | None:
    """The error for ``what`` lacking ``module`` (a dotted name), or None if no extra has it."""
    top = module.split(".")[0]
    extra = EXTRA_OF.get(top)
    if extra is None:
        return None
    return MissingExtraError(f"{what} needs the {extra} extra: pip install '{PACKAGE}[{extra}]' "
                             f"(no module named {top!r})", name=top)


@contextmanager
def needs_extra(what: str) -> Iterator[None]:
    """Imports inside the block that fail for want of an extra's package raise
    :class:`MissingExtraError` naming the extra and ``what`` (the outermost block's,
    what the caller did); other errors pass unchanged."""
    try:
        yield
    except ModuleNotFoundError as exc:
        error = missing_extra(what, exc.name or "")
        if error is None:
            raise
        raise error from None


def command(name: str) -> Callable[[Callable], Callable]:
    """Decorate a console command's ``main``: a missing extra ends it with the message
    (exit status 1) instead of a traceback."""

    def decorate(main: Callable) -> Callable:
        @functools.wraps(main)
        def run(*args, **kwargs):
            try:
                with needs_extra(name):
                    return main(*args, **kwargs)
            except MissingExtraError as exc:
                print(f"{name}: error: {exc}", file=sys.stderr)
                raise SystemExit(1) from None

        return run

    return decorate


@command("graphirl-train-reward")
def train_reward_command(argv: Sequence[str] | None = None) -> int:
    """The ``graphirl-train-reward`` entry point: :func:`reward_models.train.main`, which
    needs torch from its first import on."""
    from reward_models.train import main

    return main(argv)

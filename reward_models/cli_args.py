"""Command-line options generated from documented dataclasses (cleanrl-style configs).

A config field is declared with :func:`arg` (default plus help text); the training
and evaluation commands turn every field into ``--field-name`` and nested config
dataclasses into ``--prefix-field-name``, so the dataclass is the single list of
options, their defaults and their documentation.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import types
import typing
from pathlib import Path
from typing import Any, Sequence


def arg(default: Any = dataclasses.MISSING, help: str = "", *, choices: Sequence[str] | None = None, factory=None):
    """A dataclass field with help text (and optional choices) for the command line."""
    metadata = {"help": help, "choices": tuple(choices) if choices else None}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def add_renamed_option(parser: argparse.ArgumentParser, old: str, new: str, dest: str, *,
                       flag_value: Any = dataclasses.MISSING, type=None) -> None:
    """Accept ``old``, an earlier spelling of option ``new``, with a warning on stderr;
    hidden from ``--help``. ``flag_value`` makes ``old`` a flag that sets ``dest`` to it
    (``--quiet`` for ``--no-progress``)."""

    class Renamed(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            print(f"{parser.prog}: {old} is deprecated, write {new} (every graphirl command spells it so)",
                  file=sys.stderr)
            setattr(namespace, self.dest, flag_value if self.nargs == 0 else values)

    kwargs: dict[str, Any] = {"dest": dest, "action": Renamed, "help": argparse.SUPPRESS,
                              "default": argparse.SUPPRESS}
    if flag_value is not dataclasses.MISSING:
        kwargs["nargs"] = 0
    elif type is not None:
        kwargs["type"] = type
    parser.add_argument(old, **kwargs)


def _unwrap_optional(tp):
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(members) == 1:
            return members[0], True
    return tp, False


def add_arguments(parser: argparse.ArgumentParser, cls, prefix: str = "") -> None:
    """Add one option per field of dataclass ``cls`` (recursing into nested dataclasses)."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            add_arguments(parser, tp, prefix=f"{prefix}{f.name}_")
            continue
        option = "--" + (prefix + f.name).replace("_", "-")
        dest = prefix + f.name
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default is dataclasses.MISSING and f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        kwargs: dict[str, Any] = {"dest": dest, "help": f.metadata.get("help", "")}
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
            kwargs["default"] = default
        elif typing.get_origin(tp) is tuple:
            kwargs["nargs"] = "*"
            kwargs["type"] = typing.get_args(tp)[0]
            kwargs["default"] = default
        else:
            kwargs["type"] = tp
            kwargs["default"] = default
            if f.metadata.get("choices"):
                kwargs["choices"] = f.metadata["choices"]
            if required:
                kwargs["required"] = True
        if not required and "default" not in kwargs["help"] and default not in (None, ()):
            kwargs["help"] += f" (default: {default})"
        parser.add_argument(option, **kwargs)


def from_arguments(cls, namespace: argparse.Namespace, prefix: str = ""):
    """Build dataclass ``cls`` from a namespace filled by :func:`add_arguments`."""
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            values[f.name] = from_arguments(tp, namespace, prefix=f"{prefix}{f.name}_")
            continue
        value = getattr(namespace, prefix + f.name)
        if typing.get_origin(tp) is tuple and value is not None:
            value = tuple(value)
        values[f.name] = value
    return cls(**values)


def unwritable(path: str | Path, folder: bool = False) -> str | None:
    """Why nothing can be written at ``path`` (a file to write or, with ``folder``, a
    folder to write into), or ``None`` if something can: checked before a long run, not
    after it."""
    path = Path(path)
    try:
        if folder and path.exists() and not path.is_dir():
            return f"{path} is a file, not a folder"
        if not folder and path.is_dir():
            return f"{path} is a folder, not a file"
        nearest = path if folder else path.parent
        while not nearest.exists():  # where the folders still missing would be made from
            if os.path.islink(nearest):
                return f"{nearest} is a symbolic link that leads nowhere, so {path} cannot be made"
            nearest = nearest.parent
        if not nearest.is_dir():
            return f"{nearest} is a file, so {path} cannot be made"
        # A real file: permissions alone do not tell (root, read-only or virtual file systems).
        with tempfile.TemporaryFile(dir=nearest):
            pass
    except OSError as exc:
        return f"cannot write in {path if folder else path.parent} ({exc.strerror or exc})"
    return None

"""One way to declare a command's options: a dataclass whose fields carry their help text.

Each console script describes its options as a dataclass (CleanRL's `Args`); `build_parser` turns
it into an argparse parser, so flags, defaults, `--help` and argparse's exit code 2 for a bad flag
come from one declaration. `option(...)` is `dataclasses.field` with the argparse details in its
metadata; the field's type picks the argparse type (int, float, str; `X | None` for "not given").
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any, TypeVar

T = TypeVar("T")

_PARSERS = {int: int, float: float, str: str}


def option(default: Any = dataclasses.MISSING, help: str = "", *, flags: tuple[str, ...] = (),
           positional: bool = False, **argparse_kwargs: Any) -> Any:
    """A dataclass field that is also a command-line option.

    flags: the option strings (default `--field-name`); positional: an argument without a flag;
    argparse_kwargs: passed to `add_argument` (choices, metavar, nargs, required, action, group).
    """
    meta = {"help": help, "flags": flags, "positional": positional, "kwargs": argparse_kwargs}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _scalar_type(hint: Any) -> Any:
    """int / float / str / bool of a field type, looking through `X | None` and `list[X]`."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) is list or (args and len(args) == 1):
        return _scalar_type(args[0])
    return hint


def add_options(parser: argparse.ArgumentParser, cls: type, show_defaults: bool = False) -> argparse.ArgumentParser:
    """Add one argument per field of the dataclass `cls` to `parser` (in field order).

    show_defaults: append " (default: X)" to each help text whose default is not empty.
    A field's `group` names a mutually exclusive group (created on first use)."""
    hints = typing.get_type_hints(cls)
    groups: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        meta = f.metadata
        kwargs = dict(meta.get("kwargs", {}))
        target = parser
        group = kwargs.pop("group", None)
        if group is not None:
            if group not in groups:
                groups[group] = parser.add_mutually_exclusive_group()
            target = groups[group]
        help_text = meta.get("help", "").replace("%", "%%")  # argparse formats help strings with %
        has_default = f.default is not dataclasses.MISSING
        if show_defaults and has_default and f.default not in ("", None):
            help_text += f" (default: {f.default})"
        kind = _scalar_type(hints[f.name])
        if meta.get("positional"):
            target.add_argument(f.name, type=_PARSERS.get(kind, str), help=help_text, **kwargs)
            continue
        flags = meta.get("flags") or ("--" + f.name.replace("_", "-"),)
        kwargs.setdefault("dest", f.name)
        if has_default:
            kwargs.setdefault("default", f.default)
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            kwargs.setdefault("default", f.default_factory())  # type: ignore[misc]
        if kind is bool:
            kwargs.setdefault("action", argparse.BooleanOptionalAction)
        elif kwargs.get("action") is None:
            kwargs["type"] = _PARSERS.get(kind, str)
        target.add_argument(*flags, help=help_text, **kwargs)
    return parser


def build_parser(cls: type, prog: str, description: str, show_defaults: bool = False,
                 **parser_kwargs: Any) -> argparse.ArgumentParser:
    """An argparse parser for the options dataclass `cls`."""
    parser = argparse.ArgumentParser(prog=prog, description=description, **parser_kwargs)
    return add_options(parser, cls, show_defaults)


def from_namespace(cls: type[T], namespace: argparse.Namespace) -> T:
    """The dataclass instance of a parsed namespace (fields only; extra attributes are ignored)."""
    values = vars(namespace)
    return cls(**{f.name: values[f.name] for f in dataclasses.fields(cls) if f.name in values})  # type: ignore[arg-type]


def parse(cls: type[T], argv: list[str] | None, prog: str, description: str, show_defaults: bool = False,
          **parser_kwargs: Any) -> T:
    """Parse `argv` (None: sys.argv[1:]) into an instance of the options dataclass `cls`."""
    parser = build_parser(cls, prog, description, show_defaults, **parser_kwargs)
    return from_namespace(cls, parser.parse_args(argv))

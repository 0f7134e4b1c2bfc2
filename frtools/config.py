"""TOML files into frozen dataclasses: the one config loader of every stage.

`read_toml` parses a file; `coerce` checks a table against a dataclass and builds it. The
dataclass is the schema: each field's annotation is its type (bool, int, float, str, Path, a
tuple of numbers, a nested dataclass for a sub-table, optionally `| None`), a field without a
default is required, and `spec(...)` in a field's metadata adds choices, a minimum, a tuple
length, or keeps the field out of the file. Every problem is a ConfigError naming the file and
the field, worded by the caller's `Wording` (each file type keeps the wording its users know).
"""

from __future__ import annotations

import math
import os
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import MISSING, Field, dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any, TypeVar

from frtools.errors import ConfigError

T = TypeVar("T")

_SPEC = "frtools.config"
"""The key of a field's metadata that `spec` fills."""


def spec(*, choices: tuple[str, ...] | None = None, minimum: float | None = None,
         length: int | None = None, in_file: bool = True) -> dict[str, Any]:
    """Field metadata for `coerce`: a string's allowed values, a number's minimum (the number
    must then also be finite), the length of a `tuple[float, ...]`, or `in_file=False` for a
    field the file cannot set (the caller gives it, or its default stays)."""
    return {_SPEC: {"choices": choices, "minimum": minimum, "length": length,
                    "in_file": in_file}}


@dataclass(frozen=True)
class Wording:
    """How a file type words its config errors. Templates are `str.format`ted with: source (the
    file), field (the dotted field name; for unknown keys the first one, sorted), fields (all
    unknown dotted names, sorted, comma-separated), known (the table's field names), value (the
    repr of the value found), want (what the field takes, such as 'a number >= 0.0') and type
    (its type's short name, such as 'int')."""

    unknown: str = "{source}: {field}: unknown field (known: {known})"
    missing: str = "{source}: {field}: missing"
    wrong: str = "{source}: {field}: must be {want}, not {value}"
    not_table: str = "{source}: {field}: must be a table"
    nested: Wording | None = None
    """The wording inside a sub-table (None: this one)."""


FIELD_WORDING = Wording()
"""`file: dotted.field: what is wrong`, the default."""


def read_toml(path: Path | str, *, what: str = "config file") -> dict[str, Any]:
    """The parsed TOML file; ConfigError naming it (as `what`) when it is missing, unreadable,
    not UTF-8 text or not valid TOML."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ConfigError(f"{path}: {what} not found") from err
    except OSError as err:
        raise ConfigError(f"{path}: cannot read {what} ({err.strerror})") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML (not UTF-8 text: {err.reason})") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML ({err})") from err


def table(data: Mapping[str, Any], name: str, *, source: str) -> dict[str, Any]:
    """`data[name]` as a dict ({} if absent); ConfigError '{source}: [name] must be a table'."""
    part = data.get(name, {})
    if not isinstance(part, dict):
        raise ConfigError(f"{source}: [{name}] must be a table")
    return dict(part)


def coerce(cls: type[T], data: Mapping[str, Any], *, source: str, prefix: str = "",
           wording: Wording = FIELD_WORDING, given: Mapping[str, Any] | None = None) -> T:
    """Build dataclass `cls` from table `data`, checking every value against its field.

    `given`: values the caller supplies for fields the file does not set (such as the file's
    own path). Unknown keys, missing required fields, values of the wrong type and a scalar
    where a sub-table belongs are ConfigErrors worded by `wording`; `prefix` is prepended to
    field names (the sub-table's path).
    """
    if not is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    given = dict(given or {})
    hints = typing.get_type_hints(cls)
    settable = [f for f in fields(cls) if f.init and f.name not in given
                and _spec(f)["in_file"]]
    names = [f.name for f in settable]
    unknown = sorted(k for k in data if k not in names)
    if unknown:
        raise ConfigError(wording.unknown.format(
            source=source, field=prefix + unknown[0],
            fields=", ".join(prefix + k for k in unknown), known=", ".join(sorted(names))))
    values: dict[str, Any] = dict(given)
    for f in settable:
        name = prefix + f.name
        if f.name not in data:
            if f.default is MISSING and f.default_factory is MISSING:
                raise ConfigError(wording.missing.format(source=source, field=name))
            continue
        kind, optional = _unwrap(hints[f.name])
        value = data[f.name]
        if optional and value is None:
            values[f.name] = None
        elif is_dataclass(kind):
            if not isinstance(value, dict):
                raise ConfigError(wording.not_table.format(source=source, field=name))
            values[f.name] = coerce(typing.cast(type, kind), value, source=source,
                                    prefix=name + ".", wording=wording.nested or wording)
        else:
            values[f.name] = _value(kind, value, field=f, name=name, source=source,
                                    wording=wording)
    return cls(**values)


def _spec(f: Field[Any]) -> dict[str, Any]:
    return dict(f.metadata.get(_SPEC, spec()[_SPEC]))


def _unwrap(hint: Any) -> tuple[Any, bool]:
    """(the type, whether None is allowed) of `X | None` or `X`."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return hint, False


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _value(kind: Any, value: Any, *, field: Field[Any], name: str, source: str,
           wording: Wording) -> Any:
    """`value` as a `kind`, or the wording's `wrong` ConfigError."""
    rules = _spec(field)
    minimum, choices = rules["minimum"], rules["choices"]
    ok, out = True, value
    if kind is bool:
        want, short, ok = "true or false", "bool", isinstance(value, bool)
    elif kind is int:
        want, short = "an integer", "int"
        # An integral float (3.0, as JSON may write it) is the integer it equals.
        ok = _number(value) and float(value).is_integer()
        out = int(value) if ok else value
    elif kind is float:
        want, short, ok = "a number", "float", _number(value)
        if ok and minimum is not None:
            want += f" >= {minimum}"
            ok = math.isfinite(value) and value >= minimum
        out = float(value) if ok else value
    elif kind is str:
        want, short, ok = "a string", "str", isinstance(value, str)
        if ok and choices is not None:
            want, ok = f"one of {', '.join(choices)}", value in choices
    elif kind is Path:
        want, short, ok = "a path", "Path", isinstance(value, str | os.PathLike)
        out = Path(value) if ok else value
    elif typing.get_origin(kind) is tuple:
        args = typing.get_args(kind)
        n = rules["length"] if args[-1:] == (Ellipsis,) else len(args)
        want = short = f"list of {n} numbers"
        want = "a " + want
        ok = isinstance(value, list | tuple) and len(value) == n and all(map(_number, value))
        out = tuple(float(v) for v in value) if ok else value
    else:
        raise TypeError(f"{name}: coerce() has no rule for {kind!r}")
    if not ok:
        raise ConfigError(wording.wrong.format(source=source, field=name, value=repr(value),
                                               want=want, type=short))
    return out


__all__ = ["FIELD_WORDING", "Wording", "coerce", "read_toml", "spec", "table"]

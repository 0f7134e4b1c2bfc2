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
import re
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


# --- rewriting values in place --------------------------------------------------------------------
_TABLE_LINE = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
_KEY_LINE = re.compile(r"^(\s*)([A-Za-z0-9_-]+)(\s*=\s*)(.*)$")


def toml_value(value: Any) -> str:
    """A bool, int, finite float or string as TOML text; ConfigError for anything else."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float) and math.isfinite(value):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise ConfigError(f"cannot write {value!r} as a TOML value")


def _comment_start(text: str) -> int:
    """Index of the `#` that starts a trailing comment of a value (len(text) if none)."""
    quote = ""
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return i
    return len(text)


def _dotted_get(data: Mapping[str, Any], dotted: str) -> Any:
    node: Any = data
    for part in dotted.split("."):
        node = node[part]
    return node


def set_toml_values(text: str, values: Mapping[str, Any], *, source: str,
                    notes: Mapping[str, list[str]] | None = None,
                    note_marker: str = "# tune:") -> str:
    """`text` with each `table.key = value` of `values` (dotted: the full table name, then the
    key) rewritten on its own line, everything else kept byte for byte.

    A trailing comment on a rewritten line stays; a key missing from its table is added after
    the table's last line, a missing table at the end. `notes[dotted]` are comment lines put
    right above the key, each starting with `note_marker`; lines with that marker already there
    are replaced, so a rerun does not pile them up. The result is parsed with tomllib and must
    hold exactly the new values and every old one: otherwise ConfigError naming `source`.
    """
    notes = notes or {}
    pending = {dotted: toml_value(v) for dotted, v in values.items()}

    def key_lines(dotted: str, indent: str, tail: str) -> list[str]:
        key = dotted.rpartition(".")[2]
        return [f"{indent}{note_marker} {note}\n" for note in notes.get(dotted, [])] + \
            [f"{indent}{key} = {pending.pop(dotted)}{tail}\n"]

    out: list[str] = []
    table_name = ""
    table_end: dict[str, int] = {}
    """table -> index in `out` after its last key line (where a missing key goes)."""
    for line in text.splitlines():
        header = _TABLE_LINE.match(line)
        if header and not line.lstrip().startswith("[["):
            table_name = ".".join(p.strip() for p in header.group(1).split("."))
            out.append(line + "\n")
            table_end[table_name] = len(out)
            continue
        match = _KEY_LINE.match(line)
        dotted = f"{table_name}.{match.group(2)}" if match else ""
        if match and dotted in pending:
            while out and out[-1].lstrip().startswith(note_marker):  # the last run's notes
                out.pop()
            rest = match.group(4)
            cut = _comment_start(rest)
            tail = ("  " + rest[cut:].rstrip()) if cut < len(rest) else ""
            out.extend(key_lines(dotted, match.group(1), tail))
        else:
            out.append(line + "\n")
        if match:
            table_end[table_name] = len(out)
    missing: dict[str, list[str]] = {}
    for dotted in pending:
        missing.setdefault(dotted.rpartition(".")[0], []).append(dotted)
    for name in sorted((n for n in missing if n in table_end), key=lambda n: -table_end[n]):
        at = table_end[name]
        out[at:at] = [ln for d in missing[name] for ln in key_lines(d, "", "")]
    for name in (n for n in missing if n not in table_end):
        out.append(f"\n[{name}]\n")
        out.extend(ln for d in missing[name] for ln in key_lines(d, "", ""))
    new_text = "".join(out)
    try:
        old, new = tomllib.loads(text), tomllib.loads(new_text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML after rewriting ({err})") from err
    for dotted, value in values.items():
        if _dotted_get(new, dotted) != value:
            raise ConfigError(f"{source}: {dotted} could not be rewritten in place (a value "
                              "over several lines?)")
    if _without(new, values) != _without(old, values):
        raise ConfigError(f"{source}: rewriting {', '.join(values)} changed other values")
    return new_text


def _without(data: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of `data` without the dotted keys of `values` (nor tables left empty)."""
    copy: dict[str, Any] = {k: _without(v, {}) if isinstance(v, dict) else v
                            for k, v in data.items()}
    for dotted in values:
        parts = dotted.split(".")
        node = copy
        for part in parts[:-1]:
            node = node.get(part, {})
        node.pop(parts[-1], None)
    return _prune(copy)


def _prune(data: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for key, value in data.items():
        value = _prune(value) if isinstance(value, dict) else value
        if value != {}:
            out[key] = value
    return out

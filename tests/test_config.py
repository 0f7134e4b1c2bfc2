"""The one config loader (frtools/config.py): TOML files into frozen dataclasses, and errors that
name the file and the field."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from frtools.config import FIELD_WORDING, Wording, coerce, read_toml, spec
from frtools.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    name: str = "a"
    mode: str = field(default="x", metadata=spec(choices=("x", "y")))
    gap_s: float = field(default=0.5, metadata=spec(minimum=0.0))
    pose: tuple[float, ...] | None = field(default=None, metadata=spec(length=3))


@dataclass(frozen=True)
class Outer:
    required: int
    where: Path = Path("here")
    flag: bool = False
    rate: float = 1.0
    pair: tuple[float, float] = (0.0, 1.0)
    inner: Inner = field(default_factory=Inner)
    origin: str = field(default="", metadata=spec(in_file=False))


def test_values_are_coerced_nested_and_defaulted() -> None:
    got = coerce(Outer, {"required": 3.0, "where": "d/e", "rate": 2, "pair": [1, 2],
                         "inner": {"mode": "y", "pose": [1, 2, 3]}}, source="f.toml",
                 given={"origin": "f.toml"})
    assert got == Outer(required=3, where=Path("d/e"), rate=2.0, pair=(1.0, 2.0),
                        inner=Inner(mode="y", pose=(1.0, 2.0, 3.0)), origin="f.toml")
    assert isinstance(got.required, int)
    assert isinstance(got.rate, float)


@pytest.mark.parametrize(("data", "message"), [
    ({}, "f.toml: required: missing"),
    ({"required": 1, "extra": 2}, "f.toml: extra: unknown field (known: flag, inner, pair, "
                                  "rate, required, where)"),
    ({"required": 1, "origin": "x"}, "f.toml: origin: unknown field"),
    ({"required": 1.5}, "f.toml: required: must be an integer, not 1.5"),
    ({"required": True}, "f.toml: required: must be an integer, not True"),
    ({"required": 1, "flag": 1}, "f.toml: flag: must be true or false, not 1"),
    ({"required": 1, "rate": "2"}, "f.toml: rate: must be a number, not '2'"),
    ({"required": 1, "where": 5}, "f.toml: where: must be a path, not 5"),
    ({"required": 1, "pair": [1]}, "f.toml: pair: must be a list of 2 numbers, not [1]"),
    ({"required": 1, "inner": 3}, "f.toml: inner: must be a table"),
    ({"required": 1, "inner": {"nme": "b"}}, "f.toml: inner.nme: unknown field (known: gap_s, "
                                              "mode, name, pose)"),
    ({"required": 1, "inner": {"name": 2}}, "f.toml: inner.name: must be a string, not 2"),
    ({"required": 1, "inner": {"mode": "z"}}, "f.toml: inner.mode: must be one of x, y, not 'z'"),
    ({"required": 1, "inner": {"gap_s": -1}}, "f.toml: inner.gap_s: must be a number >= 0.0, "
                                               "not -1"),
    ({"required": 1, "inner": {"gap_s": float("inf")}}, "inner.gap_s: must be a number >= 0.0"),
    ({"required": 1, "inner": {"pose": [1, 2]}}, "f.toml: inner.pose: must be a list of 3 "
                                                  "numbers, not [1, 2]"),
])
def test_every_problem_names_the_file_and_the_field(data: dict[str, object],
                                                    message: str) -> None:
    with pytest.raises(ConfigError) as err:
        coerce(Outer, data, source="f.toml", wording=FIELD_WORDING)
    assert message in str(err.value)
    assert str(err.value).startswith("f.toml: ")


def test_a_file_type_words_its_own_errors() -> None:
    wording = Wording(unknown="{source}: unknown field(s) {fields}",
                      wrong="{source}: '{field}' = {value} is not a {type}",
                      nested=Wording(unknown="{source}: unknown key {field}"))
    with pytest.raises(ConfigError, match=r"^s: unknown field\(s\) b, z$"):
        coerce(Outer, {"required": 1, "z": 0, "b": 0}, source="s", wording=wording)
    with pytest.raises(ConfigError, match=r"^s: 'rate' = True is not a float$"):
        coerce(Outer, {"required": 1, "rate": True}, source="s", wording=wording)
    with pytest.raises(ConfigError, match=r"^s: unknown key inner\.q$"):
        coerce(Outer, {"required": 1, "inner": {"q": 1}}, source="s", wording=wording)


def test_read_toml_names_the_file_on_every_failure(tmp_path: Path) -> None:
    good = tmp_path / "good.toml"
    good.write_text("[a]\nb = 1\n")
    assert read_toml(good) == {"a": {"b": 1}}
    with pytest.raises(ConfigError, match=r"nope\.toml: planner config not found$"):
        read_toml(tmp_path / "nope.toml", what="planner config")
    with pytest.raises(ConfigError, match=rf"^{tmp_path}: cannot read map \("):
        read_toml(tmp_path, what="map")
    broken = tmp_path / "broken.toml"
    broken.write_text("[a\n")
    with pytest.raises(ConfigError, match=r"broken\.toml: not valid TOML \("):
        read_toml(broken)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00a = 1")
    with pytest.raises(ConfigError, match=r"binary\.toml: not valid TOML \(not UTF-8 text"):
        read_toml(binary)

"""Every etc/ defaults file maps 1:1 onto its parameter dataclass and holds its defaults (the files
tools/write_default_toml.py writes, and the hand-commented ones it only lists). The generated
waypoint map is checked by tests/test_track.py."""

import dataclasses
import tomllib
import typing
from pathlib import Path

import pytest
from tool_modules import load_tool

ROOT = Path(__file__).resolve().parents[1]
_tool = load_tool("write_default_toml")

EXPECTED = {rel: obj for rel, (obj, _) in _tool.TARGETS.items()} | _tool.HAND_WRITTEN


def _build(cls, table: dict):
    """Generic TOML table -> frozen dataclass (what the lead's loader does), strict on keys."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    assert set(table) == names, f"{cls.__name__}: keys {sorted(set(table) ^ names)}"
    kwargs = {}
    for name, value in table.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            kwargs[name] = _build(hint, value)
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


@pytest.mark.parametrize("rel", sorted(EXPECTED))
def test_toml_matches_dataclass_defaults(rel):
    expected = EXPECTED[rel]
    with open(ROOT / rel, "rb") as f:
        table = tomllib.load(f)
    assert _build(type(expected), table) == expected

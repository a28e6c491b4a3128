"""etc/ TOML files map 1:1 onto the parameter dataclasses and hold their defaults."""

import dataclasses
import importlib.util
import tomllib
import typing
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("write_default_toml", ROOT / "tools" / "write_default_toml.py")
_tool = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_tool)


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


@pytest.mark.parametrize("rel", sorted(_tool.TARGETS))
def test_toml_matches_dataclass_defaults(rel):
    expected, _ = _tool.TARGETS[rel]
    with open(ROOT / rel, "rb") as f:
        table = tomllib.load(f)
    assert _build(type(expected), table) == expected

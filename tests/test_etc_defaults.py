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


def test_write_default_toml_help_and_unknown_arguments_write_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(_tool, "ROOT", tmp_path)
    with pytest.raises(SystemExit) as exit_:
        _tool.main(["--help"])
    assert exit_.value.code == 0 and "usage: " in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_:
        _tool.main(["etc/vehicles/icev.toml"])
    assert exit_.value.code == 2 and "unrecognized arguments" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_write_default_toml_writes_every_file_and_check_names_one_that_differs(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(_tool, "ROOT", tmp_path)
    assert _tool.main([]) == 0
    written = {str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file()}
    assert written == set(_tool.TARGETS) | set(_tool.DATA_FILES)
    assert _tool.main(["--check"]) == 0
    (tmp_path / "etc/energy.toml").write_text("# edited by hand\n")
    capsys.readouterr()
    assert _tool.main(["--check"]) == 1
    assert capsys.readouterr().out == "differs: etc/energy.toml\n"
    assert (tmp_path / "etc/energy.toml").read_text() == "# edited by hand\n"  # --check writes nothing


def test_the_checked_in_generated_files_are_what_the_tool_writes():
    assert _tool.differing(ROOT) == []

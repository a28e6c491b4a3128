"""etc/sim_server.toml and etc/simlink.toml map 1:1 onto the parameter dataclasses' defaults."""

from __future__ import annotations

import tomllib
from dataclasses import asdict
from pathlib import Path

import pytest

from vilrt.sim.params import SimLinkParams, SimServerParams

ETC = Path(__file__).resolve().parents[1] / "etc"


@pytest.mark.parametrize("name,cls", [("sim_server.toml", SimServerParams), ("simlink.toml", SimLinkParams)])
def test_toml_equals_dataclass_defaults(name, cls):
    with open(ETC / name, "rb") as f:
        assert tomllib.load(f) == asdict(cls())

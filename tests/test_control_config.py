"""etc/controllers.toml holds exactly the dataclass defaults, key for key."""

import dataclasses
import tomllib
from pathlib import Path

from vilrt.control.following_params import ControllersConfig

TOML = Path(__file__).resolve().parents[1] / "etc" / "controllers.toml"


def as_plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: as_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [as_plain(x) for x in obj]
    return obj


def test_toml_matches_dataclass_defaults_one_to_one():
    with TOML.open("rb") as f:
        data = tomllib.load(f)
    assert data == as_plain(ControllersConfig())


def test_paper_tables_in_defaults():
    cfg = ControllersConfig()
    assert (cfg.mpc_u.horizon_steps, cfg.mpc_u.q_a, cfg.mpc_u.headway_s) == (16, 2050.0, 1.3)
    assert (cfg.mpc_c.horizon_steps, cfg.mpc_c.q_a, cfg.mpc_c.headway_s, cfg.mpc_c.ref_gap_m) == (17, 4000.0, 0.0, 6.0)
    assert cfg.w99.cc8_mps2 == 3.5 and cfg.idm.s0_m == 10.0 and cfg.speed_limit.a_c_mps2 == -2.0

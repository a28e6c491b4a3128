"""The controller defaults are the paper's tables (etc/controllers.toml 1:1: tests/test_etc_defaults.py)."""

from vilrt.control.following_params import ControllersConfig


def test_paper_tables_in_defaults():
    cfg = ControllersConfig()
    assert (cfg.mpc_u.horizon_steps, cfg.mpc_u.q_a, cfg.mpc_u.headway_s) == (16, 2050.0, 1.3)
    assert (cfg.mpc_c.horizon_steps, cfg.mpc_c.q_a, cfg.mpc_c.headway_s, cfg.mpc_c.ref_gap_m) == (17, 4000.0, 0.0, 6.0)
    assert cfg.w99.cc8_mps2 == 3.5 and cfg.idm.s0_m == 10.0 and cfg.speed_limit.a_c_mps2 == -2.0

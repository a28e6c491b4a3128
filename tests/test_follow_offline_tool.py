"""tools/follow_offline.py: a controller on the lag model behind the modified drive-cycle PV, scored
over the paper's pass as tools/fidelity.py scores the bench."""

import numpy as np
import pytest

from tool_modules import load_tool

from vilrt.config import ETC_DIR_ENV, OVERRIDES_ENV
from vilrt.control.interface import Flag


@pytest.fixture(scope="module")
def tool():
    return load_tool("follow_offline")


def test_w99_follows_the_papers_us06_pass_without_collision(tool):
    trace, pass_m, start, (t_pv, s_pv, v_pv), lap = tool.follow("w99", "us06", "icev")
    s, v, gap = trace.arr("s"), trace.arr("v"), trace.arr("gap")
    assert pass_m == pytest.approx(6750.0, rel=0.03)  # the paper's pass of the modified US06 (docs/fidelity.md item 7)
    assert s[-1] == pytest.approx(pass_m, abs=2.0)  # stopped at the end of the pass
    assert trace.t[-1] == pytest.approx(560.0, rel=0.03)  # the paper's 560 s (Table, WIE ICEV)
    assert gap.min() > 1.0 and np.all(np.isfinite(gap))
    # the speed zones reach the loop: in the U-turns (track positions) the ego is at <= 7 m/s
    pos = (start + s) % lap
    in_uturn = ((pos > 1515) & (pos < 1610)) | (pos > 3130)
    assert in_uturn.any() and v[in_uturn].max() <= 7.0 + 0.1


def test_mpc_c_gets_the_pvs_plan_every_step_and_the_tool_prints_its_table(tool, capsys):
    trace, *_ = tool.follow("mpc_c", "us06", "ev")
    assert not any(c.flags & Flag.PLAN_STALE for c in trace.cmds)  # connected: the PV's exact plan
    assert tool.main(["--controller", "w99", "--cycle", "udds", "--trace", "100", "110"]) == 0
    out = capsys.readouterr().out
    assert "w99 behind the modified udds" in out and "1400-1600" in out and "PV v" in out


def test_set_overrides_reach_the_controllers_and_a_bad_one_is_refused(tool, capsys, monkeypatch):
    monkeypatch.setenv(ETC_DIR_ENV, "")  # recorded: the tool's use_runtime is undone at teardown
    monkeypatch.setenv(OVERRIDES_ENV, "")
    cfg = tool.controllers_config(["controllers.speed_limit.mpc_anticipation_s=1.375", "controllers.mpc_c.q_a=3000"])
    assert cfg.speed_limit.mpc_anticipation_s == 1.375 and cfg.mpc_c.q_a == 3000
    assert tool.controllers_config([]).speed_limit.mpc_anticipation_s == 0.0  # the paper's bound by default
    assert tool.main(["--set", "controllers.speed_limit.mpc_margin_mps=fast"]) == 2
    assert "controllers.toml: key 'speed_limit.mpc_margin_mps'" in capsys.readouterr().err
    for argv, says in ((["--set", "sim_server.sumo.num_cavs=3"], "only controllers.KEY=VALUE applies offline"),
                       (["--trace", "200", "100"], "FROM_M must be below TO_M")):
        with pytest.raises(SystemExit) as usage:     # accepted and ignored / silently empty before
            tool.main(argv)
        assert usage.value.code == 2 and says in capsys.readouterr().err

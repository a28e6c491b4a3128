"""tools/fidelity.py: cell selection and the paper | vilrt table with its issue-10 target verdicts
(the runs themselves are lock-step stacks, exercised by tests/test_stack.py)."""

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("fidelity", ROOT / "tools" / "fidelity.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod                         # its dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod


def test_only_picks_cells(tool):
    assert len(tool.parse_only(None)) == 24
    cells = tool.parse_only("us06:icev:wie,mpc-c,udds:ev")
    assert [c.name for c in cells] == ["us06-icev-wie", "us06-icev-mpc-c", "udds-ev-wie", "udds-ev-idm",
                                       "udds-ev-mpc-u", "udds-ev-mpc-c"]
    with pytest.raises(SystemExit):
        tool.parse_only("us07")


def _paper_score(tool, scenario, vehicle, ctl, energy_factor=1.0, headway_factor=1.0):
    travel, headway, mean_gap, max_gap, energy = tool.PAPER[(scenario, vehicle)][ctl]
    return tool.Score(travel, headway * headway_factor, mean_gap, max_gap, energy * energy_factor, 3, 3)


def test_table_meets_every_target_on_the_paper_numbers_and_names_each_miss(tool):
    exact = {c: _paper_score(tool, "us06", "icev", c) for c in tool.CONTROLLERS}
    assert "targets: all met" in tool.table("us06", "icev", exact)
    off = dict(exact, **{"mpc-c": _paper_score(tool, "us06", "icev", "mpc-c", 1.3, 1.4)})
    text = tool.table("us06", "icev", off)
    assert "mpc-c saving off by +20.4 pp" in text          # -32.0 % -> -11.6 %
    assert "mpc-c headway +40 %" in text
    assert "ranking MPC-C < MPC-U < WIE broken" in text

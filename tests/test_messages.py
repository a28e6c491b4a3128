"""The message module: every enum of a record in one place, decodable without CAN, control or
process code (the dashboard decodes the low level's mode and the planner's flags from it)."""

import subprocess
import sys

from vilrt.msgs.enums import PLAN_LEN, LowLevelMode, PlanFlag
from vilrt.msgs.topics import EGO, LOWLEVEL_STATUS, PLAN, SURROUNDINGS

HEAVY = ("can", "vilrt.processes", "vilrt.control", "vilrt.drivers", "vilrt.plant", "vilrt.sim")


def _imported_by(module: str) -> list[str]:
    code = (f"import sys, {module}; print(' '.join(sorted(m for m in sys.modules "
            f"if m.split('.')[0] == 'can' or m.startswith({HEAVY[1:]!r}))))")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()


def test_the_dashboard_and_the_message_module_import_no_can_control_or_process_code():
    assert _imported_by("vilrt.msgs.enums") == []
    assert _imported_by("vilrt.ops.dashboard") == []


def test_the_records_hold_plans_of_plan_len_samples():
    assert PLAN.dtype["plan_v_mps"].shape == (PLAN_LEN,) and SURROUNDINGS.dtype["plan_s_m"].shape == (PLAN_LEN,)


def test_the_dashboard_names_a_mode_and_flags_from_the_record_values():
    from vilrt.ops.dashboard.panels import _enum_name, flag_names

    assert _enum_name(LowLevelMode, int(LowLevelMode.ESTOP_STOP)) == "ESTOP_STOP"
    assert _enum_name(LowLevelMode, 9) == "9"  # an unknown value is shown, not raised
    assert flag_names(int(PlanFlag.NO_PV | PlanFlag.SOLVER_FAILED)) == "NO_PV|SOLVER_FAILED"
    assert LOWLEVEL_STATUS.dtype["mode"] == "u1" and "mode" not in EGO.dtype.names  # the estimate holds no command

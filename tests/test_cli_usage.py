"""Bad command-line input to `vilrt` subcommands: exit 2, the subcommand's own usage and one line
saying what was wrong, no traceback, nothing run (each input below would otherwise run: a soak, a
report without its laps table, an echo that prints nothing)."""

import pytest

from instance_helpers import vilrt


@pytest.mark.parametrize("args, usage, says", [
    (("soak", "--fault-interval", "-1", "--duration", "1m", "--fast"), "vilrt soak",
     "argument --fault-interval: expected seconds > 0, got '-1'"),
    (("soak", "--fault-interval", "0", "--duration", "1m", "--fast"), "vilrt soak", "expected seconds > 0"),
    (("report", "run.mcap", "--lap-m", "-5"), "vilrt report", "argument --lap-m: expected metres > 0, got '-5'"),
    (("report", "run.mcap", "--lap-m", "0"), "vilrt report", "argument --lap-m: expected metres > 0"),
    (("report", "run.mcap", "--lap-m", "nan"), "vilrt report", "argument --lap-m: expected metres > 0"),
    (("echo", "ego.state", "--count", "-1"), "vilrt echo", "argument --count: expected a whole number >= 1"),
    (("echo", "ego.state", "--count", "0"), "vilrt echo", "argument --count: expected a whole number >= 1"),
    (("start", "--duraton", "5"), "vilrt start", "unrecognized arguments: --duraton 5"),
    (("soak", "--duration", "1m", "--set", "x=1"), "vilrt soak", "unrecognized arguments: --set x=1"),
    (("status", "--bogus"), "vilrt status", "unrecognized arguments: --bogus"),
    (("calibrate", "fuel", "run.mcap", "--out", "e.toml", "--bogus"), "vilrt calibrate fuel",
     "unrecognized arguments: --bogus"),
], ids=["soak-interval-negative", "soak-interval-zero", "report-lap-negative", "report-lap-zero", "report-lap-nan",
        "echo-count-negative", "echo-count-zero", "start-misspelt-option", "soak-unknown-option",
        "status-unknown-option", "calibrate-unknown-option"])
def test_bad_arguments_are_the_subcommands_usage_error(args, usage, says, tmp_path):
    result = vilrt(*args, "--namespace", "nobody-runs-this") if args[0] in ("echo", "status") else vilrt(*args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert lines[0].startswith(f"usage: {usage} "), result.stderr
    assert lines[-1].startswith(f"{usage}: error: ") and says in lines[-1], result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""

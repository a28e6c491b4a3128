"""Bad command-line input to `vilrt` subcommands: exit 2, the subcommand's own usage and one line
saying what was wrong, no traceback, nothing run (each input below would otherwise run: a soak, a
report without its laps table, an echo that prints nothing)."""

from pathlib import Path

import pytest

from instance_helpers import vilrt

SMOKE = Path(__file__).resolve().parents[1] / "etc" / "campaigns" / "smoke.toml"


@pytest.mark.parametrize("args, usage, says", [
    (("soak", "--fault-interval", "-1", "--duration", "1m", "--fast"), "vilrt soak",
     "argument --fault-interval: expected seconds > 0 (90, 600s, 30m, 1h), got '-1'"),
    (("soak", "--duration", "nan", "--fast"), "vilrt soak", "argument --duration: expected seconds > 0"),
    (("soak", "--duration", "infs", "--fast"), "vilrt soak", "argument --duration: expected seconds > 0"),
    (("start", "--duration", "inf", "--fast"), "vilrt start", "argument --duration: expected seconds > 0"),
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
    (("start", "--fast", "--fused", "--workers", "2"), "vilrt start",
     "argument --workers: not allowed with argument --fused"),
], ids=["soak-interval-negative", "soak-duration-nan", "soak-duration-inf", "start-duration-inf", "soak-interval-zero", "report-lap-negative", "report-lap-zero", "report-lap-nan",
        "echo-count-negative", "echo-count-zero", "start-misspelt-option", "soak-unknown-option",
        "status-unknown-option", "calibrate-unknown-option", "start-fused-with-workers"])
def test_bad_arguments_are_the_subcommands_usage_error(args, usage, says, tmp_path):
    result = vilrt(*args, "--namespace", "nobody-runs-this") if args[0] in ("echo", "status") else vilrt(*args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert lines[0].startswith(f"usage: {usage} "), result.stderr
    assert lines[-1].startswith(f"{usage}: error: ") and says in lines[-1], result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""


@pytest.mark.parametrize("args, says", [
    (("campaign", "{smoke}", "--out", "/proc/nope"),
     "vilrt campaign: cannot write /proc/nope: no file can be created in /proc"),
    (("calibrate", "fuel", "{missing}", "--out", "/proc/nope/e.toml"),
     "vilrt: calibrate fuel: cannot write /proc/nope/e.toml: no file can be created in /proc"),
    (("calibrate", "fuel", "{missing}", "--out", "{dir}"), "cannot write {dir}: it is a directory"),
    (("soak", "--fast", "--duration", "1m", "--run-dir", "/proc/nope"), "vilrt: /proc/nope: No such file or directory"),
], ids=["campaign-out", "calibrate-out", "calibrate-out-is-a-directory", "soak-run-dir"])
def test_a_path_that_cannot_be_written_exits_2_naming_it_before_any_work(args, says, tmp_path):
    """Not exit 3, which says no instance runs; campaign and calibrate try their output first."""
    fill = {"{missing}": str(tmp_path / "missing.mcap"), "{dir}": str(tmp_path), "{smoke}": str(SMOKE)}
    args = tuple(fill.get(a, a) for a in args)
    result = vilrt(*args, "--jobs", "1") if args[0] == "campaign" else vilrt(*args)
    assert result.returncode == 2, result.stdout + result.stderr
    assert len(result.stderr.splitlines()) == 1 and says.replace("{dir}", str(tmp_path)) in result.stderr, result.stderr
    assert "Traceback" not in result.stderr and "runs" not in result.stdout


def test_no_instance_is_still_exit_3():
    for command in ("status", "topics", "estop"):
        result = vilrt(command, "--namespace", "nobody-runs-this")
        assert result.returncode == 3, result.stderr
        assert result.stderr == "vilrt: no running vilrt instance with namespace 'nobody-runs-this'\n"

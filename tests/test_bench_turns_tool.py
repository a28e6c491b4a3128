"""tools/bench_turns.py: its runtime run and its baseline measure what they say (not how fast)."""

from tool_modules import load_tool


def test_the_no_op_stack_takes_one_turn_per_process_and_period_and_the_ping_pong_completes(tmp_path):
    bench = load_tool("bench_turns")
    wall, turns = bench.runtime_turns(1.0, 3, str(tmp_path / "run"))
    assert wall > 0 and 3 * 100 <= turns <= 3 * 101 + 3  # 3 processes x 100 cycles (+ their first turns)
    assert bench.ping_pong_us(200) > 0  # both sides ran every hand-over (else it would hang or raise)

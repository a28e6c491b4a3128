"""Supervision: the supervisor, the process runner, fixed-rate loops and their clock, the e-stop latch and rules, the stack table."""

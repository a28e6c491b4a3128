"""Recordings: MCAP reading and writing, what a run was made of, the paper's metrics."""

"""The soak run: fault schedule, injection, reaction checks and summary."""

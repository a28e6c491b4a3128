"""Operator tools: the CLI, attaching to an instance, the terminal dashboard, the Foxglove scene."""

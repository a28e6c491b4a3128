"""vilrt: a Vehicle-in-the-Loop runtime (supervised fixed-rate processes over shm topics)."""

__version__ = "0.1.0"

"""Tracks built from a surveyed drive (``vilrt track survey``) and the track directories the stack
loads (``experiment.track``, ``vilrt start --track NAME``): `centreline` (RTK fixes -> closed centre
line), `zones` (curvature -> speed-limit zones), `track_dir` (the file format), `plot` (summary
PNG), `command` (the CLI)."""

"""Calibration from recorded drives (``vilrt calibrate pedals|fuel|battery RUN.mcap ...``):
`drive_data` (what a recording holds for each fit), `energy` (the OBD energy-model fits, shared with
``tools/calibrate_energy.py``), `coverage` (the speed-acceleration plane a drive covered, PNG),
`command` (the CLI). The pedal-map fit itself is `vilrt.control.calibration`."""

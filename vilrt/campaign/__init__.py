"""`vilrt campaign`: experiment plans (a base experiment, axes and seeds) run as many lock-step
runs, locally in a pool or as Ray tasks, resumable, scored against the paper's tables.

Modules, one job each: `run` (the command: plan -> runs -> report), `plan` (campaign files -> the run list), `keys` (a run's key: the hash
of its effective config), `execute` (one run in a worker: `vilrt start` or a ring run, retried
once), `local` / `ray_backend` (where runs execute), `progress` (the live display), `results`
(campaign.json), `paper` (the paper's tables and scoring), `tables` (tables.md), `figures`
(PNG figures), `ring` and `penetration` (the CAV penetration sweep of the SUMO ring).
"""

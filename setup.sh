#!/usr/bin/env bash
# Idempotent set-up: creates .venv (once) and (re)installs vilrt with its test extra
# whenever pyproject.toml or the compiled helper changed. Safe to run before every command.
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
stamp=.venv/.vilrt-installed
want=$(cat pyproject.toml vilrt/shm/_seqlock.c | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet -e '.[test]'
    echo "$want" > "$stamp"
fi

#!/usr/bin/env bash
# Idempotent set-up: creates .venv (once) and (re)installs vilrt with its test extra whenever
# pyproject.toml, constraints.txt, setup.py or the compiled helper changed. Safe to run before
# every command. Packages are pinned by constraints.txt; VILRT_UNPINNED=1 installs the newest
# versions pyproject.toml allows instead (then regenerate constraints.txt, see its header).
set -euo pipefail
cd "$(dirname "$0")"
if [ ! -x .venv/bin/python ]; then
    # PYTHON, else a static build of python3's version on PATH if there is one (tools/pick_python.py:
    # e.g. the distribution's over pyenv's shared-libpython build; what it found goes to stderr)
    PY=${PYTHON:-$(python3 tools/pick_python.py || echo python3)}
    echo "setup: creating .venv with $("$PY" --version) ($PY)" >&2
    if ! "$PY" -m venv .venv; then
        if [ -n "${PYTHON:-}" ] || [ "$PY" = python3 ]; then exit 1; fi  # nothing else to try
        echo "setup: $PY could not make the venv; making it with python3" >&2  # e.g. a distribution's venv package missing
        rm -rf .venv
        python3 -m venv .venv
    fi
fi
stamp=.venv/.vilrt-installed
pins=(-c constraints.txt)
if [ -n "${VILRT_UNPINNED:-}" ]; then pins=(--upgrade --upgrade-strategy eager); fi  # every dependency to its newest
want=$(cat pyproject.toml constraints.txt setup.py vilrt/shm/_seqlock.c | sha256sum | cut -d' ' -f1)${VILRT_UNPINNED:+-unpinned}
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "setup: installing vilrt and its dependencies into .venv (log: .venv/install.log)" >&2
    if ! { .venv/bin/python -m pip install --upgrade pip && .venv/bin/python -m pip install "${pins[@]}" -e '.[test]'; } \
            > .venv/install.log 2>&1; then
        tail -40 .venv/install.log >&2
        echo "setup: installation failed; full log in .venv/install.log" >&2
        exit 1
    fi
    echo "$want" > "$stamp"
fi

#!/usr/bin/env python3
"""The Python that `setup.sh` makes `.venv` with: a static build of `python3`'s version, if PATH has one.

    python3 tools/pick_python.py [--version 3.11]    # the chosen interpreter on stdout, every candidate on stderr

Every step of the stack is Python (the profile is flat: no one function carries it), so the
interpreter's own speed moves everything at once, and builds of one Python version differ:
distributions (Debian, Ubuntu, Fedora) and python.org's source defaults build a *static*
interpreter (libpython linked into the executable; the distributions with PGO and LTO as well),
while pyenv's and conda's default builds load a shared libpython (position-independent code and
calls through the PLT in the eval loop; pyenv's without PGO). On this project's 2-CPU VM Debian's
static 3.11.2 ran a pure-Python loop 1.4-1.6x faster (less under load) than pyenv's shared 3.11.7, the plant's step
1.4x, the fused lock-step stack 8-9 % (README, set-up). Timing the candidates at set-up was tried
and dropped: on this VM a one-second timing picked the slower build once in a few tries.

Candidates: every `python3` and `python3.X` on PATH, in PATH order (X: the version's minor, default
that of the first `python3` on PATH, the one constraints.txt pins packages for), each interpreter
once by its real path. Each is run with a probe: its version, whether it can make a venv and build
the C extension (`venv`, `ensurepip`, `Python.h`), and whether a libpython is mapped into it
(`/proc/self/maps`). The first static candidate wins, else the first candidate. Interpreters that
do not run, are of another version or cannot make the venv are skipped (said on stderr). Exit 1
when none qualifies.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys

PROBE = r"""
import importlib.util, json, os, sys, sysconfig
include = sysconfig.get_paths()["include"]
with open("/proc/self/maps") as maps:
    shared = any("libpython" in line for line in maps)
print(json.dumps({"version": "%d.%d" % sys.version_info[:2], "executable": os.path.realpath(sys.executable),
                  "ok": all(importlib.util.find_spec(m) for m in ("venv", "ensurepip"))
                        and os.path.exists(os.path.join(include, "Python.h")),
                  "static": not shared}))
"""


def candidates(version: str, path: str) -> list[str]:
    """`python3` and `python<version>` in every directory of `path`, in order, each file once (by its real path)."""
    found, seen = [], set()
    for directory in path.split(os.pathsep):
        for name in ("python3", f"python{version}"):
            exe = shutil.which(name, path=directory or os.curdir)
            if exe is not None and os.path.realpath(exe) not in seen:
                seen.add(os.path.realpath(exe))
                found.append(exe)
    return found


def probe(exe: str) -> dict | None:
    """What the probe says of `exe`, or None when it does not run."""
    try:
        out = subprocess.run([exe, "-c", PROBE], capture_output=True, text=True, timeout=60,
                             env={**os.environ, "PYTHONNOUSERSITE": "1"})
        return json.loads(out.stdout) if out.returncode == 0 else None
    except (OSError, subprocess.TimeoutExpired, json.JSONDecodeError):
        return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--version", help="the Python version, e.g. 3.11 (default: that of the first python3 on PATH)")
    args = ap.parse_args(argv)
    path = os.environ.get("PATH", os.defpath)
    version = args.version
    if version is None:
        first = shutil.which("python3", path=path)
        result = probe(first) if first is not None else None
        if result is None:
            print("pick_python: no python3 on PATH runs", file=sys.stderr)
            return 1
        version = result["version"]
    usable: dict[str, bool] = {}  # interpreter (the real path of its sys.executable) -> static, in PATH order
    for exe in candidates(version, path):
        result = probe(exe)
        if result is None:
            print(f"pick_python: {exe}: does not run, skipped", file=sys.stderr)
        elif result["version"] != version:
            print(f"pick_python: {exe}: Python {result['version']}, not {version}, skipped", file=sys.stderr)
        elif not result["ok"]:
            print(f"pick_python: {exe}: cannot make a venv or build extensions (venv, ensurepip, Python.h), skipped",
                  file=sys.stderr)
        else:
            usable.setdefault(result["executable"], result["static"])
    if not usable:
        print(f"pick_python: no Python {version} on PATH can make the venv", file=sys.stderr)
        return 1
    chosen = next((exe for exe, static in usable.items() if static), next(iter(usable)))
    for exe, static in usable.items():
        print(f"pick_python: {exe}: {'static' if static else 'shared libpython'}"
              f"{' <- chosen' if exe == chosen else ''}", file=sys.stderr)
    print(chosen)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

#!/usr/bin/env python3
"""The Python that `setup.sh` makes `.venv` with: the fastest build of one Python version on PATH.

    python3 tools/pick_python.py [--version 3.11]    # the chosen interpreter on stdout, every candidate on stderr

Every step of the stack is Python (the profile is flat: no one function to optimise carries it), so
the lock-step speed-up and the real-time CPU follow the interpreter's own speed, and builds of
one Python version differ a lot: a distribution's (Debian's and Ubuntu's python3 are built with
PGO and LTO, the interpreter linked statically) and one built with a plain `./configure` (pyenv's
default: no PGO, libpython shared). On this project's 2-CPU VM Debian's 3.11 runs a pure-Python loop
1.4-1.6x faster than pyenv's 3.11, the plant's step 1.4x, the fused lock-step stack 8-9 % (much of a
turn is C code, system calls and cold caches; README, set-up).

Candidates: every `python3` and `python3.X` on PATH (X: the version's minor, default the version
of the first `python3` on PATH, the one constraints.txt pins packages for). Each is run once with
a probe: its version, whether it can make a venv and build the C extension (`venv`, `ensurepip`,
`Python.h`), and the best of five timings of a fixed pure-Python loop (attribute access, calls,
float arithmetic, small dicts, as a loop body is); the candidates are probed in turn, twice, so a
change in the machine's load in between favours none. One interpreter reached by several names
(`python3`, `python3.11`, a symlink) counts once, as its real path. Interpreters that fail the
probe or are of another version are skipped (said on stderr). Exit 1 when none qualifies.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys

PROBE = r"""
import importlib.util, json, math, os, sys, sysconfig, time

class Body:
    __slots__ = ("s", "v", "a")

    def __init__(self):
        self.s, self.v, self.a = 0.0, 10.0, 0.0

    def step(self, dt, u):
        a = min(max(u, -3.0), 2.0) - 3e-4 * self.v * self.v
        self.v = max(self.v + a * dt, 0.0)
        self.s += self.v * dt
        self.a = a
        return {"s": self.s, "v": self.v}

def timing():
    body, t0 = Body(), time.perf_counter()
    for i in range(100000):
        if body.step(0.01, math.sin(i * 1e-3))["v"] < 0.0:
            raise AssertionError
    return time.perf_counter() - t0

include = sysconfig.get_paths()["include"]
ok = all(importlib.util.find_spec(m) for m in ("venv", "ensurepip")) and os.path.exists(os.path.join(include, "Python.h"))
print(json.dumps({"version": "%d.%d" % sys.version_info[:2], "executable": os.path.realpath(sys.executable), "ok": ok,
                  "seconds": min(timing() for _ in range(5)) if ok else None}))
"""


def candidates(version: str, path: str) -> list[str]:
    """`python3` and `python<version>` in every directory of `path`, each file once (by its real path)."""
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


def default_version(path: str) -> str | None:
    exe = shutil.which("python3", path=path)
    result = probe(exe) if exe is not None else None
    return result["version"] if result else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--version", help="the Python version, e.g. 3.11 (default: that of the first python3 on PATH)")
    args = ap.parse_args(argv)
    path = os.environ.get("PATH", os.defpath)
    version = args.version or default_version(path)
    if version is None:
        print("pick_python: no python3 on PATH runs", file=sys.stderr)
        return 1
    timed: dict[str, float] = {}  # interpreter (the real path of its sys.executable) -> seconds of the loop
    found = candidates(version, path)
    for round_ in range(2):
        for exe in found:
            result = probe(exe)
            if round_ == 0 and result is None:
                print(f"pick_python: {exe}: does not run, skipped", file=sys.stderr)
            elif round_ == 0 and result["version"] != version:
                print(f"pick_python: {exe}: Python {result['version']}, not {version}, skipped", file=sys.stderr)
            elif round_ == 0 and not result["ok"]:
                print(f"pick_python: {exe}: cannot make a venv or build extensions (venv, ensurepip, Python.h), skipped",
                      file=sys.stderr)
            elif result is not None and result["version"] == version and result["ok"]:
                timed[result["executable"]] = min(timed.get(result["executable"], math.inf), result["seconds"])
    if not timed:
        print(f"pick_python: no Python {version} on PATH can make the venv", file=sys.stderr)
        return 1
    best = min(timed, key=timed.__getitem__)
    for exe, seconds in sorted(timed.items(), key=lambda item: item[1]):
        print(f"pick_python: {exe}: {seconds * 1e3:.0f} ms, {seconds / timed[best]:.2f}x the fastest"
              f"{' <- chosen' if exe == best else ''}", file=sys.stderr)
    print(best)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

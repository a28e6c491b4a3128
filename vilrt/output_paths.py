"""Where a command is about to write, tried before its work starts: a bad output path is then a
one-line usage error up front, not a failure after a long run (or a file written nowhere).

    if problem := output_problem(args.out, directory=True):
        print(f"vilrt: {problem}", file=sys.stderr)
        return 2

The directory is created (with its parents) and a file is written in it and removed again: a
permission check alone would pass as root, where only trying the write tells (/proc, a read-only
mount).
"""

from __future__ import annotations

import tempfile
from pathlib import Path


def output_problem(path: Path | str, directory: bool = False) -> str | None:
    """Why nothing can be written at `path` (a file, or with `directory` a directory to write
    files into), or None when it can; the directory (a file's parent) is created if missing."""
    path = Path(path)
    into = path if directory else path.parent
    try:
        if not directory and path.is_dir():
            return f"cannot write {path}: it is a directory"
        into.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=into):
            pass
    except OSError as exc:
        failed = Path(exc.filename) if exc.filename else path
        where = f" ({failed})" if failed != path and path.is_relative_to(failed) else ""  # a parent it could not create
        return f"cannot write {path}: {exc.strerror or exc}{where}"
    return None

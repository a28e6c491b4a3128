"""Where a command is about to write, tried before its work starts: a bad output path is then a
one-line usage error up front, not a failure after a long run (or a file written nowhere).

    if problem := output_problem(args.out, directory=True):
        print(f"vilrt: {problem}", file=sys.stderr)
        return 2

Nothing is created: a file is made and removed again in the nearest directory that exists (the
writer creates the missing ones below it). Only trying tells: a permission check alone passes as
root, where /proc or a read-only mount still refuse the write.
"""

from __future__ import annotations

import tempfile
from pathlib import Path


def output_problem(path: Path | str, directory: bool = False) -> str | None:
    """Why nothing can be written at `path` (a file, or with `directory` a directory to write
    files into), or None when it can."""
    path = Path(path)
    existing = path if directory else path.parent
    try:
        if not directory and path.is_dir():
            return f"cannot write {path}: it is a directory"
        while not existing.exists():
            existing = existing.parent
        if not existing.is_dir():
            return f"cannot write {path}: {existing} is not a directory"
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as exc:
        return f"cannot write {path}: no file can be created in {existing} ({exc.strerror or exc})"
    return None

"""The local backend: a pool of N workers on this machine, each running one run (its own process
tree) at a time. Ctrl-C stops every running run cleanly and starts no other."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from vilrt.campaign.execute import RUNNING, Interrupted, execute
from vilrt.campaign.plan import RunSpec


def run_local(todo: list[tuple[RunSpec, str]], out: Path, jobs: int,
              started: Callable[[str], None]) -> Iterator[dict]:
    """Execute `todo` ((run, key) pairs) `jobs` at a time; yields each run's entry as it ends."""

    def one(run: RunSpec, key: str) -> dict:
        started(run.name)
        return execute(run, key, out)

    pool = ThreadPoolExecutor(max(1, jobs), thread_name_prefix="campaign")
    try:
        futures = [pool.submit(one, run, key) for run, key in todo]
        for future in as_completed(futures):
            try:
                yield future.result()
            except Interrupted:
                continue
    except BaseException:
        RUNNING.stop_all()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)

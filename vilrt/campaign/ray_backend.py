"""The Ray backend: each run is a Ray task (one CPU) on a Ray cluster, `--address` of an existing
one (tried by TCP first: `unreachable`) or, without it, a local Ray started for the campaign (no
dashboard) and shut down after it.
On a cluster, `--out` must be a directory every node sees (a shared file system).

A task that raises (its run's own failures are retried inside it, see `vilrt.campaign.execute`)
or whose worker is lost is submitted once more, then recorded as failed; the lost try stays in
the run's ``attempts`` (``exit`` None, ``lost``: Ray's error). A lost worker's run dies with it
(``PR_SET_PDEATHSIG``), so the try submitted again finds the run's namespace free. Ctrl-C cancels every
task: the cancelled worker stops its run cleanly (SIGTERM to the run's supervisor).
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator
from pathlib import Path

from vilrt.campaign.execute import ATTEMPTS, entry, execute
from vilrt.campaign.plan import RunSpec


REACH_TIMEOUT_S = 5.0  # for the TCP connection to a cluster's address, before `ray.init` (which waits unbounded)


def unreachable(address: str) -> str | None:
    """Why the Ray cluster at `address` ("host:port" of its GCS, or "ray://host:port" of its Ray
    Client server) cannot be reached by TCP, None when it can (other forms, e.g. "auto", are left
    to Ray)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not (host and port.isdigit()):
        return None
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=REACH_TIMEOUT_S).close()
    except OSError as exc:
        return f"cannot reach the Ray cluster at {address}: {exc.strerror or exc}"
    return None


def _init(address: str | None, jobs: int):
    try:
        import ray
    except ImportError:
        raise SystemExit("vilrt: the Ray backend needs Ray: pip install 'vilrt[ray]'") from None
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False,
                     object_store_memory=80 * 1024 * 1024, configure_logging=False)
    return ray


def run_ray(todo: list[tuple[RunSpec, str]], out: Path, jobs: int, address: str | None,
            started: Callable[[str], None]) -> Iterator[dict]:
    """Execute `todo` as Ray tasks; yields each run's entry as it ends."""
    ray = _init(address, jobs)
    owned = not address
    task = ray.remote(num_cpus=1, max_retries=0)(execute)
    pending: dict = {}
    lost: dict[str, list[dict]] = {}  # run name -> its tries whose task failed or whose worker was lost

    def submit(run: RunSpec, key: str, tries: int) -> None:
        ref = task.remote(run, key, out)
        pending[ref] = (run, key, tries)
        started(run.name)

    try:
        for run, key in todo:
            submit(run, key, 1)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            run, key, tries = pending.pop(done[0])
            try:
                result = ray.get(done[0])
            except (ray.exceptions.RayError, OSError) as exc:  # the task failed or its worker was lost
                lost.setdefault(run.name, []).append({"exit": None, "log": "", "lost": f"{type(exc).__name__}: {exc}"})
                if tries < ATTEMPTS:
                    submit(run, key, tries + 1)
                    continue
                yield entry(run, key, "failed", lost.pop(run.name), 0.0, log_tail=f"{type(exc).__name__}: {exc}")
                continue
            result["attempts"] = lost.pop(run.name, []) + result["attempts"]
            yield result
    except BaseException:
        for ref in pending:
            ray.cancel(ref)
        for ref in pending:
            try:
                ray.get(ref)
            except BaseException:  # noqa: BLE001 - cancelled: only waiting for the run to stop
                pass
        raise
    finally:
        if owned:
            ray.shutdown()

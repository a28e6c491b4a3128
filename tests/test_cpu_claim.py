"""Lock-step instances on one CPU each (`vilrt.core.cpu_claim`, `clock.lockstep_cpu`): claims
exclude each other, die with their holder, and a lock-step run's processes inherit the claim while
real time and `lockstep_cpu = "off"` keep every CPU."""

import os
import signal
import subprocess
import sys

import pytest

from demo_stack import enable
from instance_helpers import DEMO_CONFIG, child_env, vilrt, write_config
from vilrt.core.cpu_claim import CpuClaim, usable_cpus

ALLOWED = frozenset(os.sched_getaffinity(0))
needs_two_cpus = pytest.mark.skipif(len(ALLOWED) < 2, reason="one CPU: nothing to claim")


@pytest.fixture
def restore_affinity():
    yield
    os.sched_setaffinity(0, ALLOWED)


@needs_two_cpus
def test_usable_cpus_are_the_affinity_not_the_machine(restore_affinity):
    assert usable_cpus() == len(ALLOWED)
    os.sched_setaffinity(0, {min(ALLOWED)})  # as under `taskset -c N`: the campaign's default is 1 worker
    assert usable_cpus() == 1 and os.cpu_count() >= 2


@needs_two_cpus
def test_claims_take_different_cpus_until_none_is_free(tmp_path, restore_affinity):
    claims = []
    for _ in ALLOWED:  # as separate instances would: each starts from the whole allowed set
        claims.append(CpuClaim(tmp_path))
        assert os.sched_getaffinity(0) == set(claims[-1].cpus)  # pinned to its CPU
        os.sched_setaffinity(0, ALLOWED)
    cpus = [c.cpus[0] for c in claims]
    assert sorted(cpus) == sorted(ALLOWED)
    extra = CpuClaim(tmp_path)
    assert extra.cpus == () and os.sched_getaffinity(0) == ALLOWED  # none free: not pinned
    claims[0].release()
    assert CpuClaim(tmp_path).cpus == (cpus[0],)
    claims[0].release()  # twice: no error


@needs_two_cpus
def test_the_cpu_of_a_killed_holder_is_free_again(tmp_path, restore_affinity):
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pathlib import Path; "
                               "from vilrt.core.cpu_claim import CpuClaim; c = CpuClaim(Path(sys.argv[1])); "
                               "print(c.cpus[0], flush=True); time.sleep(60)", str(tmp_path)],
                              stdout=subprocess.PIPE, text=True)
    try:
        held = int(holder.stdout.readline())
        assert CpuClaim(tmp_path).cpus != (held,)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=10)
    os.sched_setaffinity(0, ALLOWED)
    again = [CpuClaim(tmp_path) for _ in ALLOWED]
    assert (held,) in [c.cpus for c in again]


def _probe(tmp_path, clock: str, lockstep_cpu: str = "auto") -> set[int]:
    """The CPUs a process of a demo instance may run on."""
    out = tmp_path / f"affinity-{clock}-{lockstep_cpu}"
    text = DEMO_CONFIG.replace('mode = "{clock}"', f'mode = "{{clock}}"\nlockstep_cpu = "{lockstep_cpu}"')
    config = write_config(tmp_path, text + enable("affinity_probe"), clock=clock)
    result = vilrt("start", "--config", str(config), "--namespace", f"cpuclaim-{os.getpid()}", "--no-dashboard",
                   "--duration", "3", "--run-dir", str(tmp_path / f"runs-{clock}-{lockstep_cpu}"),
                   env=child_env(VILRT_TEST_AFFINITY=str(out)))
    assert result.returncode == 0, result.stderr
    return {int(c) for c in out.read_text().split(",")}


@needs_two_cpus
def test_a_lockstep_instance_runs_on_one_cpu(tmp_path):
    cpus = _probe(tmp_path, "lockstep")
    assert len(cpus) == 1 and cpus <= ALLOWED
    log = next((tmp_path / "runs-lockstep-auto").glob("*/supervisor.log")).read_text()
    assert f"lock-step: the instance runs on CPU {cpus.pop()}" in log


@needs_two_cpus
def test_real_time_and_lockstep_cpu_off_keep_every_cpu(tmp_path):
    assert _probe(tmp_path, "realtime") == ALLOWED
    assert _probe(tmp_path, "lockstep", "off") == ALLOWED

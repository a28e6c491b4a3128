"""`vilrt clean`: a crashed instance's shared memory is removed, a running one's is left alone.

The tests name their namespace (`-n`) or only list (`--dry-run`): a clean of every namespace would
also remove the segments other tests of a parallel run create without a supervisor."""

import json
import os
import resource
import subprocess
import sys

import numpy as np
import posix_ipc
import pytest

from instance_helpers import attach, child_env, start, vilrt, wait_for, wait_running, write_config
from vilrt.core.estop import queue_name
from vilrt.core.estop import CommandQueue
from vilrt.core.stale import namespaces_present, remove, survey
from vilrt.shm.instance import InstanceRunning, is_held, manifest_path
from vilrt.shm.namespace import SHM_DIR, TopicSpec, record_dtype

HOLDER = """
import sys
from vilrt.shm.instance import InstanceLock
from vilrt.shm.namespace import Namespace, TopicSpec, record_dtype
ns = Namespace(sys.argv[1])
lock = InstanceLock(ns)
lock.acquire()
ns.create(TopicSpec("held.topic", record_dtype(("x", "<f8")), 64, "test", 0.0))
print("held", flush=True)
sys.stdin.read()  # holds the namespace until the test closes stdin
lock.release()
"""


def _queue_exists(ns) -> bool:
    try:
        posix_ipc.MessageQueue(queue_name(ns)).close()
        return True
    except posix_ipc.ExistentialError:
        return False


@pytest.fixture
def holder(ns):
    """A live process (not a full instance) that holds `ns` as a supervisor does, with one topic."""
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, ns.name], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    yield proc
    proc.stdin.close()
    proc.wait(timeout=30)


def test_a_killed_instance_is_listed_then_removed_with_its_command_queue(tmp_path, ns):
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    wait_running(inst)
    inst.close()
    proc.kill()  # the supervisor dies without cleaning up; its children follow it (parent-death signal)
    proc.wait()
    wait_for(lambda: not is_held(ns), what="the dead supervisor's lock to be free")
    left = ns.leftovers()
    assert any(p.endswith(".lock") for p in left) and any(p.endswith(".manifest") for p in left) and _queue_exists(ns)

    status = vilrt("status", "-n", ns.name)
    assert status.returncode == 3 and f"vilrt clean -n {ns.name}" in status.stderr

    listing = vilrt("clean", "--dry-run")
    assert listing.returncode == 0, listing.stderr
    row = next(line for line in listing.stdout.splitlines() if f" {ns.name} " in line)
    assert "stale" in row and "would remove" in row and f" {len(left) + 1} " in row  # and its command queue
    assert ns.leftovers() == left and _queue_exists(ns)  # a dry run removes nothing

    result = vilrt("clean", "-n", ns.name)
    assert result.returncode == 0, result.stderr
    assert "removed" in result.stdout and "removed 1 stale namespace(s)" in result.stdout
    assert ns.leftovers() == [] and not _queue_exists(ns)

    again = vilrt("clean", "-n", ns.name)
    assert again.returncode == 0 and "has no objects left" in again.stdout


def test_a_held_namespace_is_left_alone_and_refused_by_name(ns, holder):
    before = ns.leftovers()
    found = survey(ns.name)
    assert not found.stale and found.owner and len(found.paths) == len(before) >= 2 and found.tmpfs_bytes > 0
    with pytest.raises(InstanceRunning):
        remove(ns.name)

    result = vilrt("clean", "-n", ns.name)
    assert result.returncode == 1 and "is in use (a supervisor starting or stopping)" in result.stderr and "left alone" in result.stdout
    listing = vilrt("clean", "--dry-run")
    row = next(line for line in listing.stdout.splitlines() if f" {ns.name} " in line)
    assert "in use: a supervisor" in row and "left alone" in row
    assert ns.leftovers() == before
    reader = ns.reader(TopicSpec("held.topic", record_dtype(("x", "<f8")), 64, "test", 0.0))
    assert reader.latest() is None  # the holder's segment is still the one it created
    reader.close()


def test_a_namespace_whose_holder_exited_is_stale(ns, holder):
    holder.kill()
    holder.wait()
    found = survey(ns.name)
    assert found.stale and found.paths
    removed = remove(ns.name)
    assert sorted(removed) == sorted(found.paths) and ns.leftovers() == []


def test_a_namespace_that_left_only_its_command_queue_is_cleaned_by_name(ns):
    CommandQueue(ns)  # as a SIGKILLed instance's, once its shared memory went (an older campaign removed only that)
    found = survey(ns.name)
    assert found.stale and found.paths == () and found.queue and found.objects == 1
    result = vilrt("clean", "-n", ns.name)
    assert result.returncode == 0 and "removed 1 stale namespace(s)" in result.stdout, result.stdout
    assert not _queue_exists(ns)


def test_namespaces_are_read_from_segment_semaphore_and_queue_names(tmp_path):
    shm, mqueue = tmp_path / "shm", tmp_path / "mqueue"
    for d, names in ((shm, ("vilrt.run-1.ego.state", "vilrt.run-1.lock", "sem.vilrt.t42-0.go.plant",
                             "vilrt.b_2.manifest", "vilrt..odd", "sem.other.x", "unrelated", "vilrtx.y.z")),
                     (mqueue, ("vilrt.queue-only.cmd", "vilrt.run-1.cmd", "other.cmd"))):
        d.mkdir()
        for name in names:
            (d / name).write_bytes(np.zeros(8).tobytes())
    assert namespaces_present((str(shm), str(mqueue))) == ["b_2", "queue-only", "run-1", "t42-0"]
    assert namespaces_present((str(shm), str(tmp_path / "not-mounted"))) == ["b_2", "run-1", "t42-0"]


def test_a_start_whose_message_queue_limit_is_used_up_says_so_and_leaves_nothing(tmp_path, ns):
    """RLIMIT_MSGQUEUE (per user, what ~90 leaked command queues exhaust) below one queue's size."""
    def tiny_queue_limit():
        resource.setrlimit(resource.RLIMIT_MSGQUEUE, (1024, 1024))

    result = subprocess.run(
        [sys.executable, "-m", "vilrt.ops.cli", "start", "--config", str(write_config(tmp_path)), "--namespace",
         ns.name, "--no-dashboard", "--run-dir", str(tmp_path / "runs")],
        capture_output=True, text=True, env=child_env(), timeout=60, preexec_fn=tiny_queue_limit)
    assert result.returncode == 1, result.stderr
    assert "cannot create the command queue" in result.stderr and "vilrt clean" in result.stderr
    assert "Traceback" not in result.stderr
    assert ns.leftovers() == [] and not _queue_exists(ns)


BUS_NODE = """
import sys, can
bus = can.Bus(interface="vilrt_shm", channel="c0", namespace=sys.argv[1])
bus.send(can.Message(arbitration_id=0x123, data=b"\\x01", is_extended_id=False))
print("open", flush=True)
sys.stdin.read()
"""


def test_a_can_bus_without_an_instance_is_in_use_while_a_node_lives(ns):
    """python-can tools on a `vilrt_shm` channel hold no namespace lock: their live nodes keep it in use."""
    node = subprocess.Popen([sys.executable, "-c", BUS_NODE, ns.name], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, env=child_env())
    try:
        assert node.stdout.readline().strip() == "open"
        left = ns.leftovers()
        assert any(p.endswith("can.c0.dir") for p in left) and any(f"can.c0.{node.pid}-" in p for p in left)
        found = survey(ns.name)
        assert not found.stale and str(node.pid) in found.owner and "bus nodes" in found.owner
        result = vilrt("clean", "-n", ns.name)
        assert result.returncode == 1 and "in use (vilrt_shm bus nodes" in result.stderr
        assert ns.leftovers() == left
    finally:
        node.kill()  # the node dies without closing: its ring and the channel directory stay
        node.wait()
    assert survey(ns.name).stale and ns.leftovers() == left
    result = vilrt("clean", "-n", ns.name)
    assert result.returncode == 0 and "removed 1 stale namespace(s)" in result.stdout
    assert ns.leftovers() == []


def test_an_object_that_cannot_be_removed_is_named_by_clean_and_by_a_start(tmp_path, ns):
    """As another user's objects would be (here a directory, which unlink refuses even to root)."""
    spec = TopicSpec("odd.topic", record_dtype(("x", "<f8")), 64, "test", 0.0)
    ns.create(spec)
    blocker = f"{SHM_DIR}/{ns.prefix}odd"
    os.mkdir(blocker)
    try:
        result = vilrt("clean", "-n", ns.name)
        assert result.returncode == 1 and "not all removed" in result.stdout
        assert f"cannot remove {blocker} (Is a directory)" in result.stderr and "Traceback" not in result.stderr
        assert ns.leftovers() == [blocker]  # everything else is gone

        start = vilrt("start", "--config", str(write_config(tmp_path)), "--namespace", ns.name, "--no-dashboard",
                      "--run-dir", str(tmp_path / "runs"))
        assert start.returncode == 1 and f"cannot remove {blocker}" in start.stderr
        assert "Traceback" not in start.stderr and not is_held(ns)
    finally:
        os.rmdir(blocker)


@pytest.mark.parametrize("pid", ["not-a-pid", -1, 0, 2**80])
def test_a_manifest_with_a_damaged_pid_is_a_stale_instance_not_a_crash(ns, pid):
    with open(manifest_path(ns), "w") as fh:
        json.dump({"namespace": ns.name, "supervisor_pid": pid}, fh)
    status = vilrt("status", "-n", ns.name)
    assert status.returncode == 3 and "is not running" in status.stderr and "Traceback" not in status.stderr
    assert survey(ns.name).stale

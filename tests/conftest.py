"""Shared fixtures: a unique shared-memory namespace per test, removed afterwards (with its command queue)."""

import itertools
import os
import signal

import pytest

from vilrt.core import stale
from vilrt.shm.instance import InstanceRunning
from vilrt.shm.namespace import Namespace, StaleObjectError

_counter = itertools.count()

# Tests stop some children with SIGINT (Ctrl-C). A suite started in the background by a
# non-interactive shell (`cmd &`, nohup) inherits SIGINT ignored, and so would every child, which
# then never sees the Ctrl-C: give the children the default disposition whatever the launcher did.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def ns():
    """A fresh namespace; afterwards every object of it, the command queue of a supervisor the test
    killed too (leaked queues count against RLIMIT_MSGQUEUE: ~90 and `vilrt start` fails)."""
    namespace = Namespace(f"t{os.getpid()}-{next(_counter)}")
    yield namespace
    try:
        stale.remove(namespace.name)
    except InstanceRunning:  # something the test started still holds it: its objects at least
        namespace.remove_all()
    except StaleObjectError:  # one a test made unremovable on purpose: the test removes it
        pass


@pytest.fixture(scope="session")
def default_drive(tmp_path_factory):
    """The default bench stack (US06, MPC-U, ICEV) driven once per session for DEFAULT_DRIVE_S in
    lock-step, clean (exit 0, no e-stop): the US06 controller test's MPC-U case and the pedal and
    fuel calibrations from a drive all read this one run."""
    from stack_helpers import DEFAULT_DRIVE_S, run_stack

    namespace = Namespace(f"drive-{os.getpid()}")
    try:
        run = run_stack(tmp_path_factory.mktemp("default-drive"), namespace.name, DEFAULT_DRIVE_S)
    finally:
        namespace.remove_all()
    assert run.returncode == 0 and run.estops() == [], run.output[-3000:]
    return run

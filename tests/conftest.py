"""Shared fixtures: a unique shared-memory namespace per test, removed afterwards."""

import itertools
import os
import signal

import pytest

from vilrt.shm.namespace import Namespace

_counter = itertools.count()

# Tests stop some children with SIGINT (Ctrl-C). A suite started in the background by a
# non-interactive shell (`cmd &`, nohup) inherits SIGINT ignored, and so would every child, which
# then never sees the Ctrl-C: give the children the default disposition whatever the launcher did.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def ns():
    namespace = Namespace(f"t{os.getpid()}-{next(_counter)}")
    yield namespace
    namespace.remove_all()

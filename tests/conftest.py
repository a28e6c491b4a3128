"""Shared fixtures: a unique shared-memory namespace per test, removed afterwards."""

import itertools
import os

import pytest

from vilrt.shm.namespace import Namespace

_counter = itertools.count()


@pytest.fixture
def ns():
    namespace = Namespace(f"t{os.getpid()}-{next(_counter)}")
    yield namespace
    namespace.remove_all()

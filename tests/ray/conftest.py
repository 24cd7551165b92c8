"""Fixtures of the Ray tests: one loopback cluster for the module, stopped at its end."""

import os

import pytest

from cluster import DRIVER_ENV, running

# This process is a driver too (the Python package's tests); Ray reads this when imported.
os.environ.update(DRIVER_ENV)


@pytest.fixture(scope="module")
def cluster():
    yield from running()

"""Fixtures for every test: an OpenCL queue (PoCL on CI), and output
poisoning for every OpenCL call.  Helpers live in tests/helpers.py."""

from __future__ import annotations

import pytest

from clnormals.backends.opencl import buffers


@pytest.fixture(autouse=True)
def poison_outputs(monkeypatch):
    """Fill every output and scratch buffer with NaN before kernels write it."""
    monkeypatch.setattr(buffers, "POISON", True)


@pytest.fixture(scope="session")
def queue():
    from clnormals.backends.opencl import default_queue

    return default_queue()

"""Shared test settings: one intra-op torch thread for the whole session.

The tests use small tensors, where one thread is faster, and several torch threads on a shared 2-core machine spin
in OpenMP and make steps 10-20x slower.
"""
import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

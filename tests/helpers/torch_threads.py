"""One torch thread for tests that train or run policies: the machine's two cores are shared.
A folder's conftest.py imports ``one_torch_thread`` to apply it to its tests."""

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)

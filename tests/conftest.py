"""Suite-wide settings: one torch thread per test process (tiny ops are far slower with 2 threads on a
shared 2-core machine). Real processes started by tests set their own threads."""
from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)

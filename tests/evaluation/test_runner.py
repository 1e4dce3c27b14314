"""The evaluation runner's worker processes."""

from __future__ import annotations

import pytest

from sb3_corridor.evaluation.runner import WORKER_THREADS, worker_pool

pytestmark = pytest.mark.slow  # real SUMO / subprocesses (see tests/conftest.py)


def _torch_threads() -> int:
    import torch

    return torch.get_num_threads()


def test_workers_use_one_torch_thread_each(monkeypatch):
    # without the pool's initializer torch takes one thread per core in every worker
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    with worker_pool(2) as pool:
        threads = [pool.submit(_torch_threads).result() for _ in range(4)]
    assert threads == [WORKER_THREADS] * 4

"""``mavp.parallel``: worker processes keep to one BLAS / OpenMP thread, the parent keeps its own."""

from __future__ import annotations

import os

from mavp.parallel import one_thread_children, worker_pool


def _threads_env(_: int) -> tuple:
    return tuple(os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"))


def test_workers_start_with_one_thread_and_the_parent_is_restored(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with worker_pool(2) as pool:
        assert pool.map(_threads_env, range(2)) == [("1", "1", "1")] * 2
    assert os.environ["OMP_NUM_THREADS"] == "7" and "OPENBLAS_NUM_THREADS" not in os.environ


def test_the_environment_is_restored_after_an_error(monkeypatch):
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    try:
        with one_thread_children():
            assert os.environ["MKL_NUM_THREADS"] == "1"
            raise RuntimeError("boom")
    except RuntimeError:
        pass
    assert "MKL_NUM_THREADS" not in os.environ


def test_default_workers_is_one_per_core_at_most_two():
    from mavp.parallel import default_workers

    assert default_workers() == min(2, os.cpu_count() or 1)

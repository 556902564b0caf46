"""Worker processes that each keep to one core.

Every process pool in mavp (recording, dynamic masks, relabelling, rollouts, trainings) runs one
worker per core. NumPy's OpenBLAS starts a thread per core in each process by default, and its
threads busy-wait, so two workers on two cores would run four threads and each would do its
matrix products at half speed (docs/platform_notes.md, "Cores and threads"). The children read
the thread counts from the environment once, at start-up, so the pool sets them while it spawns
its workers.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from contextlib import contextmanager

# read by OpenBLAS (OPENBLAS_NUM_THREADS, else OMP_NUM_THREADS), MKL and OpenMP at start-up
_ONE_THREAD = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def default_workers() -> int:
    """Worker processes for a pool whose caller does not say: one per core, at most two. Every
    pool was sized and measured with two (two-core machines; each worker holds its own
    simulator, renderer, localiser or policy); pass a number to use more."""
    return min(2, os.cpu_count() or 1)


@contextmanager
def one_thread_children():
    """While inside, processes started by this one run their BLAS / OpenMP on one thread."""
    before = {k: os.environ.get(k) for k in _ONE_THREAD}
    os.environ.update({k: "1" for k in _ONE_THREAD})
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _start_worker(initializer, initargs: tuple) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


@contextmanager
def worker_pool(processes: int, initializer=None, initargs: tuple = (), exit_timeout_s: float = 60.0):
    """``with worker_pool(n) as pool``: a ``spawn`` pool of ``n`` workers with one BLAS / OpenMP
    thread each (torch's own thread count is still set by whoever trains: ``num_threads``).

    On leaving the block normally the workers finish and exit on their own (up to
    ``exit_timeout_s``); ``multiprocessing.Pool``'s own exit sends them SIGTERM, and a worker
    that had loaded pycolmap then printed glog's "*** Aborted ... SIGTERM" stack trace. On an
    error they are terminated at once. Workers ignore SIGINT: Ctrl-C reaches the whole process
    group, and only the parent acts on it (it terminates the pool), so no worker prints a
    KeyboardInterrupt traceback."""
    with one_thread_children():
        pool = mp.get_context("spawn").Pool(processes, initializer=_start_worker,
                                            initargs=(initializer, tuple(initargs)))
    try:
        yield pool
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    pool.close()
    deadline = time.monotonic() + exit_timeout_s
    for proc in list(getattr(pool, "_pool", ())):  # the worker processes (CPython's Pool keeps them here)
        proc.join(max(0.0, deadline - time.monotonic()))
    pool.terminate()  # only workers still running past the deadline get a signal
    pool.join()

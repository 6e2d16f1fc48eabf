"""Co-simulations in worker processes: the pool the sweep and the scenario tests share.

Workers are spawned (fresh interpreters: nothing of the parent's FMUs) with one BLAS thread
each, and ignore Ctrl-C and SIGTERM: the parent checks ``interrupts`` between results, and on a stop
cancels what has not started and kills the runs in progress (SIGKILL). pythonfmu FMUs hold the
interpreter lock, so processes, not threads.
"""
from __future__ import annotations

import os

from ..cosim import interrupts
from ..cosim.blas import THREAD_VARS as _BLAS_THREADS, one_thread_throughout


def _worker_start(parent: int) -> None:
    """A worker's first act: ended by the kernel when ``parent`` (the command's process)
    ends, even at once (``helper.die_with``), Ctrl-C ignored (``interrupts.ignore_in_worker``),
    and BLAS on one thread for its life, recorded before numpy loads
    (``blas.one_thread_throughout``)."""
    from ..cosim.helper import die_with
    die_with(parent)
    interrupts.ignore_in_worker()
    one_thread_throughout()


class Workers:
    """``workers`` spawned processes as a context manager: ``submit(fn, *args)`` gives a
    future. Leaving on an exception (a stop request, a fault) cancels what has not started
    and ends the runs in progress, so that no worker outlives it; leaving normally waits
    for the work submitted. BLAS is on one thread in each (the workers already fill the
    cores), set in the environment while the pool lives, since it starts its processes on
    demand."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool = None
        self._saved: dict = {}

    def __enter__(self) -> "Workers":
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        self._saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
        os.environ.update({k: "1" for k in _BLAS_THREADS})
        self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_worker_start, initargs=(os.getpid(),))
        return self

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is not None:
                self._end_now()
        finally:
            for k, v in self._saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        if exc_type is None:
            self.pool.shutdown(wait=True)

    def _end_now(self) -> None:
        # the runs in progress: their processes, taken before shutdown forgets them, are
        # ended and waited for
        procs = list((getattr(self.pool, "_processes", None) or {}).values())
        self.pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.kill()          # SIGKILL: a worker ignores SIGTERM (``interrupts.ignore_in_worker``)
        for proc in procs:
            proc.join()


def run_in_pool(tasks, workers: int, finish, died) -> None:
    """Run ``fn(*args)`` for every ``(tag, fn, args)`` of ``tasks`` in ``workers``
    processes (``Workers``); ``finish(tag, result)`` as each completes, with ``died(tag,
    exc)`` as the result of a task whose worker process died (a crashing FMU)."""
    from concurrent.futures import FIRST_COMPLETED, wait
    with Workers(workers) as pool:
        futures = {pool.submit(fn, *args): tag for tag, fn, args in tasks}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for fut in done:
                tag = futures[fut]
                try:
                    result = fut.result()
                except Exception as exc:       # the worker process died
                    result = died(tag, exc)
                finish(tag, result)
            interrupts.check()

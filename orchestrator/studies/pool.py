"""Co-simulations in worker processes: the pool the sweep and the scenario tests share.

Workers are spawned (fresh interpreters: nothing of the parent's FMUs) with one BLAS thread
each, and ignore Ctrl-C: the parent checks ``interrupts`` between results, and on a stop
cancels what has not started and terminates the runs in progress. pythonfmu FMUs hold the
interpreter lock, so processes, not threads.
"""
from __future__ import annotations

import os

from ..cosim import interrupts
from ..cosim.blas import THREAD_VARS as _BLAS_THREADS, one_thread_throughout


def _worker_start() -> None:
    """A worker's first act: Ctrl-C ignored (``interrupts.ignore_in_worker``), and BLAS on
    one thread for its life, recorded before numpy loads (``blas.one_thread_throughout``)."""
    interrupts.ignore_in_worker()
    one_thread_throughout()


def run_in_pool(tasks, workers: int, finish, died) -> None:
    """Run ``fn(*args)`` for every ``(tag, fn, args)`` of ``tasks`` in ``workers``
    processes; ``finish(tag, result)`` as each completes, with ``died(tag, exc)`` as the
    result of a task whose worker process died (a crashing FMU)."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    ctx = multiprocessing.get_context("spawn")
    # one BLAS thread per worker (the workers already fill the cores); kept while the pool
    # lives, since it starts its processes on demand
    saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
    os.environ.update({k: "1" for k in _BLAS_THREADS})
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_start)
    try:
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
    except BaseException:
        # the runs in progress: their processes, taken before shutdown forgets them, are
        # ended and waited for, so no worker outlives the stop
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
                proc.join()
        raise
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    pool.shutdown(wait=True)

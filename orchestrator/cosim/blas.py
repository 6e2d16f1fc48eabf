"""The environment variables that set a BLAS library's thread count (OpenBLAS's, MKL's,
an OpenMP build's), each read once, when the library loads: set them before numpy is
imported, in the process or for the processes it starts.

``one_thread_throughout`` sets them to 1 (where the environment does not set them) for a
process that has loaded no BLAS yet, and records whether every BLAS it will load then runs
on one thread for its whole life (``on_one_thread``): the command line's process, and the
helper forked from it, where a caller's limits on a block of work are then not needed."""
import os
import sys

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_LOADERS = ("numpy", "scipy")          # the packages that bring a BLAS library with them
_ONE_THREAD = [False]


def one_thread_throughout() -> bool:
    """Each of ``THREAD_VARS`` set to 1 unless the environment sets it; True (and
    ``on_one_thread`` from then on) when all are 1 and no BLAS was loaded before the first
    such call, so that every one loaded since read 1 at its load."""
    for name in THREAD_VARS:
        os.environ.setdefault(name, "1")
    ones = all(os.environ[name] == "1" for name in THREAD_VARS)
    _ONE_THREAD[0] = ones and (_ONE_THREAD[0] or not any(m in sys.modules for m in _LOADERS))
    return _ONE_THREAD[0]


def on_one_thread() -> bool:
    """Whether ``one_thread_throughout`` held in this process (or the one it was forked
    from): every BLAS library here runs on one thread."""
    return _ONE_THREAD[0]

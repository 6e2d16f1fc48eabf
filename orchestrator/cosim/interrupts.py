"""Ctrl-C and SIGTERM as a request, acted on at safe points.

A signal handler that raises runs at the next Python bytecode, which may be inside an FMU's
Python code called from pythonfmu's C++ side: an exception there corrupts the interpreter.
So the command line installs ``install()``: a signal only sets ``requested``; the stepping
loop (``algorithm.Stepper``) and the sweep's waiting loop check it between FMI calls and
raise KeyboardInterrupt there, in the master's own code. A second signal exits at once
(status 130) without writing more; one within ``SAME_REQUEST_S`` of the first is the same
request (``timeout -s INT`` and a terminal signal both the command and its process group,
so one stop can arrive twice at once).
"""
from __future__ import annotations

import os
import signal
import time
from contextlib import contextmanager

SAME_REQUEST_S = 0.5          # s: a signal this soon after the first is the same request
requested = False
_first_at = None              # monotonic time (s) of the first signal


def _handler(signum, frame):
    global requested, _first_at
    now = time.monotonic()
    if requested:
        if _first_at is not None and now - _first_at < SAME_REQUEST_S:
            return
        os._exit(130)
    requested, _first_at = True, now


def install() -> dict:
    """Install the handlers; returns the previous ones for ``restore``."""
    global requested, _first_at
    requested, _first_at = False, None
    return {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def restore(previous: dict) -> None:
    global requested, _first_at
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    requested, _first_at = False, None


def check() -> None:
    """Raise KeyboardInterrupt if a signal asked to stop."""
    if requested:
        raise KeyboardInterrupt


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) during a run started from Python (the API, a pytest session) that
    ``guarded`` handled: raised once the run is summarised, so a script or a test session
    stops as Python's own Ctrl-C would stop it; ``result`` is the run as recorded."""

    def __init__(self, result):
        super().__init__("interrupted: the run as recorded is this exception's result")
        self.result = result


@contextmanager
def guarded():
    """``install``'s handlers for a run started from Python's main thread where Python's own
    handler is in place (the command line installs ``install``'s for all its work, a pool's
    worker ignores Ctrl-C, a user's handler is the user's): Python's own handler raises
    at the next bytecode, which may be inside an FMU's Python code called from pythonfmu's
    C++ side (a failed run, or a crashed host). Yields whether it installed them: the
    caller then raises ``Interrupted`` for a run they stopped."""
    import threading
    # only Python's own raising handler is replaced: not ours (the command line's), not one
    # that ignores Ctrl-C (a pool's worker: its parent decides), not a handler of the user's
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler \
            or threading.current_thread() is not threading.main_thread():
        yield False
        return
    previous = install()
    try:
        yield True
    finally:
        restore(previous)


def ignore_in_worker() -> None:
    """Pool-worker initializer: the parent decides when a sweep stops, and ends its workers
    with SIGKILL. SIGTERM is ignored as Ctrl-C is: ``timeout`` and a CI runner's cancel send
    it to the whole process group, and a worker it ended was a run that "died" (an error in
    the report) where the parent, stopping, reports it as not run."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


@contextmanager
def held():
    """A request already acted on, held while what was recorded is summarised (the schedule
    probes and the theory step the algorithm too, and would stop on it); kept afterwards,
    so the caller still sees it. A new signal in the meantime is kept as well."""
    global requested
    saved, requested = requested, False
    try:
        yield
    finally:
        requested = requested or saved

"""Crash isolation (``run --isolate``, ``paper --isolate``): each co-simulation in a child process.

An FMU that crashes in native code (SIGSEGV, SIGABRT) takes its process with it. With
``simulate_isolated`` the co-simulation happens in a child process, ``python -m
orchestrator.isolate`` (a fresh interpreter: nothing of the parent's FMU libraries, threads
or ``__main__`` is inherited or imported again). The scenario goes to it pickled on stdin.
The child opens the system on the FMUs the parent opened (built already) and runs the
stepping loop, nothing more. It records into a file the parent made and passed down
(``cosim.rows_file``: an anonymous memfd), so every row is in the parent's reach the moment
the loop writes it, without a message or a Python call per row, and stays there if the
child dies. The child's one message, on a pipe, is how the run ended: the ``cosim.run.Run``
without its signals.

Meanwhile the parent, which would only wait, works out what the summary needs beside the
rows: the linear analysis and the continuous references (``pipo.ahead.Ahead``, its jobs
done here). Then it summarises the run from the rows as ``api.simulate`` does
(``pipo.study.summarized``): the result is the direct run's, key for key and bit for bit.

When the child dies without its message, the run is summarised from the rows it wrote:
``status = "crashed"``, ``signal`` (e.g. "SIGSEGV"), ``error`` naming the signal and the
last simulated time recorded, and the same analysis as for a failed run. Ctrl-C or SIGTERM
in the parent is passed on to the child as SIGTERM, which the child treats as the usual
interrupt request; a child that does not stop within ``GRACE_S`` is killed (its rows stay).
Without ``--isolate`` none of this runs: ``api.simulate`` is called directly.
"""
from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import tempfile
import time as _time
from dataclasses import replace
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from .cosim import interrupts
from .cosim.errors import InputError, PipoError, SimulationError
from .cosim.rows_file import RowsFile, read_rows, rows_written
from .cosim.run import Run
from .cosim.timing import phase

GRACE_S = 10.0                   # after an interrupt is passed on, the child's time to stop
POLL_S = 0.05                    # the parent's look at the child (and its progress)


# ------------------------------------------------------------------ the child
def _child(conn, scn, rows_fd: int) -> None:
    """Run, send the outcome, and leave without the interpreter's teardown (everything is
    freed and removed already; native exit handlers cannot alter the result)."""
    interrupts.install()
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the parent decides; it passes SIGTERM on
    from .api import System
    from .cosim.run import run
    try:
        with System(scn, build=False) as system:    # the parent's FMUs, built and checked
            done = run(system, storage=RowsFile(rows_fd))
        outcome = ("ran", replace(done, signals=None))
    except InputError as exc:
        outcome = ("input", exc.problems, exc.where)
    except PipoError as exc:
        outcome = ("failed", str(exc))
    except KeyboardInterrupt:       # before the loop: nothing ran
        outcome = ("interrupted",)
    except BaseException as exc:    # a bug: reported by the parent as an internal error
        outcome = ("bug", f"{type(exc).__name__}: {exc}")
    try:
        conn.send_bytes(pickle.dumps(outcome))
        conn.close()
    except OSError:                 # the parent is gone (or stopped reading): nobody to tell
        pass
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _main(argv) -> None:
    """``python -m orchestrator.isolate FD ROWS_FD``: the scenario arrives pickled on stdin;
    the rows go to the file ROWS_FD, the outcome through the pipe FD."""
    conn = Connection(int(argv[0]), readable=False)
    scn = pickle.load(sys.stdin.buffer)
    _child(conn, scn, int(argv[1]))


# ------------------------------------------------------------------ the parent
def simulate_isolated(scn, progress=None, build=True, theory=True, system=None, warn=None):
    """``api.simulate(scn, progress, build, theory=theory)`` with the co-simulation in a
    child process, and the same Result (or ``AnalysisError``); a native crash gives
    ``status = "crashed"`` with every output row recorded before it. ``system``: the scenario already open here (else
    opened, its FMUs built if ``build``, and closed); ``warn(theory)``: called with the
    linear analysis as soon as this process has it, while the child starts (``run
    --isolate`` prints the verdict's warnings then). In a command's timing (``cosim.timing``)
    the child's run is the loop, less what this process does meanwhile: the theory and
    the references, counted as theirs."""
    from .api import System
    own = system is None
    if own:
        system = System(scn, build=build)
    try:
        return _isolated(scn, system, progress, theory, warn)
    finally:
        if own:
            system.close()


def _isolated(scn, system, progress, theory, warn):
    from .pipo.study import AnalysisError, summarized
    wall0 = _time.perf_counter()
    rows_fd = _rows_file()
    try:
        proc, recv = _start(scn, rows_fd)
        try:
            with phase("loop"):         # the child's run, and what this process does meanwhile
                ahead = _ahead(system, theory)
                if warn is not None:
                    warn(ahead.theory() if theory is True else theory)
                outcome, interrupted = _wait(recv, proc, rows_fd, progress and _ticks_to_fraction(progress, system))
        except BaseException:           # the caller stops (KeyboardInterrupt outside the CLI): so does the child
            proc.terminate()
            raise
        finally:
            recv.close()                # a child still writing gets EPIPE, cleans up and ends
            _reap(proc)
        run, extra = _run_of(system, outcome, interrupted, proc.returncode, rows_fd, wall0)
    finally:
        os.close(rows_fd)
    with interrupts.held():
        try:
            result = summarized(system, run, theory=theory, ahead=ahead)
        except AnalysisError as exc:        # a crash's facts kept with a failed analysis too
            exc.result.summary.update(extra)
            raise
    result.summary.update(extra)
    return result


def _rows_file() -> int:
    """A new, empty file for the child's rows (an anonymous memfd where the system has
    them, else an unlinked temporary file): its descriptor, not inherited by other children."""
    if hasattr(os, "memfd_create"):
        return os.memfd_create("pipo-cosim-rows", os.MFD_CLOEXEC)
    with tempfile.TemporaryFile() as fh:
        return os.dup(fh.fileno())


def _start(scn, rows_fd: int):
    """Start ``python -m orchestrator.isolate``: (process, the pipe's reading end).
    A subprocess rather than multiprocessing: nothing of the caller's ``__main__`` is
    imported again in the child, whatever the caller is (a script, stdin, pytest)."""
    root = str(Path(__file__).resolve().parent.parent)
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
    r, w = os.pipe()
    try:
        proc = subprocess.Popen([sys.executable, "-m", "orchestrator.isolate", str(w), str(rows_fd)],
                                stdin=subprocess.PIPE, pass_fds=(w, rows_fd), env=dict(os.environ, PYTHONPATH=path))
    except BaseException:
        os.close(r)
        raise
    finally:
        os.close(w)
    try:
        with proc.stdin:
            proc.stdin.write(pickle.dumps(scn))
    except BrokenPipeError:         # the child is gone already: its exit status tells
        pass
    return proc, Connection(r, writable=False)


class _Done:
    """A job of ``_Here``: done already."""

    def __init__(self, fn, args):
        try:
            self.value, self.failed = fn(*args), None
        except Exception as exc:    # asked again where it is needed, which then says why
            self.value, self.failed = None, exc

    def result(self):
        from .cosim.helper import HelperFailed
        if self.failed is not None:
            raise HelperFailed(f"{type(self.failed).__name__}: {self.failed}")
        return self.value

    def ready(self) -> bool:
        return True

    def cancel(self) -> None:
        pass


class _Here:
    """The helper ``Ahead`` asks while the child runs: this process, each job at once."""

    def submit(self, fn, *args) -> _Done:
        with phase("reference"):    # the theory's own phase inside it counts as theory
            return _Done(fn, args)


def _ahead(system, theory):
    from .pipo.ahead import Ahead
    return Ahead(system, _Here(), theory=theory is True)


def _ticks_to_fraction(progress, system):
    """``progress(fraction)`` as ``progress(count, last tick)`` of the child's rows."""
    def at(count: int, tick) -> None:
        if tick is not None:
            progress(min(1.0, tick / system.stop))
        elif count:                 # ticks past 64 bits are not in the file: rows for time
            progress(min(1.0, count / max(1, len(system.record_ticks))))
    return at


def _wait(recv, proc, rows_fd: int, progress) -> tuple:
    """(the child's outcome or None, whether an interrupt was passed on to it), once its
    pipe closes (or it is gone and the pipe drained); ``progress(count, tick)`` from its
    rows (``rows_file.rows_written``)."""
    outcome, passed_on = None, None
    while True:
        if interrupts.requested and passed_on is None:
            proc.terminate()
            passed_on = _time.monotonic()
        if passed_on is not None and _time.monotonic() - passed_on > GRACE_S:
            proc.kill()
        gone = proc.poll() is not None          # checked before the poll: nothing is missed
        try:
            if recv.poll(POLL_S):
                outcome = pickle.loads(recv.recv_bytes())
            elif gone:                          # dead, and its pipe held open by another process
                break
        except (EOFError, OSError):             # closed (OSError: mid-message, the child killed)
            break
        if progress is not None:
            progress(*rows_written(rows_fd))
    return outcome, passed_on is not None


def _reap(proc) -> None:
    """Wait for the child; end it if it outlives its pipe."""
    try:
        proc.wait(GRACE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _run_of(system, outcome, interrupted: bool, exitcode, rows_fd: int, wall0: float) -> tuple:
    """(Run, extra summary entries) of the child's run from its rows and its outcome (or
    the error it reported, raised here)."""
    ticks, data = read_rows(rows_fd)
    labels = [r[0] for r in system.record]
    started = data is not None
    if data is None:
        data = np.empty((0, len(labels)))
    kind, *rest = outcome or ("gone",)
    if kind == "ran":
        run = rest[0]
        return replace(run, signals=_columns(labels, data[:len(run.time)])), {}
    if kind == "input":
        raise InputError(*rest)
    if kind == "failed":
        raise SimulationError(rest[0])
    if kind == "bug":
        raise RuntimeError(f"in the isolated run: {rest[0]}")
    # no outcome: the rows of the record ticks it reached (a crash adds no row of its own)
    t = system.tb.seconds_of(ticks if ticks is not None else system.record_ticks[:len(data)])
    steps, wall = {n: None for n in system.names}, _time.perf_counter() - wall0
    if kind == "interrupted" or interrupted:
        return Run(t, _columns(labels, data), steps, "interrupted", "interrupted by the user", wall), {}
    if not started and exitcode and exitcode > 0:
        raise SimulationError(f"the isolated run's process ended with exit status {exitcode} before the run "
                              f"started (its error is above)")
    name, words = describe_exit(exitcode)
    error = f"the co-simulation process died of {words} {_reached(t)}"
    return Run(t, _columns(labels, data), steps, "crashed", error, wall), {"signal": name, "exit_code": exitcode}


def _columns(labels, data) -> dict:
    return {label: data[:, j] for j, label in enumerate(labels)}


# ------------------------------------------------------------------ a crash
def describe_exit(exitcode) -> tuple:
    """(signal name or None, words) for a child's exit code (negative: killed by a signal)."""
    if exitcode is not None and exitcode < 0:
        try:
            sig = signal.Signals(-exitcode)
        except ValueError:
            return f"signal {-exitcode}", f"signal {-exitcode}"
        return sig.name, f"{sig.name} ({signal.strsignal(sig) or sig.name})"
    return None, f"exit status {exitcode}"


def _reached(t) -> str:
    if not len(t):
        return "before the first output row (nothing recorded)"
    return f"after t = {t[-1]:.9g} s (the last output row recorded; {len(t)} rows kept)"


if __name__ == "__main__":
    _main(sys.argv[1:])

"""A helper process: the command's side work done on another core while the loop steps.

A command starts a ``Helper`` once its system is open and before any FMU is instantiated:
a forked child that runs the work it is given, in the order given, while the parent
co-simulates (``run``) or draws (``frequency``). ``submit(fn, *args)`` hands it ``fn(*args)`` (pickled through a pipe) and
returns a ``Job`` at once; ``Job.ready()`` says without waiting whether its result is in,
``Job.result()`` waits for it. Objects named in ``Helper.start(shared=...)`` are not
pickled: the child has them already, as they were at the fork (a ``submit`` argument that
*is* one of them is sent as its index). Large numpy arrays, both ways, go through memory
the two processes share (``shared_arrays``), not the pipe: one that came from the other
process is handed back as a read-only view of the same memory, so it must not be changed
until the work on it is done. A ``run`` gives it the linear analysis and the
continuous reference before the loop and the plot after it.

The child holds no FMU's state and calls no FMU (none is instantiated when it is forked);
it ignores Ctrl-C and SIGTERM (the parent decides when a command stops), and ends by
``os._exit``, running no exit handler of the parent's; the kernel ends it when the parent
ends, and ``close`` ends it whatever it is doing. It reads its work and writes its results
on threads of its own, so neither process waits for the other's pipe. Nothing is lost when
it fails: ``Job.result()`` raises ``HelperFailed`` (when the work could not be sent, when
``fn`` raised, when the child died, or when no result comes within ``TIMEOUT_S``) and the
caller does the work in its own process. Forking is safe only where no other thread may
hold a lock the child would need, so there is no child (``Helper.start`` returns None) in
a process running other Python threads, off Linux (macOS's system libraries are not safe
to use after a fork), with a single usable core, or with ``PIPO_COSIM_NO_HELPER`` (or the
older ``PIPO_COSIM_NO_DRAWER``) set.
"""
from __future__ import annotations

import os
import pickle
import queue
import select
import signal
import struct
import sys
import threading

from . import interrupts

TIMEOUT_S = 120.0         # for a result, from the moment the parent waits for it
WAIT_SLICE_S = 0.1        # s: how often a wait for a result looks for a stop (``interrupts``)
_FRAME = struct.Struct("<Q")
_JOB, _CANCEL = b"J", b"C"     # the first byte of a frame to the child: work (a pickle follows), a cancellation
_SKIPPED = pickle.dumps((False, "cancelled"), protocol=pickle.HIGHEST_PROTOCOL)


class HelperFailed(Exception):
    """The helper process did not return a result (it died, or ``fn`` raised)."""


class _Shared:
    """Stands in a pickled job for the fork-inherited object ``Helper.shared[index]``."""

    def __init__(self, index: int):
        self.index = index


def call(target: str, *args):
    """A job: ``module:function`` imported and called with ``args`` (work named by a
    string: the parent need not import the module to hand it over)."""
    import importlib
    module, _, name = target.partition(":")
    if not name:
        raise ValueError(f"{target!r} names no function: expected 'module:function'")
    return getattr(importlib.import_module(module), name)(*args)


class Job:
    """One piece of submitted work; ``result()`` once."""

    def __init__(self, helper: "Helper", number: int, error: str | None = None):
        self._helper, self.number, self._error = helper, number, error

    def ready(self) -> bool:
        """Whether ``result()`` would return (or raise) without waiting."""
        return self._error is not None or self._helper._ready(self.number)

    def result(self):
        """What ``fn`` returned; raises ``HelperFailed`` if it raised, could not be sent,
        was cancelled or already taken, or the child died or gave nothing in ``TIMEOUT_S``."""
        if self._error is not None:
            raise HelperFailed(self._error)
        self._error = "its result was already taken"
        ok, value = self._helper._take(self.number)
        if not ok:
            raise HelperFailed(value)
        return value

    def cancel(self) -> None:
        """The result will not be asked for: the child skips the work if it has not started
        it (the jobs after it come sooner)."""
        if self._error is None:
            self._error = "it was cancelled"
            self._helper._cancel(self.number)


PIPE_BYTES = 1 << 20      # the work pipe's buffer (Linux's limit for any user): a job this big is sent without waiting


def _widen(fd: int) -> None:
    """Give the pipe of ``fd`` a ``PIPE_BYTES`` buffer where Linux allows (64 KiB otherwise):
    the parent's write of a job then waits for the child only beyond that size, not on
    every 64 KiB while the child's reader thread waits for its interpreter lock."""
    try:
        import fcntl
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    except OSError:
        pass


class Helper:
    def __init__(self, pid: int, to_child: int, from_child: int, shared: tuple, regions=None):
        self.pid = pid
        self.shared = shared
        self._regions = regions      # shared_arrays.Regions, or None: every array in the pickle
        self._to_child = to_child
        self._from_child = from_child
        self._sent = 0               # jobs sent, numbered from 0
        self._results: dict = {}     # job number -> (ok, value), read and not yet taken
        self._cancelled: set = set()
        self._buffer = bytearray()
        self._received = 0
        self._error = None           # why no further result will come

    @classmethod
    def start(cls, shared=()) -> "Helper | None":
        """Fork the helper process, or None where that would not help or be safe: not
        Linux, fewer than two usable cores, other Python threads running, or
        ``PIPO_COSIM_NO_HELPER`` (``PIPO_COSIM_NO_DRAWER``) set."""
        if not (hasattr(os, "fork") and sys.platform.startswith("linux")) or _disabled() \
                or _usable_cores() < 2 or threading.active_count() > 1:
            return None
        from .shared_arrays import Regions
        regions = Regions.make()
        work_r, work_w = os.pipe()
        done_r, done_w = os.pipe()
        _widen(work_w)
        sys.stdout.flush()
        sys.stderr.flush()
        parent = os.getpid()
        try:
            pid = os.fork()
        except OSError:                                # no process to be had: work here
            for fd in (work_r, work_w, done_r, done_w):
                os.close(fd)
            if regions is not None:
                regions.close()
            return None
        if pid == 0:                                   # the child: never returns
            os.close(work_w)
            os.close(done_r)
            _child(work_r, done_w, tuple(shared), parent, regions)
        os.close(work_r)
        os.close(done_w)
        return cls(pid, work_w, done_r, tuple(shared), regions)

    def submit(self, fn, *args) -> Job:
        """Give the child ``fn(*args)`` (a module-level function and picklable arguments,
        or objects of ``shared``); its ``Job``."""
        if self._to_child is None:
            return Job(self, -1, self._error or "the helper process was closed")
        args = tuple(self._stand_in(a) for a in args)
        try:
            data = _JOB + _dumps((fn, args), self._regions, 0)
        except Exception as exc:       # this job stays here; the child goes on with the others
            return Job(self, -1, f"the work cannot be sent to the helper process ({type(exc).__name__}: {exc})")
        if not self._send(data):
            return Job(self, -1, self._error)
        self._sent += 1
        return Job(self, self._sent - 1)

    def _send(self, data: bytes) -> bool:
        if self._to_child is None:
            return False
        try:
            _write_all(self._to_child, _FRAME.pack(len(data)) + data)
        except OSError as exc:         # the child is gone
            self._stop(f"the helper process did not take the work ({exc})")
            return False
        return True

    def _cancel(self, number: int) -> None:
        if number >= 0:
            self._results.pop(number, None)
            self._cancelled.add(number)
            self._send(_CANCEL + _FRAME.pack(number))

    def _stand_in(self, arg):
        for k, obj in enumerate(self.shared):
            if arg is obj:
                return _Shared(k)
        return arg

    def _ready(self, number: int) -> bool:
        while number not in self._results and self._from_child is not None:
            poller = select.poll()
            poller.register(self._from_child, select.POLLIN)
            if not poller.poll(0) or not self._read_some():
                break
        return number in self._results or self._from_child is None

    def _take(self, number: int) -> tuple:
        if number < 0:
            raise HelperFailed(self._error or "the work was not sent")
        poller = select.poll()
        if self._from_child is not None:
            poller.register(self._from_child, select.POLLIN)
        waited, pending = 0.0, interrupts.requested      # a stop already heard (of the run): its results still wanted
        while number not in self._results:
            if self._from_child is None:
                raise HelperFailed(self._error or "the helper process ended without a result")
            if interrupts.requested and not pending:    # a stop heard while waiting: its work is not waited for
                self._stop("stopped by an interrupt")
                raise HelperFailed(self._error)
            if not poller.poll(WAIT_SLICE_S * 1000.0):
                waited += WAIT_SLICE_S
                if waited >= TIMEOUT_S:
                    self._stop(f"the helper process gave no result in {TIMEOUT_S:g} s")
                    raise HelperFailed(self._error)
                continue
            self._read_some()
        return self._results.pop(number)

    def _read_some(self) -> bool:
        """Read what the pipe holds and unpack the whole frames in it; False at its end.
        (A bytearray: appending to it and cutting its front are amortised O(1) per byte.)"""
        try:
            chunk = os.read(self._from_child, 1 << 20)
        except OSError:
            chunk = b""
        if not chunk:
            self._stop("the helper process ended without a result")
            return False
        buf = self._buffer
        buf += chunk
        while len(buf) >= _FRAME.size:
            (size,) = _FRAME.unpack_from(buf)
            if len(buf) < _FRAME.size + size:
                break
            with memoryview(buf) as view:          # released before the front is cut
                data = bytes(view[_FRAME.size:_FRAME.size + size])
            del buf[:_FRAME.size + size]
            number, self._received = self._received, self._received + 1
            if number in self._cancelled:
                continue
            try:
                self._results[number] = pickle.loads(data)
            except Exception:
                self._results[number] = (False, "the helper process's result could not be read")
        return True

    def _stop(self, why: str) -> None:
        """No further result will come: end the child and say why."""
        if self._error is None:
            self._error = why
        self.close()

    def close(self) -> None:
        """End the child, whatever it is doing (work whose result was not taken is not
        done); idempotent."""
        if self.pid is None:
            return
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        for fd in (self._to_child, self._from_child):
            if fd is not None:
                os.close(fd)
        self._to_child = self._from_child = None
        if self._error is None:
            self._error = "the helper process was closed"
        if self._regions is not None:   # its pages freed once no array here views them
            self._regions.close()
            self._regions = None
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass
        self.pid = None


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _disabled() -> bool:
    return bool(os.environ.get("PIPO_COSIM_NO_HELPER") or os.environ.get("PIPO_COSIM_NO_DRAWER"))


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def die_with(parent: int) -> None:
    """Have the kernel end this process when ``parent`` does (Linux's PR_SET_PDEATHSIG), so
    that a command that exits at once (a second Ctrl-C) or is killed leaves no child
    working behind it, nor holding its output open."""
    import ctypes
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)    # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:         # the parent ended before the request was made
        os._exit(0)


def _read_frames(fd: int, jobs: queue.Queue, cancelled: set) -> None:
    """The child's reader thread: every job frame into ``jobs`` (numbered), every
    cancellation into ``cancelled``; None at the pipe's end."""
    number = 0
    try:
        with os.fdopen(fd, "rb") as pipe:
            while True:
                head = pipe.read(_FRAME.size)
                if len(head) < _FRAME.size:
                    break
                data = pipe.read(_FRAME.unpack(head)[0])
                if data[:1] == _CANCEL:
                    cancelled.add(_FRAME.unpack_from(data, 1)[0])
                    continue
                jobs.put((number, data))
                number += 1
    finally:
        jobs.put(None)


def _write_frames(fd: int, results: queue.Queue) -> None:
    """The child's writer thread: every result frame out, until None."""
    with os.fdopen(fd, "wb", buffering=0) as pipe:
        while True:
            data = results.get()
            if data is None:
                return
            _write_all(pipe.fileno(), _FRAME.pack(len(data)) + data)


def _dumps(obj, regions, side: int) -> bytes:
    """``obj`` pickled, its large arrays through ``regions`` (``side``: 0 the parent, 1 the child)."""
    if regions is None:
        return pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return regions.dumps(obj, side)


def _run_job(data: bytes, shared: tuple, regions=None) -> bytes:
    try:
        fn, args = pickle.loads(memoryview(data)[1:])
        args = [shared[a.index] if isinstance(a, _Shared) else a for a in args]
        out = (True, fn(*args))
    except Exception as exc:
        out = (False, f"{type(exc).__name__}: {exc}")
    try:
        return _dumps(out, regions, 1)
    except Exception as exc:
        return pickle.dumps((False, f"the result cannot be sent back ({type(exc).__name__}: {exc})"))


def _child(work_r: int, done_w: int, shared: tuple, parent: int, regions=None) -> None:
    code = 0
    try:
        import gc
        gc.freeze()           # the collector here leaves the parent's objects alone: no copy of their pages
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        die_with(parent)
        devnull = os.open(os.devnull, os.O_RDWR)       # the command's stdin and stdout are not the child's
        os.dup2(devnull, 0)
        os.dup2(devnull, 1)
        jobs, results, cancelled = queue.Queue(), queue.Queue(), set()
        reader = threading.Thread(target=_read_frames, args=(work_r, jobs, cancelled), daemon=True)
        writer = threading.Thread(target=_write_frames, args=(done_w, results), daemon=True)
        reader.start()
        writer.start()
        while True:
            item = jobs.get()
            if item is None:                           # the parent closed: no more work
                break
            number, data = item
            results.put(_SKIPPED if number in cancelled else _run_job(data, shared, regions))
        results.put(None)
        writer.join()
    except BaseException:
        code = 1
    finally:
        os._exit(code)

"""A ``pipo-cosim run`` in a new process, signalled once it is stepping: for the tests of
what a signal does to a run. They must not depend on how fast the machine is: the run is
long enough (``STOP_S``) never to end by itself first, and the signal waits for the line
``run`` prints just before its first step, not for a fixed time."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

STOP_S = "600"            # simulated s: minutes of stepping on any machine, ended by the signal
SETTLE_CPU_S = 2.0        # of the run's own CPU time after its last line: stepping, rows recorded


def start_stepping(args: list, env=None, timeout: float = 120.0) -> tuple:
    """``python -m orchestrator.cli run ARGS --stop-time STOP_S`` started and read up to its
    ``overrides`` line (printed once the run is set up, right before it steps), then until
    the process and its children have spent ``SETTLE_CPU_S`` more of CPU time (theirs, not the clock's: a
    busy machine delays it, never cuts it short; the loop's set-up before its first step,
    for the ``STOP_S`` of ticks, takes about 0.6 s of it): (the process, the lines of
    stdout read so far). The run prints
    nothing more while it steps, so nothing is left in the pipe's reader for
    ``communicate`` to miss. The caller kills the process when it is done with it."""
    env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", *args, "--stop-time", STOP_S],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    timer = threading.Timer(timeout, proc.kill)       # a run that hangs silently ends the wait too
    timer.start()
    try:
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("overrides"):
                break
    finally:
        timer.cancel()
    if not lines or not lines[-1].startswith("overrides"):
        proc.kill()
        proc.wait()
        raise AssertionError("the run ended or hung before it stepped:\n" + "".join(lines) + proc.stderr.read())
    start, waited = cpu_seconds(proc.pid), time.monotonic()
    while cpu_seconds(proc.pid) - start < SETTLE_CPU_S and proc.poll() is None:
        if time.monotonic() - waited > timeout:
            proc.kill()
            proc.wait()
            raise AssertionError("the run did not step within the wait")
        time.sleep(0.05)
    return proc, lines


def cpu_seconds(pid: int) -> float:
    """The user and system CPU time (s) process ``pid`` and its live descendants have used
    (Linux's /proc/PID/stat: a run under ``--isolate`` steps in a child of its own)."""
    stats = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", encoding="ascii") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:       # ended meanwhile
                continue
            stats[int(entry)] = (int(fields[1]), int(fields[11]) + int(fields[12]))   # ppid, utime + stime
    if pid not in stats:          # ended: no more to wait for
        return float("inf")
    tree, ticks = {pid}, 0
    for _ in range(8):            # a few generations
        tree |= {p for p, (parent, _) in stats.items() if parent in tree}
    for p in tree:
        ticks += stats[p][1]
    return ticks / os.sysconf("SC_CLK_TCK")


def interrupted_run(args: list, sig, before=None) -> tuple:
    """``start_stepping(args)``, then ``before(proc)`` if given (a wait of the caller's),
    then the signal ``sig``: (exit status, all of stdout, stderr) once the run has ended;
    the process is killed whatever happens."""
    proc, head = start_stepping(args)
    try:
        if before is not None:
            before(proc)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    return proc.returncode, "".join(head) + stdout, stderr

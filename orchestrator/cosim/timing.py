"""Where a command's time goes: named phases on one clock (``time.perf_counter``, s).

A command makes a ``Phases`` and activates it (``with phases.active():``); code anywhere
below marks its work with ``with phase("reference"):``, which costs nothing when no
``Phases`` is active (a library call from a notebook). Phases nest: while an inner phase
runs the outer one's clock stands still, so every second is counted once and the phases
add up to the total less what no phase claimed.

``PHASES`` are the phases of ``pipo-cosim run`` as ``summary.json`` gives them
(``"timing"``): ``import`` (from the package starting to load to the command starting;
the interpreter's own start-up is before it), ``setup`` (reading and checking the
scenario, opening the FMUs), ``loop`` (instantiate to free: the co-simulation), then the
post-processing: ``reference``, ``analysis`` (decrement, modal fit), ``theory``, ``files``
(results.csv, summary.json) and ``plot`` (drawing in this process). Work done by the helper
process (``cosim.helper``: the theory and the references while the loop steps, the plot
while the files are written) counts as the time this process waited for it.
"""
from __future__ import annotations

import contextvars
import time
from contextlib import contextmanager

PHASES = ("import", "setup", "loop", "reference", "analysis", "theory", "files", "plot")

_ACTIVE: contextvars.ContextVar = contextvars.ContextVar("pipo_cosim_phases", default=None)


class Phases:
    """Seconds per phase since ``started`` (a ``time.perf_counter`` reading; default now)."""

    def __init__(self, started: float | None = None):
        self.started = time.perf_counter() if started is None else started
        self.seconds: dict = {}
        self._stack: list = []          # [name, start of its current stretch]

    def add(self, name: str, seconds: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + seconds

    @contextmanager
    def phase(self, name: str):
        now = time.perf_counter()
        if self._stack:                 # the outer phase pauses
            outer = self._stack[-1]
            self.add(outer[0], now - outer[1])
        entry = [name, now]
        self._stack.append(entry)
        try:
            yield
        finally:
            now = time.perf_counter()
            self.add(name, now - entry[1])
            self._stack.pop()
            if self._stack:
                self._stack[-1][1] = now

    @contextmanager
    def active(self):
        token = _ACTIVE.set(self)
        try:
            yield self
        finally:
            _ACTIVE.reset(token)

    def report(self, names=PHASES) -> dict:
        """{"<name>_s": seconds} for ``names`` (0 for a phase that did not run), any other
        phase measured, and ``total_s``: from ``started`` to now."""
        out = {f"{n}_s": self.seconds.get(n, 0.0) for n in names}
        out.update({f"{n}_s": s for n, s in self.seconds.items() if n not in names})
        out["total_s"] = time.perf_counter() - self.started
        return out


@contextmanager
def phase(name: str):
    """Count the block's time to ``name`` in the active ``Phases`` (nothing if none is)."""
    phases = _ACTIVE.get()
    if phases is None:
        yield
    else:
        with phases.phase(name):
            yield


def active() -> Phases | None:
    return _ACTIVE.get()


LABELS = {"setup": "set-up"}


def describe(report: dict) -> str:
    """The line ``run`` prints: the whole time and each phase that took any (s)."""
    parts = [f"{LABELS.get(n, n)} {report[f'{n}_s']:.2f}" for n in PHASES if report.get(f"{n}_s")]
    return f"time           {report['total_s']:.2f} s in all: " + ", ".join(parts) + ' s (summary.json "timing")'

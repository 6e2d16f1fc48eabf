"""A run's analysis worked out on the helper process while its loop steps.

What a run's summary needs beside the co-simulation depends on the scenario alone: the
linear analysis (``summary.theory_of``, with the warnings it gives) and the continuous
reference on the run's output grid, controlled and without control. ``Ahead`` hands them
to a ``cosim.helper.Helper`` before the loop starts, so that the second core works them
out while the first steps the FMUs. Each answer is the one
the process would compute itself, from the same system as it was when the helper was
forked; where the helper fails, or the run ended on another grid (it failed, diverged or
was interrupted), or the reference needs the run's own signals (ground motion recorded
from another FMU), the answer is computed here instead.
"""
from __future__ import annotations

import numpy as np

from ..cosim import interrupts
from ..cosim.helper import HelperFailed
from ..cosim.timing import phase
from .excitation import ground_from_run
from .roles import find_roles, plant_instances
from .summary import reference_signals, small_problems, theory_of

_NOT_YET = object()          # no theory in hand yet


class Ahead:
    """The system's theory and references, asked of ``helper`` (or None: made here)."""

    def __init__(self, system, helper, theory: bool = True, reference: bool = True):
        self.system = system
        self.stopped = False           # a reference left unmade by a stop (``reference``)
        self._theory = None            # the helper's job, until its answer is taken
        self._theory_value = _NOT_YET
        self._refs: dict = {}
        if helper is None:             # made here, before the loop (its warnings come before stepping)
            if theory:
                self._theory_value = theory_of(system)
            return
        self.grid = system.tb.seconds_of(system.record_ticks)   # the run's output times (s)
        if theory:
            self._theory = helper.submit(theory_of, system)
        if reference and self._reference_ahead():
            for controlled in (True, False):
                self._refs[controlled] = helper.submit(_reference, system, self.grid, controlled)

    def _reference_ahead(self) -> bool:
        system = self.system
        if not find_roles(system.scn, system.loaded).loop or len(self.grid) < 2:
            return False
        return not any(ground_from_run(system.scn, system.loaded, p) for p in plant_instances(system.loaded))

    def theory_ready(self) -> bool:
        """Whether ``theory()`` would answer without waiting for the helper."""
        return self._theory is None or self._theory.ready()

    def theory(self):
        """The linear analysis (``theory_of``): the helper's, else made here."""
        job, self._theory = self._theory, None
        if job is not None:
            with phase("theory"):
                try:
                    self._theory_value = job.result()
                    return self._theory_value
                except HelperFailed:
                    pass
        if self._theory_value is _NOT_YET:
            with interrupts.held():     # a stop that ended the wait for the helper: the summary still gets it
                self._theory_value = theory_of(self.system)
        return self._theory_value

    def reference(self, t, signals, controlled: bool = True):
        """``reference_signals`` on the run's time ``t`` (s): the helper's when ``t`` is the
        grid it was asked for, else made here."""
        job = self._refs.pop(controlled, None)
        if job is not None and len(t) == len(self.grid) and np.array_equal(t, self.grid):
            try:
                return job.result()
            except HelperFailed:
                if interrupts.requested:        # stopped while the helper worked on it: not made here either
                    self.stopped = True
                    return None
        elif job is not None:
            job.cancel()
        return reference_signals(self.system, t, signals, controlled)

    def finish(self) -> None:
        """The run is summarised: the references not asked for (an interrupted run) are
        not worked out, so that the plot comes sooner."""
        for job in self._refs.values():
            job.cancel()
        self._refs.clear()


def _reference(system, t, controlled: bool):
    """``reference_signals`` as a run makes it: BLAS on one thread (the loop has the other core)."""
    with small_problems():
        return reference_signals(system, t, None, controlled)

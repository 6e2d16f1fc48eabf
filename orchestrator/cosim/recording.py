"""What a run records: one row of values per record tick, kept in preallocated arrays.

``Recording(labels, rows, max_abs)`` holds room for ``rows`` rows (a run's record ticks and
the row ``record_stop`` may add) of ``len(labels)`` float64 values, their ticks (int64) and
how many are written (``count``). It is the stepper's sink: ``recording(tick, values)``
writes the row, then raises ``DivergenceError`` if a value is not finite or exceeds
``max_abs`` (m, or the unit of the signal; None: no bound); the row it raises on is kept.
The compiled loop writes the rows into the same arrays itself (``buffers``,
``_native.loop_record_into``) and calls the sink only for a row that would raise: no Python
float, list or call per row.

The room made up front is at most ``ROOM_BYTES`` (address space only: the pages are made
as rows are written); a run that records more goes on through the sink, which doubles the
room, once the compiled loop has filled it. A clock whose ticks do not fit in 64 bits keeps
them in a list. ``storage`` (a ``rows_file.RowsFile``): the arrays are made there instead,
room for every row asked for and no more (another process reads them).
"""
from __future__ import annotations

import math

import numpy as np

from .errors import SimulationError

_INT64_MAX = (1 << 63) - 1
ROOM_BYTES = 1 << 30           # the most room made before the first row (more as rows come)
FALLBACK_ROWS = 1 << 16        # the room where the system refuses that much address space


class DivergenceError(SimulationError):
    """A recorded value became non-finite or exceeded the scenario's ``max_abs``."""


class Recording:
    """The rows of a run (module docstring)."""

    def __init__(self, labels, rows: int, max_abs=None, seconds=None, last_tick: int = 0, storage=None):
        self.labels = list(labels)
        self.bound = max_abs
        self.seconds = seconds if seconds is not None else (lambda tick: tick)
        self.big_ticks = last_tick > _INT64_MAX          # then the ticks in a list
        self.fixed = storage is not None
        if storage is not None:
            self.data, ticks, self.count = storage.arrays(max(1, rows), len(self.labels), not self.big_ticks)
            self.ticks = [] if self.big_ticks else ticks
            return
        room = max(1, min(rows, ROOM_BYTES // (8 * (len(self.labels) + 1))))
        try:
            self.data = np.empty((room, len(self.labels)), dtype=np.float64)
        except MemoryError:      # a limit on address space: the room grows as rows come
            room = min(room, FALLBACK_ROWS)
            self.data = np.empty((room, len(self.labels)), dtype=np.float64)
        self.ticks = [] if self.big_ticks else np.empty(room, dtype=np.int64)
        self.count = np.zeros(1, dtype=np.int64)

    @property
    def buffers(self):
        """(data, ticks, count, bound) for the compiled loop to write into (None: it may
        not, its ticks do not fit in 64 bits); the bound a float (``c_bound``)."""
        if self.big_ticks:
            return None
        return self.data, self.ticks, self.count, c_bound(self.bound)

    def __call__(self, tick: int, values) -> None:
        k = int(self.count[0])
        if k == len(self.data):
            self._grow()
        self.data[k] = values
        if self.big_ticks:
            self.ticks.append(tick)
        else:
            self.ticks[k] = tick
        self.count[0] = k + 1
        bound = self.bound
        if all(map(math.isfinite, values)) and (bound is None or max(map(abs, values), default=0.0) <= bound):
            return
        for label, v in zip(self.labels, values):
            if not math.isfinite(v) or (bound is not None and abs(v) > bound):
                raise DivergenceError(f"run diverged: {label} = {v!r} at t = {self.seconds(tick):.9g} s"
                                      + (f" (bound max_abs = {bound})" if bound is not None and math.isfinite(v) else ""))

    def _grow(self) -> None:
        """Twice the room (in Python: the compiled loop hands every row past its room here);
        the new half is not written until rows come. A recording in ``storage`` has room
        for every row its run can make: one more is a fault."""
        if self.fixed:
            raise SimulationError(f"the recording's room of {len(self.data)} rows is full")
        self.data = _doubled(self.data)
        if not self.big_ticks:
            self.ticks = _doubled(self.ticks)

    def rows(self) -> np.ndarray:
        """The rows written, (rows, values) float64 (a view of the room)."""
        return self.data[:int(self.count[0])]

    def written_ticks(self):
        """The ticks of the rows written (an int64 array, or a list of ints)."""
        return self.ticks[:int(self.count[0])]


def _doubled(a: np.ndarray) -> np.ndarray:
    out = np.empty((2 * len(a),) + a.shape[1:], dtype=a.dtype)
    out[:len(a)] = a
    return out


def c_bound(bound) -> float | None:
    """``max_abs`` as the compiled loop's float bound, never looser than the exact one: an
    integer that rounds up to its float is taken one float lower (a value equal to the
    float must still diverge), one beyond every float is no bound at all (no finite value
    exceeds it). A stricter bound only sends a row to the sink, which judges it exactly."""
    if bound is None:
        return None
    try:
        b = float(bound)
    except OverflowError:
        return None
    if isinstance(bound, int) and b > bound:
        b = math.nextafter(b, 0.0)
    return b

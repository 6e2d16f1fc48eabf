"""A run's recording kept in a file that another process maps: ``RowsFile``.

A run in a child process (``orchestrator.isolate``) records into a file its parent made
(an anonymous ``memfd``, passed down as a descriptor): the rows are in the parent's reach
the moment the compiled loop writes them, without a message or a Python call per row, and
they stay there when the child dies. The file holds, in int64 and float64 words:

    count, width, room, ticks kept (1, or 0: a clock past 64 bits)  -- the header
    ticks[room]                      (int64; absent when not kept)
    data[room][width]                (float64, row after row)

``count`` is the recording's own counter, written after each row's values and tick; the
rows below it are complete. ``RowsFile.arrays`` sizes the file and gives a ``Recording``
its arrays (``Recording(storage=...)``); ``read_rows`` reads what was written, from any
process, whether the writer finished, stopped or died.
"""
from __future__ import annotations

import mmap
import os

import numpy as np

from .errors import SimulationError

HEADER_WORDS = 4


class RowsFile:
    """The storage of a ``Recording`` in the open file ``fd`` (module docstring)."""

    def __init__(self, fd: int):
        self.fd = fd

    def arrays(self, rows: int, width: int, keep_ticks: bool) -> tuple:
        """(data, ticks or None, count): room for ``rows`` rows of ``width`` values in the
        file, made now (address space; the pages as rows are written)."""
        size = 8 * (HEADER_WORDS + (rows if keep_ticks else 0) + rows * width)
        try:
            os.ftruncate(self.fd, size)
            mm = mmap.mmap(self.fd, size)      # kept open by the arrays made of it
        except OSError as exc:      # no such address space or file (a limit, a full disk)
            raise SimulationError(f"no room for the run's {rows} rows of {width} values "
                                  f"({size / 2 ** 20:.0f} MiB) in its rows file: {exc.strerror or exc}") from None
        header = np.frombuffer(mm, np.int64, HEADER_WORDS)
        header[:] = (0, width, rows, int(keep_ticks))
        offset = 8 * HEADER_WORDS
        ticks = None
        if keep_ticks:
            ticks = np.frombuffer(mm, np.int64, rows, offset)
            offset += 8 * rows
        data = np.frombuffer(mm, np.float64, rows * width, offset).reshape(rows, width)
        return data, ticks, header[:1]


def read_rows(fd: int) -> tuple:
    """(ticks or None, data) of the rows written to the file ``fd``: copies, (rows,) int64
    and (rows, width) float64; ``(None, None)`` when no room was made there (the writer
    may have died while it sized the file, before its header was written)."""
    size = os.fstat(fd).st_size
    if size < 8 * HEADER_WORDS:
        return None, None
    with mmap.mmap(fd, size, access=mmap.ACCESS_READ) as mm:
        count, width, room, keep_ticks = (int(v) for v in np.frombuffer(mm, np.int64, HEADER_WORDS))
        if room <= 0 or width <= 0 or size < 8 * (HEADER_WORDS + (room if keep_ticks else 0) + room * width):
            return None, None
        count = max(0, min(count, room))
        offset = 8 * HEADER_WORDS
        ticks = None
        if keep_ticks:
            ticks = np.frombuffer(mm, np.int64, count, offset).copy()
            offset += 8 * room
        data = np.frombuffer(mm, np.float64, count * width, offset).reshape(count, width).copy()
    return ticks, data


def rows_written(fd: int) -> tuple:
    """(count, the tick of the last row or None) of the file ``fd`` as it is now ((0,
    None) before room is made, and no tick where ticks are not kept): how far a run in
    another process has come."""
    if os.fstat(fd).st_size < 8 * HEADER_WORDS:
        return 0, None
    count, _, room, keep_ticks = (int(v) for v in np.frombuffer(os.pread(fd, 8 * HEADER_WORDS, 0), np.int64))
    count = max(0, min(count, room))
    if not count or not keep_ticks:
        return count, None
    return count, int(np.frombuffer(os.pread(fd, 8, 8 * (HEADER_WORDS + count - 1)), np.int64)[0])

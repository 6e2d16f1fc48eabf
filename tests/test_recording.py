"""A run's rows (orchestrator/cosim/recording.py): kept in preallocated arrays, the row that
diverges kept and named, more rows than the room, ticks that do not fit in 64 bits."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator.cosim.recording import DivergenceError, Recording
from orchestrator.cosim.timebase import TimeBase

TPS = 1000


def test_rows_beyond_the_room_are_kept_in_order():
    rec = Recording(["a", "b"], 2, seconds=lambda k: k / TPS)
    for k in range(7):
        rec(k, [float(k), -float(k)])
    assert rec.rows().tolist() == [[float(k), -float(k)] for k in range(7)]
    assert rec.written_ticks().tolist() == list(range(7))
    assert rec.buffers[0].shape[0] >= 7 and rec.buffers[2][0] == 7


@pytest.mark.parametrize("value, words", [(math.nan, ["run diverged: b = nan at t = 0.003 s"]),
                                          (-7.5, ["run diverged: b = -7.5 at t = 0.003 s", "(bound max_abs = 5.0)"])])
def test_the_row_that_diverges_is_kept_and_its_first_bad_value_named(value, words):
    rec = Recording(["a", "b", "c"], 10, max_abs=5.0, seconds=lambda k: k / TPS)
    rec(0, [1.0, 2.0, 3.0])
    with pytest.raises(DivergenceError) as err:
        rec(3, [1.0, value, 9.0])
    assert all(w in str(err.value) for w in words)
    assert rec.written_ticks().tolist() == [0, 3]
    assert np.array_equal(rec.rows()[-1], [1.0, value, 9.0], equal_nan=True)


def test_no_bound_lets_large_values_pass_but_not_infinite_ones():
    rec = Recording(["a"], 3, seconds=lambda k: k / TPS)
    rec(0, [1e300])
    with pytest.raises(DivergenceError, match="a = inf"):
        rec(1, [math.inf])


def test_ticks_beyond_64_bits_are_kept_as_integers_and_their_seconds_exact():
    """A clock of 10**15 ticks per second (the finest ``TimeBase`` makes) and a run of 10**5 s:
    ticks past 2**63, so no buffers for the compiled loop, and each time Python's correctly
    rounded division of the integers."""
    tps = 10 ** 15
    ticks = [0, 3 * 10 ** 18 + 1, 10 ** 20 - 7]
    rec = Recording(["a"], 1, last_tick=ticks[-1])
    for k in ticks:
        rec(k, [0.0])
    assert rec.buffers is None and rec.written_ticks() == ticks
    assert _time_base(tps).seconds_of(rec.written_ticks()).tolist() == [k / tps for k in ticks]


def test_int64_ticks_above_2_53_get_pythons_division_not_numpys():
    """Ticks in an int64 array that a double cannot hold exactly: each divided as Python
    divides integers (rounded once), as for a list of ints."""
    tb = _time_base(3)
    ticks = np.array([2 ** 53 + 1, 2 ** 60 + 3], dtype=np.int64)
    assert tb.seconds_of(ticks).tolist() == [int(k) / 3 for k in ticks] == tb.seconds_of(ticks.tolist()).tolist()


def _time_base(tps: int) -> TimeBase:
    """A TimeBase of ``tps`` ticks per second (its constructor derives the clock from times)."""
    tb = TimeBase.__new__(TimeBase)
    tb.ticks_per_second = tps
    return tb


def test_the_room_made_up_front_is_bounded_whatever_the_run_records(monkeypatch):
    """A run of 10**12 record ticks gets ROOM_BYTES of room at most, and more as rows come."""
    from orchestrator.cosim import recording
    monkeypatch.setattr(recording, "ROOM_BYTES", 1 << 20)
    rec = Recording(["a", "b", "c"], 10 ** 12)
    assert rec.data.nbytes + rec.ticks.nbytes <= recording.ROOM_BYTES
    room = len(rec.data)
    for k in range(room + 3):
        rec(k, [1.0, 2.0, float(k)])
    assert rec.rows()[:, 2].tolist() == [float(k) for k in range(room + 3)] and len(rec.data) == 2 * room


def test_a_room_the_system_refuses_falls_back_to_a_small_one(monkeypatch):
    """Where the address space is limited (``ulimit -v``) the room the run asks for up front
    is refused: the recording starts smaller and grows, never a MemoryError at the start."""
    from orchestrator.cosim import recording
    real = np.empty

    def refusing(shape, dtype=float):
        if int(np.prod(shape)) > 4 * recording.FALLBACK_ROWS:
            raise MemoryError
        return real(shape, dtype)
    monkeypatch.setattr(recording.np, "empty", refusing)
    rec = Recording(["a", "b"], 10 ** 9)
    assert len(rec.data) == recording.FALLBACK_ROWS
    rec(0, [1.0, 2.0])
    assert rec.rows().tolist() == [[1.0, 2.0]]


@pytest.mark.parametrize("bound", [2 ** 53 + 3, 2 ** 53 + 1, 2 ** 60 + 7, 10 ** 17 + 1, 3, 12.5, 1e300,
                                   *range(2 ** 54, 2 ** 54 + 8)])
def test_the_compiled_loops_bound_is_the_largest_float_not_above_max_abs(bound):
    """The float bound handed to C (``c_bound``) never lets pass a value the exact bound
    stops: it is at most ``max_abs`` (Python's exact comparison of int and float) and the
    next float is above it, so C's test ``|v| > bound`` flags every |v| > max_abs."""
    from orchestrator.cosim.recording import c_bound
    b = c_bound(bound)
    assert isinstance(b, float) and b <= bound < math.nextafter(b, math.inf)


def test_a_bound_beyond_every_float_is_no_bound_for_the_compiled_loop():
    from orchestrator.cosim.recording import c_bound
    assert c_bound(10 ** 400) is None and c_bound(None) is None and c_bound(math.inf) == math.inf
    rec = Recording(["a"], 4, max_abs=10 ** 400)
    rec(0, [1e308])                                       # within it: no divergence
    assert rec.buffers[3] is None


def _rows_fd():
    import os
    return os.memfd_create("test-rows") if hasattr(os, "memfd_create") else os.open(".", os.O_TMPFILE | os.O_RDWR)


def test_a_recording_in_a_rows_file_is_read_back_whole_from_the_file(tmp_path):
    """``Recording(storage=RowsFile(fd))`` (``run --isolate``'s child): the rows written,
    their ticks and the count are in the file as they are written; ``read_rows`` copies the
    rows below the count, ``rows_written`` tells how far (the count and the last tick); no
    room beyond what was asked."""
    import os
    from orchestrator.cosim.errors import SimulationError
    from orchestrator.cosim.rows_file import RowsFile, read_rows, rows_written
    fd = _rows_fd()
    try:
        assert read_rows(fd) == (None, None) and rows_written(fd) == (0, None)
        rec = Recording(["a", "b", "c"], 5, max_abs=10.0, seconds=lambda k: k / TPS, storage=RowsFile(fd))
        for k in range(3):
            rec(10 * k, [k, -k, 0.5 * k])
        assert rows_written(fd) == (3, 20)                   # three rows, the last at tick 20
        ticks, data = read_rows(fd)
        assert ticks.tolist() == [0, 10, 20] and data.tolist() == [[k, -k, 0.5 * k] for k in range(3)]
        data[0, 0] = 99.0                         # a copy: the recording's own rows are not touched
        assert rec.rows()[0, 0] == 0.0
        with pytest.raises(DivergenceError):       # the row that diverges is counted there too
            rec(30, [1.0, 11.0, 0.0])
        assert read_rows(fd)[1][-1].tolist() == [1.0, 11.0, 0.0] and rows_written(fd) == (4, 30)
        rec(40, [0.0, 0.0, 0.0])
        with pytest.raises(SimulationError, match="room of 5 rows is full"):
            rec(50, [0.0, 0.0, 0.0])
    finally:
        os.close(fd)
    fd = _rows_fd()
    try:
        big = Recording(["x"], 2, last_tick=1 << 70, storage=RowsFile(fd))   # ticks past 64 bits: not in the file
        big(1 << 65, [2.0])
        assert read_rows(fd)[0] is None and read_rows(fd)[1].tolist() == [[2.0]]
        assert big.buffers is None and big.written_ticks() == [1 << 65]
    finally:
        os.close(fd)


def test_a_rows_file_sized_but_without_its_header_holds_no_rows_and_a_refused_room_is_one_line(tmp_path):
    """A writer that died between sizing the file and writing its header left zeros: no
    rows, not a fault; room the system cannot give is a SimulationError naming the size."""
    import os
    from orchestrator.cosim.errors import SimulationError
    from orchestrator.cosim.rows_file import RowsFile, read_rows, rows_written
    fd = _rows_fd()
    try:
        os.ftruncate(fd, 4096)
        assert read_rows(fd) == (None, None) and rows_written(fd) == (0, None)
    finally:
        os.close(fd)
    path = tmp_path / "rows"
    path.write_bytes(b"")
    fd = os.open(path, os.O_RDONLY)
    try:
        with pytest.raises(SimulationError, match=r"no room for the run's 10 rows of 3 values .* in its rows file"):
            RowsFile(fd).arrays(10, 3, True)
    finally:
        os.close(fd)

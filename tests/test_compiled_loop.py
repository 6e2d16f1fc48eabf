"""The compiled stepping loop (orchestrator/cosim/_loop.c, compiled_loop.py) against the
Python loop (``Stepper._loop``), the reference: the same record rows bit for bit, the same
step counts, the same error, the same point reached and the same rows kept after a stop.

The FMU is ``tests/data/mixer`` (C): its outputs change with every value it was set and
count every fmi2SetReal, fmi2DoStep and fmi2GetReal it had, so a call made, skipped or
reordered, or a value taken from the wrong publication, shows in the recorded rows.
Schedules are drawn at random (hypothesis): step sizes, offsets, delays, Jacobi or
Gauss-Seidel in any order, record intervals, events on a connected input and on a parameter,
a failing step, a request to end, an interrupt held inside a call.
"""
from __future__ import annotations

import math
import struct
from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from c_fmu import build_c_fmu
from orchestrator.cosim import compiled_loop, fmu_access, interrupts, native
from orchestrator.cosim.algorithm import Link, Node, Stepper
from orchestrator.cosim.errors import EndRequested, FmuCallError
from orchestrator.cosim.recording import DivergenceError, Recording

pytestmark = pytest.mark.skipif(native._native is None, reason=native.describe())

TPS = 1000                                          # ticks per second: 1 ms
OUTPUTS = ["y0", "y1", "sets", "steps", "gets"]


MIXER: list = []      # the open FMU, for the tests that take no fixture argument


@pytest.fixture(scope="module", autouse=True)
def mixer(tmp_path_factory):
    path = build_c_fmu("mixer", "Mixer", tmp_path_factory.mktemp("mixer"))
    loaded = fmu_access.open_fmu(path)
    MIXER[:] = [loaded]
    yield loaded
    MIXER.clear()
    loaded.close()


@st.composite
def schedules(draw):
    n = draw(st.integers(1, 3))
    steps = [draw(st.sampled_from([1, 2, 3, 5, 10])) for _ in range(n)]
    offsets = [draw(st.integers(0, s - 1)) if draw(st.booleans()) else 0 for s in steps]
    links = []
    for dst in range(n):
        for pos in range(draw(st.integers(0, 2))):
            links.append(Link(draw(st.integers(0, n - 1)), draw(st.integers(0, len(OUTPUTS) - 1)), dst, pos,
                              draw(st.sampled_from([0, 0, 1, 3, 10]))))
    gauss_seidel = draw(st.booleans())
    order = draw(st.permutations(range(n)))
    stop = draw(st.integers(1, 60))
    record_step = draw(st.sampled_from([1, 2, 7, 50]))
    stop_kind = draw(st.sampled_from([None, None, "fail_at", "end_at", "log_at"]))
    stop_at = (draw(st.integers(0, n - 1)), draw(st.integers(0, stop))) if stop_kind else None
    events = sorted(draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, stop), st.sampled_from(["u0", "ident"]),
                                            st.sampled_from([0.0, 2.5, -1.0])), max_size=4)))
    return steps, offsets, links, gauss_seidel, order, stop, record_step, stop_kind, stop_at, events


def bits(values) -> list:
    """The values' bit patterns (so NaNs compare, and -0.0 differs from 0.0)."""
    return [struct.unpack("<Q", struct.pack("<d", v))[0] for v in values]


class _Interrupting(deque):
    """An instance's message log whose "log_at reached" is a Ctrl-C held by pythonfmu's
    guard inside the call (what ``install_pythonfmu_guard`` does)."""

    def append(self, message):
        super().append(message)
        if "log_at reached" in message:
            fmu_access._PENDING_INTERRUPT[0] = True


class _Counted(Recording):
    """A run's ``Recording`` that counts the rows handed to it as a sink (the compiled loop
    writes the others into its arrays itself)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls = 0

    def __call__(self, tick, values):
        self.calls += 1
        super().__call__(tick, values)


def run(loaded, schedule, compiled: bool, lazy: bool = True, params=None, progress=None, sink=True,
        request_at=None, recording=False, max_abs=None) -> dict:
    """One run of ``schedule`` on fresh instances; what it recorded and how it ended.
    ``params``: {node: {parameter: value}}; ``sink=False``: no recorder; ``request_at``: the
    tick at whose row a stop is requested (``interrupts.requested``, as the command line's
    signal handler does); ``recording``: the rows kept by a run's ``Recording`` (bound
    ``max_abs``) instead of a list, its sink calls counted."""
    steps, offsets, links, gauss_seidel, order, stop, record_step, stop_kind, stop_at = schedule[:9]
    events = schedule[9] if len(schedule) > 9 else []
    n = len(steps)
    insts = []
    try:
        nodes = []
        for i in range(n):
            inst = fmu_access.FmuInstance(f"m{i}", loaded)
            insts.append(inst)
            inst.instantiate()
            inst.messages = _Interrupting(maxlen=50)
            values = {"ident": float(i + 1), **(params or {}).get(i, {})}
            if stop_at is not None and stop_at[0] == i:
                values[stop_kind] = stop_at[1] / TPS
            inst.initialize(values, 0.0, stop / TPS)
            inputs = [f"u{p}" for p in range(sum(1 for ln in links if ln.dst == i))]
            inst.bind(inputs, OUTPUTS)
            nodes.append(Node(f"m{i}", inst, steps[i], offsets[i], inputs, OUTPUTS, list(inst.get_outputs()),
                              [(tick, var, value) for node, tick, var, value in events if node == i]))
        record = [(f"m{i}.{name}", "out", i, p) for i in range(n) for p, name in enumerate(OUTPUTS)]
        record += [(f"m{i}.{name}", "in", i, p) for i, node in enumerate(nodes) for p, name in enumerate(node.inputs)]
        rows = []

        def keep(tick, values):
            if tick == request_at:
                interrupts.requested = True
            rows.append((tick, list(values)))      # (compared by their bits: NaN too, see ``bits``)
        record_ticks = list(range(0, stop + 1, record_step))
        recorder = _Counted([r[0] for r in record], len(record_ticks) + 1, max_abs, lambda k: k / TPS, stop) \
            if recording else keep
        stepper = Stepper(nodes, links, stop, TPS, gauss_seidel, order, record, record_ticks,
                          sink=recorder if sink else None, lazy=lazy)
        before = compiled_loop.ENABLED
        compiled_loop.ENABLED = compiled
        ended = None
        try:
            stepper.run(progress)
        except (FmuCallError, EndRequested, KeyboardInterrupt) as exc:
            ended = (type(exc).__name__, str(exc), stepper.time, stepper._raised_in)
            try:
                stepper.record_stop()
            except DivergenceError:                   # as cosim.run: the recording ends there
                pass
        except DivergenceError as exc:                # as cosim.run: no rows after it
            ended = (type(exc).__name__, str(exc), stepper.time)
        finally:
            compiled_loop.ENABLED = before
            fmu_access._PENDING_INTERRUPT[0] = False
            interrupts.requested = False
        if recording:
            rows = list(zip(recorder.written_ticks().tolist(), recorder.rows().tolist()))
        out = {"rows": [(tick, bits(values)) for tick, values in rows], "steps": list(stepper.steps), "ended": ended,
               "compiled": stepper.compiled, "states": [inst.state for inst in insts]}
        if recording:
            out["sink_calls"] = recorder.calls
        return out
    finally:
        for inst in insts:
            inst.close()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(schedule=schedules())
def test_the_compiled_loop_makes_the_python_loops_calls_and_rows(mixer, schedule):
    python = run(mixer, schedule, compiled=False)
    compiled = run(mixer, schedule, compiled=True)
    assert compiled["compiled"] and not python["compiled"]
    assert compiled == dict(python, compiled=True)


@pytest.mark.parametrize("gauss_seidel", [False, True])
def test_fetch_flags_made_block_by_block_over_a_long_run_are_the_python_loops(mixer, gauss_seidel):
    """70 000 ticks, so the C loop makes node 0's fetch flags in three blocks of 32 768
    steps (``compiled_loop.fetch_plan``) and the others' across block ends: every row bit
    for bit, the mixer's own count of fmi2GetReal calls ("gets") among them, so a flag
    made 1 where it is 0 (an extra fetch) shows as well as a fetch missed."""
    links = [Link(0, 0, 1, 0, 3), Link(1, 1, 2, 0), Link(2, 0, 0, 0, 1), Link(0, 4, 2, 1, 10)]
    schedule = ([1, 10, 3], [0, 0, 2], links, gauss_seidel, [0, 1, 2], 70_000, 50, None, None,
                [(1, 40_000, "u0", 2.5)])
    python = run(mixer, schedule, compiled=False)
    compiled = run(mixer, schedule, compiled=True)
    assert compiled["compiled"] and python["steps"][0] == 70_000
    assert compiled == dict(python, compiled=True)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(schedule=schedules(), max_abs=st.sampled_from([None, None, 4.0, 30.0]))
def test_the_compiled_loop_writes_into_a_recording_the_rows_python_hands_it(mixer, schedule, max_abs):
    """A run's ``Recording`` as the sink: the compiled loop writes the rows into its arrays
    (calling it only for a row that exceeds ``max_abs``, which raises there), and they are
    the rows the Python loop hands it one by one, with the same end, up to the same row."""
    python = run(mixer, schedule, compiled=False, recording=True, max_abs=max_abs)
    compiled = run(mixer, schedule, compiled=True, recording=True, max_abs=max_abs)
    assert python["sink_calls"] == len(python["rows"])        # Python hands over every row
    diverged = python["ended"] is not None and python["ended"][0] == "DivergenceError"
    at_stop = sum(1 for tick, _ in python["rows"] if tick == schedule[5])
    if python["ended"] is None:                    # only the row at the stop, recorded after the loop
        assert compiled["sink_calls"] == at_stop
    elif diverged:                                 # the row that raised (in C, or the row at the stop)
        assert compiled["sink_calls"] == 1
    # (after another early end, record_stop hands the rows since the stop over in Python)
    assert _without_calls(compiled) == dict(_without_calls(python), compiled=True)


def _without_calls(outcome: dict) -> dict:
    return {k: v for k, v in outcome.items() if k != "sink_calls"}


def test_a_recording_keeps_the_row_that_diverges_and_stops_both_loops_there(mixer):
    """A bound that the first rows keep and a later row passes (the mixer's outputs grow):
    the Python loop raises on that row and keeps it; the compiled loop raises there too,
    through the sink, its only call."""
    schedule = ([1, 2], [0, 0], [Link(1, 0, 0, 0), Link(0, 1, 1, 0)], True, [0, 1], 60, 1, None, None)
    peaks = [max(map(abs, _floats(v))) for _, v in run(mixer, schedule, False, recording=True)["rows"]]
    bound = max(peaks[:4])
    first_over = next(k for k, p in enumerate(peaks) if p > bound)
    python = run(mixer, schedule, False, recording=True, max_abs=bound)
    compiled = run(mixer, schedule, True, recording=True, max_abs=bound)
    assert python["ended"][0] == "DivergenceError" and f"(bound max_abs = {bound})" in python["ended"][1]
    assert len(python["rows"]) == first_over + 1 and first_over >= 4 and python["sink_calls"] == first_over + 1
    assert compiled["sink_calls"] == 1
    assert compiled == dict(python, compiled=True, sink_calls=1)


def test_a_run_that_records_more_than_the_room_goes_on_through_the_sink(mixer, monkeypatch):
    """Room for 40 rows of a run of 201: the compiled loop writes 40, the sink the rest
    (doubling the room), and the rows are those of the Python loop."""
    from orchestrator.cosim import recording
    schedule = ([1, 3], [0, 1], [Link(1, 0, 0, 0), Link(0, 1, 1, 0, 3)], False, [1, 0], 200, 1, None, None)
    labels = 2 * len(OUTPUTS) + 2                   # both nodes' outputs and their one input each
    monkeypatch.setattr(recording, "ROOM_BYTES", 40 * 8 * (labels + 1))
    compiled, python = run(mixer, schedule, True, recording=True), run(mixer, schedule, False, recording=True)
    assert compiled["sink_calls"] == 201 - 40 and len(compiled["rows"]) == 201
    assert compiled == dict(python, compiled=True, sink_calls=161)


def test_a_nan_recorded_by_the_compiled_loop_diverges_where_the_python_loop_does():
    """Outputs that are NaN from the start (the mixer's ``ident`` NaN): the Python loop's
    recording raises on the first row; the compiled loop's C check sends that row to it."""
    schedule = ([5, 1], [0, 0], [Link(0, 0, 1, 0), Link(0, 0, 1, 1)], False, [0, 1], 20, 1, None, None)
    python = run(MIXER[0], schedule, False, params={0: {"ident": math.nan}}, recording=True)
    compiled = run(MIXER[0], schedule, True, params={0: {"ident": math.nan}}, recording=True)
    assert python["ended"][0] == "DivergenceError" and "= nan at t = " in python["ended"][1]
    assert compiled["sink_calls"] == 1 and compiled == dict(python, compiled=True, sink_calls=1)


def test_the_recording_buffers_are_checked_before_the_loop_takes_them(monkeypatch):
    """``loop_record_into`` refuses arrays of the wrong type, read-only ones and sizes that
    do not match, each with one line, leaving the loop without buffers; a second set once it
    has them; and the run then goes on with the good ones."""
    real = native._native.loop_record_into
    refusals = []

    def checked(loop, data, ticks, count, bound):
        frozen = data.copy()
        frozen.flags.writeable = False
        for bad, kind in (((np.zeros(data.shape, np.float32), ticks, count), TypeError),
                          ((data, np.zeros(ticks.shape), count), TypeError),
                          ((frozen, ticks, count), ValueError),          # numpy: "... is read-only"
                          ((data[:-1], ticks, count), ValueError),
                          ((data, ticks, np.zeros(2, np.int64)), ValueError)):
            with pytest.raises(kind) as err:
                real(loop, *bad, bound)
            refusals.append(str(err.value))
        real(loop, data, ticks, count, bound)
        with pytest.raises(ValueError, match="has its buffers already"):
            real(loop, data, ticks, count, bound)
    monkeypatch.setattr(native._native, "loop_record_into", checked, raising=False)
    schedule = ([1, 2], [0, 0], [Link(1, 0, 0, 0), Link(0, 1, 1, 0)], True, [0, 1], 30, 1, None, None)
    compiled = run(MIXER[0], schedule, True, recording=True)
    assert len(refusals) == 5 and all("\n" not in r and r for r in refusals)
    assert any("loop_record_into: a buffer of float64" in r for r in refusals)
    assert compiled["sink_calls"] == 1 and compiled == dict(run(MIXER[0], schedule, False, recording=True),
                                                            compiled=True, sink_calls=1)


def _floats(pattern_bits) -> list:
    return [struct.unpack("<d", struct.pack("<Q", b))[0] for b in pattern_bits]


def test_a_recording_that_the_compiled_loop_writes_into_is_called_only_after_the_loop(mixer):
    schedule = ([1, 3], [0, 1], [Link(1, 0, 0, 0), Link(0, 1, 1, 0, 3)], False, [1, 0], 200, 1, None, None)
    compiled = run(mixer, schedule, True, recording=True)
    assert compiled["compiled"] and len(compiled["rows"]) == 201
    assert compiled["sink_calls"] == 1                      # the row at the stop, after the loop
    assert compiled == dict(run(mixer, schedule, False, recording=True), compiled=True, sink_calls=1)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(schedule=schedules())
def test_the_eager_compiled_loop_is_the_eager_python_loop(mixer, schedule):
    """``lazy=False``: every input set and every output fetched on every step, both ways."""
    python = run(mixer, schedule, compiled=False, lazy=False)
    compiled = run(mixer, schedule, compiled=True, lazy=False)
    assert compiled == dict(python, compiled=True)


def test_a_failing_step_stops_both_loops_at_the_same_point_with_the_same_error(mixer):
    schedule = ([1, 3], [0, 1], [Link(1, 0, 0, 0), Link(0, 1, 1, 0, 3)], False, [0, 1], 40, 2, "fail_at", (1, 22))
    python, compiled = run(mixer, schedule, False), run(mixer, schedule, True)
    assert python["ended"][0] == "FmuCallError" and "fmi2DoStep" in python["ended"][1]
    assert compiled == dict(python, compiled=True) and compiled["states"][1] == fmu_access.FAILED


def test_an_interrupt_held_inside_a_call_stops_both_loops_alike(mixer):
    schedule = ([2, 5], [0, 0], [Link(1, 0, 0, 0), Link(0, 0, 1, 0), Link(0, 4, 1, 1)], True, [1, 0], 50, 1,
                "log_at", (0, 17))
    python, compiled = run(mixer, schedule, False), run(mixer, schedule, True)
    assert python["ended"][0] == "KeyboardInterrupt" and python["rows"]
    assert compiled == dict(python, compiled=True)


def test_an_event_that_fails_stops_both_loops_alike(mixer):
    """An event on a variable the FMU refuses (fmi2SetReal of an output: fmi2Error)."""
    schedule = ([1, 2], [0, 0], [Link(1, 0, 0, 0), Link(0, 0, 1, 0)], False, [0, 1], 20, 1, None, None,
                [(0, 3, "u0", 1.0), (1, 6, "y0", 2.0)])
    python, compiled = run(mixer, schedule, False), run(mixer, schedule, True)
    assert python["ended"][0] == "FmuCallError" and "fmi2SetReal" in python["ended"][1]
    assert compiled == dict(python, compiled=True)


def test_a_nan_set_again_only_when_it_is_another_publications():
    """Inputs gathered from one output twice (not one slice) of a slower producer whose
    outputs are NaN: the Python loop's list comparison finds the same float objects equal
    and skips the set; a NaN of a new publication is set. The C loop decides the same."""
    schedule = ([5, 1], [0, 0], [Link(0, 0, 1, 0), Link(0, 0, 1, 1)], False, [0, 1], 20, 1, None, None)
    python = run(MIXER[0], schedule, False, params={0: {"ident": math.nan}})
    compiled = run(MIXER[0], schedule, True, params={0: {"ident": math.nan}})
    assert compiled == dict(python, compiled=True)
    sets = struct.unpack("<d", struct.pack("<Q", python["rows"][-1][1][len(OUTPUTS) + OUTPUTS.index("sets")]))[0]
    assert 0 < sets < 20                                # node 1's sets: some skipped, not all


@pytest.mark.parametrize("events", [[], [(1, 5, "ident", 7.0)]])
def test_a_stop_request_is_seen_at_the_next_step_as_in_python(events):
    """``interrupts.requested`` set while a row is recorded (the CLI's Ctrl-C): both loops
    stop before the next macro step, on a long run, also where a node's events come first."""
    schedule = ([1, 1], [0, 0], [Link(0, 0, 1, 0)], False, [0, 1], 100000, 1, None, None, events)
    python = run(MIXER[0], schedule, False, request_at=4)
    compiled = run(MIXER[0], schedule, True, request_at=4)
    assert python["ended"][0] == "KeyboardInterrupt" and python["steps"] == [5, 5]
    assert compiled == dict(python, compiled=True)


def test_a_progress_callback_that_raises_stops_both_loops_alike():
    def boom(fraction):
        raise KeyboardInterrupt
    schedule = ([1, 1], [0, 0], [], False, [0, 1], 5000, 4999, None, None)
    python, compiled = run(MIXER[0], schedule, False, progress=boom), run(MIXER[0], schedule, True, progress=boom)
    assert python["ended"][3] == -1 and python["steps"] == [2000, 2000]
    assert compiled == dict(python, compiled=True)


def test_no_sink_and_a_delay_longer_than_the_run():
    """Without a recorder nothing is kept for it; a delay of 2**60 ticks keeps no more than
    the run publishes (the ring is sized by both)."""
    for schedule in (([1, 1], [0, 0], [Link(0, 0, 1, 0)], False, [0, 1], 60, 2, None, None),
                     ([1, 1], [0, 0], [Link(0, 0, 1, 0, 2 ** 60)], False, [0, 1], 10, 1, None, None)):
        python, compiled = run(MIXER[0], schedule, False, sink=False), run(MIXER[0], schedule, True, sink=False)
        assert compiled == dict(python, compiled=True)
    assert compiled_loop._capacity(1, [2 ** 60], steps=10) == 16


def test_runs_that_need_python_are_told_why():
    node = Node("x", object(), 1)
    stepper = Stepper([node], [], 5, TPS)
    assert "is not an FMU instance" in compiled_loop.why_not(stepper)

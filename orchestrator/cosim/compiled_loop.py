"""``Stepper``'s loop in compiled code (``_loop.c``), where the schedule allows it.

It takes FMU instances (``fmu_access.FmuInstance``) exchanging only Real ports, without
jitter: the schedules of the paper's scenarios and of most foreign systems. A node's events
are applied here, by name, when the C loop reaches them (it stops before the node's step
and goes on from there).
It makes the calls the Python loop (``Stepper._loop``) makes, in the same order with the
same values (checked bit for bit, call for call, by tests/test_compiled_loop.py), without
the interpreter's cost per call: the master's own logic and the ctypes layer, about two
thirds of its time per macro step on the paper's schedules.

The C loop steps until a budget of macro steps or time is spent, handing each record row to
the sink as the Python loop does (or, where the sink is a run's ``recording.Recording``,
writing the rows into its arrays and calling it only for a row that diverges), and checks the signal handlers and ``interrupts.requested``
between steps as the Python loop does. An FMU that is not pythonfmu's is called without the
interpreter lock (as ctypes calls it), a pythonfmu FMU with it (it takes it anyway). When it
stops early (a call returned Error or worse, an interrupt is pending, the sink or a signal
handler raised, a stop was requested) or at the end, its state is taken
over by the ``Stepper`` (``_take_over``): step counts, the next point of every node, the inputs
applied, every queue of publications and the record position, so that ``record_stop`` and
the errors are those of the Python loop. ``ENABLED = False`` (``PIPO_COSIM_PYTHON_LOOP`` set,
or ``PIPO_COSIM_NO_NATIVE`` for every compiled helper) keeps every run in Python.

The specification handed to ``_native.loop_new`` is a flat int64 array, read in this order:
``n_nodes, n_cursors, n_rec, n_record, stop, ticks_per_second``; per cursor ``ring,
use_start, delay``; per node ``component, fmi2SetReal, fmi2DoStep, fmi2GetReal, n_in,
n_out, step, offset, ring capacity, contiguous, its cursor, a, b, n_groups, n_events``, the
ticks of its events, the value references in and out, then per group ``cursor, n_picks`` and its ``(input, output)``
position pairs; the order; per record entry ``cursor (-1: the node's applied inputs),
node, n_picks`` and its ``(slot, position)`` pairs.
"""
from __future__ import annotations

import ctypes
import math
import os
from array import array

import numpy as np

from . import fmu_access, interrupts, native
from .reads import n_points

ENABLED = not os.environ.get("PIPO_COSIM_PYTHON_LOOP")   # set: every run in the Python loop
_DONE, _BUDGET, _FAILED, _INTERRUPTED, _OVERFLOW, _EVENT, _REQUESTED = range(7)
_EXACT_TICKS = 1 << 53        # ticks and ticks per second below it: t / tps rounds once in C too
_FUNCTION = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
_MACRO_BUDGET = 2000          # macro steps per call at most: progress is reported between calls
_SECONDS_BUDGET = 0.02        # s per call at most (checked every 16 macro steps)


def why_not(stepper) -> str | None:
    """Why ``stepper`` must run in Python (None: it can run compiled)."""
    if not ENABLED or native._native is None:
        return "the compiled loop is off or not built"
    if stepper.stop >= _EXACT_TICKS or stepper.tps >= _EXACT_TICKS:
        return "its clock has 2**53 ticks or more (seconds would round differently in C)"
    for node in stepper.nodes:
        slave = node.slave
        if type(slave) is not fmu_access.FmuInstance:
            return f"{node.name} is not an FMU instance"
        if node.jitter:
            return f"{node.name} has jitter"
        if slave.state != fmu_access.INITIALISED or slave._in_n != len(node.inputs) or \
                slave._out_n != len(node.outputs):
            return f"{node.name} exchanges non-Real ports or is not initialised"
    return None


def _capacity(step: int, spans, steps: int) -> int:
    """Publications a ring of a node stepping ``step`` ticks keeps: a power of two above the
    most its slowest reader lags (``spans``: per reader, the ticks it may lag by), and never
    above what it can publish in the run (``steps``, and the initial publication)."""
    lag = min(max([span // step for span in spans], default=0) + 8, steps + 2)
    return 1 << max(3, lag.bit_length())


def _record_gap(stepper) -> int:
    """The longest stretch (ticks) between the recorder's reads of a history."""
    ticks = np.concatenate(([0], np.asarray(stepper.record_ticks, dtype=np.int64), [stepper.stop]))
    return int(np.diff(ticks).max())


def _cursors(stepper):
    """One cursor per queue of publications: ``{id(queue): index}`` and the cursors
    ``(ring, use_start, delay, queue)``, inputs first, then the recorded histories (none
    without a sink: nothing is recorded then)."""
    delay_of = {id(q): d for groups in stepper.in_groups for q, d, _ in groups}
    index, cursors = {}, []
    for p, groups in enumerate(stepper.out_groups):
        for q, use_start in groups:
            index[id(q)] = len(cursors)
            cursors.append((p, int(use_start), delay_of[id(q)], q))
    for p, hist in enumerate(stepper.history if stepper.sink is not None else ()):
        if hist is not None:
            index[id(hist)] = len(cursors)
            cursors.append((p, 0, 0, hist))
    return index, cursors


def build(stepper, reads, plan):
    """The C loop for ``stepper`` (see the module docstring for its specification) and the
    cursors' queues, in cursor order; ``plan``: ``Stepper.run``'s entries (their
    ``contiguous`` slices)."""
    nodes = stepper.nodes
    index, cursors = _cursors(stepper)
    spans = _spans(stepper, index, cursors)
    contiguous = {e.i: e.contiguous for e in plan}
    rec_plan = stepper._rec_plan if stepper.sink is not None else []
    spec = [len(nodes), len(cursors), len(rec_plan), len(stepper.record), stepper.stop, stepper.tps]
    for ring, use_start, delay, _ in cursors:
        spec += [ring, use_start, delay]
    masks, initial = [], []
    for i, node in enumerate(nodes):
        steps = n_points(node.step, node.offset, stepper.stop)
        spec += _node_spec(stepper, i, index, contiguous[i], _capacity(node.step, spans[i], steps))
        initial += [float(v) for v in node.initial_outputs]
        masks.append(fetch_plan(reads, i) if stepper.lazy and reads.applies(i) else None)
    spec += list(stepper.order)
    for q, idx, picks, _ in rec_plan:
        spec += [index[id(q)] if q is not None else -1, idx, len(picks)] + [v for pair in picks for v in pair]
    ticks = stepper.record_ticks if stepper.sink is not None else []
    loop = native._native.loop_new(np.array(spec, dtype=np.int64), np.array(initial, dtype=np.float64),
                                   np.array(ticks, dtype=np.int64), tuple(masks), fmu_access._PENDING_INTERRUPT,
                                   stepper.sink, stepper.lazy, interrupts,
                                   tuple(node.slave._python_fmu for node in nodes))
    buffers = getattr(stepper.sink, "buffers", None)     # a Recording: its rows written from C
    if buffers is not None and rec_plan:
        native._native.loop_record_into(loop, *buffers)
    return loop, [q for *_, q in cursors]


def _spans(stepper, index, cursors) -> list:
    """Per producer: how far (ticks) each of its readers may lag behind its publications."""
    nodes = stepper.nodes
    spans = [[] for _ in nodes]
    gap = _record_gap(stepper)
    for ring, _, _, q in cursors:
        if q is stepper.history[ring]:
            spans[ring].append(gap + nodes[ring].step)
    for dst, groups in enumerate(stepper.in_groups):
        for q, delay, _ in groups:
            ring = cursors[index[id(q)]][0]
            spans[ring].append(delay + max(nodes[dst].step, nodes[dst].offset) + 2 * nodes[ring].step)
    return spans


def calls_of(inst) -> list:
    """An instance's component and its fmi2SetReal, fmi2DoStep, fmi2GetReal addresses."""
    return [inst._c, address(inst._lib_set_real), address(inst._lib_do_step), address(inst._lib_get_real)]


def _node_spec(stepper, i: int, index, contiguous, capacity: int) -> list:
    """Node i's part of the specification (``contiguous``: its Entry's (queue, delay, a, b))."""
    node = stepper.nodes[i]
    inst, groups = node.slave, stepper.in_groups[i]
    spec = calls_of(inst) + [len(node.inputs), len(node.outputs), node.step, node.offset, capacity]
    spec += [1, index[id(contiguous[0])], contiguous[2], contiguous[3]] if contiguous else [0, -1, 0, 0]
    spec += [len(groups), len(node.events)] + [tick for tick, _, _ in node.events]
    spec += list(inst._in_vr)[:len(node.inputs)] + list(inst._out_vr)[:len(node.outputs)]
    for q, _, picks in groups:
        spec += [index[id(q)], len(picks)] + [v for pair in picks for v in pair]
    return spec


def fetch_plan(reads, i: int) -> tuple:
    """Node i's fetch plan for the C loop, which makes its fetch flags a block of
    ``reads.BLOCK`` steps at a time as it steps (the flags ``reads.needed`` gives; memory
    and set-up do not grow with the run): (int64 array: its step, offset, steps in the run,
    the stop, the number of readers, then each reader's step, offset, delay and whether it
    reads the step's start; the sorted record ticks, empty where it is not recorded)."""
    node, stop = reads.nodes[i], reads.stop
    spec = [node.step, node.offset, n_points(node.step, node.offset, stop), stop, len(reads.readers[i])]
    for j, delay, use_start in reads.readers[i]:
        spec += [reads.nodes[j].step, reads.nodes[j].offset, delay, int(use_start)]
    return array("q", spec), reads.record_ticks if i in reads.recorded else array("q")


def address(fn) -> int:
    """A ctypes function's address (for the C side to call)."""
    return ctypes.cast(fn, ctypes.c_void_p).value


def run(stepper, reads, plan, progress=None) -> None:
    """Step ``stepper`` to its stop time in compiled code; exceptions as the Python loop
    raises them, with its state taken over first (``stopped``: where it stopped, when the
    code that raises knows better than the C loop). ``progress(fraction)`` every 2000
    macro steps, as in Python."""
    loop, queues = build(stepper, reads, plan)
    stopped: dict = {}
    try:
        _step_all(stepper, loop, queues, progress, stopped)
    except BaseException:
        state = _take_over(stepper, loop, queues)
        if stopped:                                # an FMI call, an event or a ring
            stepper.time, stepper._raised_in = state["last_macro"], stopped["node"]
        else:                                      # the sink, a signal handler, Ctrl-C: between steps
            stepper.time = state["raised_at"] if state["raised_at"] >= 0 else state["t"]
            stepper._raised_in = -1
        raise
    _take_over(stepper, loop, queues)


def _step_all(stepper, loop, queues, progress, stopped: dict) -> None:
    run_loop, stop = native._native.loop_run, stepper.stop
    count = 0
    while True:       # the C loop checks the stop request (Ctrl-C, SIGTERM under the CLI) between steps
        code, done, t = run_loop(loop, _MACRO_BUDGET - count % _MACRO_BUDGET, _SECONDS_BUDGET)
        if progress is not None and done // _MACRO_BUDGET > count // _MACRO_BUDGET:
            progress(t / stop)
        count = done
        if code == _DONE:
            return
        if code == _REQUESTED:
            raise KeyboardInterrupt
        if code == _EVENT:
            _apply_events(stepper, loop, t, stopped)
        elif code != _BUDGET:
            _raise_stop(stepper, loop, code, stopped)


def _apply_events(stepper, loop, t: int, stopped: dict) -> None:
    """A node's events due at tick ``t`` (all with ticks up to it), by name, as the Python
    loop applies them before the node's step; a failure there raises as it does there."""
    i, k, last_time = native._native.loop_event(loop)
    node = stepper.nodes[i]
    if not math.isnan(last_time):
        node.slave.time = last_time            # as the Python loop's instance has it: in its messages
    stopped["node"] = i
    while k < len(node.events) and node.events[k][0] <= t:
        _, var, value = node.events[k]
        node.slave.set_value(var, value)
        k += 1
    stopped.clear()
    native._native.loop_events_applied(loop, i, k)


def _raise_stop(stepper, loop, code: int, stopped: dict) -> None:
    """Raise what the Python loop raises where the C loop stopped."""
    state = native._native.loop_state(loop)
    i = state["failed_node"]
    stopped["node"] = i
    if code == _OVERFLOW:
        raise RuntimeError(f"compiled loop: the publication ring of {stepper.nodes[i].name} overflowed")
    if code == _INTERRUPTED:
        fmu_access._raise_pending_interrupt()
        raise KeyboardInterrupt
    slave = stepper.nodes[i].slave
    if not math.isnan(state["nodes"][i]["last_time"]):
        slave.time = state["nodes"][i]["last_time"]
    slave._check(_FUNCTION[state["failed_call"]], state["failed_status"])
    raise RuntimeError(f"compiled loop: {stepper.nodes[i].name}'s status {state['failed_status']} raised nothing")


def _take_over(stepper, loop, queues) -> dict:
    """The C loop's state into ``stepper`` (and the instances' times); returns it."""
    state = native._native.loop_state(loop)
    stepper._nxt = [n["nxt"] for n in state["nodes"]]
    for i, n in enumerate(state["nodes"]):
        stepper.steps[i] = n["steps"]
        stepper.applied[i] = n["applied"]
        if not math.isnan(n["last_time"]):
            stepper.nodes[i].slave.time = n["last_time"]
    for q, entries in zip(queues, state["cursors"]):
        q.clear()
        q.extend((stamp, values) for _, stamp, values in entries)
    stepper._rec_pos = state["rec_pos"]
    return state


"""The lazy stepping loop (inputs set only when changed, outputs fetched only when read,
orchestrator/reads.py) against the eager one (every set and fetch on every step).

Reference: the eager loop itself (``Stepper(lazy=False)``), the algorithm as specified. The
mock slaves publish a value unique to the instance, the step and the inputs it saw, so any
publication the lazy loop failed to fetch but somebody reads shows up as a difference.
"""
from __future__ import annotations

import math
from array import array

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from orchestrator.cosim import native
from orchestrator.cosim.algorithm import Link, Node, Stepper
from orchestrator.cosim.compiled_loop import fetch_plan
from orchestrator.cosim.reads import BLOCK, ReadPlan, n_points


class Counting:
    """Outputs depend on the instance, its step end and every input it holds."""

    def __init__(self, ident, n_out):
        self.ident = ident
        self.n_out = n_out
        self.inputs = []
        self.out = [0.0] * n_out
        self.seen = []
        self.n_set = self.n_get = 0

    def set_value(self, name, value):
        self.inputs = [value] + self.inputs[1:]

    def set_inputs(self, values):
        self.n_set += 1
        self.inputs = list(values)

    def do_step(self, t, h):
        self.seen.append((round(t * 1e6), round(h * 1e6), tuple(self.inputs)))
        base = self.ident * 1e6 + round((t + h) * 1e6) + 1e-3 * math.fsum(self.inputs)
        self.out = [base + p * 0.5 for p in range(self.n_out)]

    def get_outputs(self):
        self.n_get += 1
        return list(self.out)


def _run(spec, lazy):
    steps, offsets, links, gs, order, stop, rec_step, events = spec[:8]
    jitter = spec[8] if len(spec) > 8 else 0
    n = len(steps)
    n_in = [sum(1 for ln in links if ln.dst == i) for i in range(n)]
    nodes = [Node(f"n{i}", Counting(i + 1, 2), steps[i], offsets[i], [f"in{k}" for k in range(n_in[i])],
                  ["y0", "y1"], [0.0, 0.0], [e for e in events if e[1] == f"in0@{i}"]) for i in range(n)]
    if jitter and offsets[0] == 0 and 2 * jitter < steps[0]:
        nodes[0].jitter, nodes[0].jitter_seed = jitter, 7
    for node in nodes:
        node.events = [(tick, "in0", value) for tick, _, value in node.events]
    record = [(f"n{i}.y{p}", "out", i, p) for i in range(n) for p in range(2)]
    record += [(f"n{i}.in{p}", "in", i, p) for i in range(n) for p in range(n_in[i])]
    ticks = list(range(0, stop + 1, rec_step))
    if ticks[-1] != stop:
        ticks.append(stop)
    rows = []
    stepper = Stepper(nodes, links, stop, 10 ** 6, gs, order, record, ticks, lambda k, v: rows.append((k, v)),
                      lazy=lazy)
    stepper.run()
    return [node.slave for node in nodes], rows, stepper


@st.composite
def schedules(draw):
    n = draw(st.integers(2, 4))
    steps = [draw(st.integers(1, 7)) for _ in range(n)]
    offsets = [draw(st.sampled_from([0, 0, 1, 2, 5])) for _ in range(n)]
    links = []
    for dst in range(n):
        for k in range(draw(st.integers(0, 2))):
            links.append(Link(draw(st.integers(0, n - 1)), draw(st.integers(0, 1)), dst, k,
                              draw(st.sampled_from([0, 0, 1, 3, 8]))))
    gs = draw(st.booleans())
    order = draw(st.permutations(list(range(n))))
    stop = draw(st.integers(1, 60))
    rec_step = draw(st.integers(1, 9))
    events = []
    if draw(st.booleans()):
        i = draw(st.integers(0, n - 1))
        if any(ln.dst == i for ln in links):
            events = [(draw(st.integers(0, stop)), f"in0@{i}", 0.25)]
    jitter = draw(st.sampled_from([0, 0, 0, 1, 2]))
    return steps, offsets, links, gs, order, stop, rec_step, sorted(events), jitter


SDOF_LIKE = ([1, 10, 1], [0, 0, 0], [Link(0, 0, 1, 0), Link(1, 0, 2, 0), Link(1, 1, 2, 1), Link(2, 0, 0, 0),
                                     Link(2, 1, 0, 1)], True, [0, 1, 2], 200, 10, [])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(schedules())
@example(SDOF_LIKE)
@example(([3, 2], [5, 0], [Link(0, 1, 1, 0, 8), Link(1, 0, 0, 0, 1)], False, [1, 0], 37, 4, []))
@example(([1, 7], [0, 2], [Link(1, 0, 0, 0, 3)], True, [0, 1], 7, 9, [(3, "in0@0", 0.25)]))
def test_lazy_loop_sees_what_the_eager_loop_sees(spec):
    eager, rows_e, st_e = _run(spec, lazy=False)
    lazy, rows_l, st_l = _run(spec, lazy=True)
    assert st_l.steps == st_e.steps
    assert rows_l == rows_e
    for a, b in zip(lazy, eager):
        assert a.seen == b.seen
        assert a.n_get <= b.n_get and a.n_set <= b.n_set


def test_lazy_loop_skips_on_the_paper_schedule():
    """Plant and actuator at 1e-4 s, controller at 1e-3 s, recorder at 1e-3 s: the plant's
    outputs are read by the controller and the recorder (2 of every 10 steps), the
    actuator's command changes once in 10 steps."""
    (plant, controller, actuator), _, st_l = _run(SDOF_LIKE, lazy=True)
    assert st_l.steps == [200, 20, 200]
    # Gauss-Seidel: the controller at T reads the plant step that starts at T (T = 0, 10 ..
    # 190), the recorder at T the step that ends at T (T = 10 .. 200; at 0 the initial value)
    assert plant.n_get == 20 + 20
    assert actuator.n_get == 200              # the plant reads it every step
    assert actuator.n_set == 20               # only when the controller published


def test_read_plan_counts_points_like_the_loop():
    for step, offset, stop in [(3, 0, 10), (3, 2, 10), (3, 10, 10), (3, 12, 10), (1, 0, 1), (7, 3, 4)]:
        _, _, stepper = _run(([step, 1], [offset, 0], [], False, [0, 1], stop, 1, []), lazy=True)
        assert stepper.steps[0] == n_points(step, offset, stop)


def test_read_plan_blocks_join_up():
    """Masks computed in blocks equal the mask computed in one piece."""
    _, offsets, links, gs, order, stop, rec, _ = SDOF_LIKE
    nodes = [Node(f"n{i}", None, s, o, [], []) for i, (s, o) in enumerate(zip([1, 10, 1], offsets))]
    plan = ReadPlan(nodes, links, stop, gs, order, [0, 1, 2], range(0, stop + 1, rec))
    for i in range(3):
        whole = plan.needed(i, 0, 10 ** 6)
        parts = b"".join(plan.needed(i, k, k + 7) for k in range(0, len(whole), 7))
        assert parts == whole and len(whole) == n_points(nodes[i].step, 0, stop)


def test_jitter_fetches_every_step():
    nodes = [Node("a", None, 10, 0, [], [], jitter=2), Node("b", None, 10, 0, [], [])]
    plan = ReadPlan(nodes, [Link(0, 0, 1, 0)], 100, False, [0, 1])
    assert not plan.applies(0) and not plan.applies(1)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(min_value=-(1 << 62), max_value=1 << 62), max_size=60))
def test_the_plans_record_ticks_are_sorted_each_once_as_sorted_set_gives_them(ticks):
    """``sets.sorted_once`` (``np.unique`` without its numpy.ma import) is
    ``sorted(set(ticks))``: duplicates, any order, none or one."""
    import numpy as np

    from orchestrator.cosim.sets import sorted_once
    assert sorted_once(np.asarray(ticks, dtype=np.int64)).tolist() == sorted(set(ticks))


def _plan_of(spec):
    steps, offsets, links, gs, order, stop, rec_step = spec[:7]
    nodes = [Node(f"n{i}", None, s, o, [], []) for i, (s, o) in enumerate(zip(steps, offsets))]
    ticks = list(range(0, stop + 1, rec_step)) + [stop]
    return ReadPlan(nodes, links, stop, gs, order, [i for i in range(len(nodes)) if i % 2 == 0], ticks)


@pytest.mark.skipif(native._native is None, reason=native.describe())
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(schedules(), st.integers(1, 9))
@example(SDOF_LIKE + (0,), 7)
def test_the_compiled_loops_fetch_flags_are_the_read_plans(spec, piece):
    """``_native.fetch_mask`` (the flags the C loop makes a block at a time as it steps,
    from ``compiled_loop.fetch_plan``) against ``ReadPlan.needed`` (numpy), the reference:
    every node of random schedules (offsets, delays, Gauss-Seidel starts, recorded or not),
    whole and in pieces that start anywhere."""
    plan = _plan_of(spec)
    for i, node in enumerate(plan.nodes):
        total = n_points(node.step, node.offset, plan.stop)
        whole = bytes(plan.needed(i, 0, total + 5))
        assert native._native.fetch_mask(*fetch_plan(plan, i), 0, total + 5) == whole
        joined = b"".join(native._native.fetch_mask(*fetch_plan(plan, i), k, k + piece) for k in range(0, total, piece))
        assert joined == whole


@pytest.mark.skipif(native._native is None, reason=native.describe())
def test_the_fetch_flags_over_several_blocks_are_the_read_plans():
    """A run of 3 blocks of ``reads.BLOCK`` steps and more, pieces across the block ends."""
    links = [Link(0, 0, 1, 0, 3), Link(1, 0, 0, 0, 0), Link(2, 0, 0, 1, 7), Link(0, 0, 2, 0, 11)]
    nodes = [Node("a", None, 1, 0, [], []), Node("b", None, 7, 3, [], []), Node("c", None, 10, 0, [], [])]
    stop = 3 * BLOCK + 17
    plan = ReadPlan(nodes, links, stop, True, [0, 1, 2], [0, 2], range(0, stop + 1, 13))
    for i in range(3):
        whole = bytes(plan.needed(i, 0, stop))
        assert native._native.fetch_mask(*fetch_plan(plan, i), 0, stop) == whole and 0 < sum(whole) < len(whole)
        for k0 in (BLOCK - 5, 2 * BLOCK - 1, 3 * BLOCK):
            assert native._native.fetch_mask(*fetch_plan(plan, i), k0, k0 + 40) == bytes(plan.needed(i, k0, k0 + 40))


@pytest.mark.skipif(native._native is None, reason=native.describe())
def test_fetch_flags_near_the_largest_planned_clock_and_a_malformed_plan():
    """A clock of 2**60 ticks (a plan is exact while twice the longest time is below 2**62)
    with delays of 2**59: no overflow, the same flags as numpy's; a plan that is not one is
    refused with ValueError, not read past its end."""
    big = 1 << 60
    links = [Link(0, 0, 1, 0, 1 << 59), Link(1, 0, 0, 0, 3)]
    nodes = [Node("a", None, big // 4, 0, [], []), Node("b", None, big // 3, 5, [], [])]
    plan = ReadPlan(nodes, links, big, True, [0, 1], [0], [0, big // 2, big])
    assert plan.exact
    for i in range(2):
        assert native._native.fetch_mask(*fetch_plan(plan, i), 0, 100) == bytes(plan.needed(i, 0, 100))
    spec, rec = fetch_plan(plan, 0)
    for bad in (spec[:-1], array("q", [0] + list(spec[1:])), array("q", list(spec[:4]) + [5] + list(spec[5:])),
                array("q", list(spec[:2]) + [spec[2] + 1] + list(spec[3:])),      # steps not the schedule's
                array("q", list(spec[:3]) + [1 << 61] + list(spec[4:]))):         # a clock past the plan's

        with pytest.raises(ValueError, match="malformed fetch plan"):
            native._native.fetch_mask(bad, rec, 0, 10)

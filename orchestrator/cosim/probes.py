"""Schedule probes: the stepping algorithm run with time-stamp slaves in place of the FMUs.

A probe asks what the schedule itself does to a signal on its way around a loop (delays,
holds, the master's lag), independent of any model. ``run_probe`` gives every node a mock
slave from ``make(node index, node, is_origin)`` and steps the real ``Stepper`` over the
span ``probe_span`` gives; the mocks keep what they saw, and what they saw from the tick
it returns on is the schedule's steady state:

- a schedule without jitter repeats itself every ``period`` ticks (the least common
  multiple of the steps) once every node has passed its offset; what a stamp meets on its
  way round the loop is then the same in every period. The probe settles for twice the
  time a stamp takes to pass every node and link once (each step, each delay, the largest
  offset), then runs ``STEADY_PERIODS`` periods and once more that passage, so that what
  was sent in the steady stretch has come back, all in whole periods: a mean over them is
  the steady mean itself, with no part of a period over- or under-counted;
- a jittered schedule, or one whose period is too long for that: ``horizon_steps`` times
  the longest step or delay (jittered: at most the stop time, or four passages round the
  loop where that is longer), the second half of it.

The probe steps past the run's stop time where the loop's passage needs it: the schedule's
delay is its own, and a run shorter than it (a latency of 20 s in a 10 s run) is told so by
the study, not given the part of the delay its stop time cuts off.

A probe's answer depends on the schedule alone, so ``memo`` keeps the answers of the
latest schedules in this process: a sweep over gains, or a run's theory and its summary,
probe a schedule once.
"""
from __future__ import annotations

import math

from .algorithm import Node, Stepper

STEADY_PERIODS = 2        # whole periods of a regular schedule in its steady stretch


def loop_inputs(links, origin: int, through_loop: bool = True) -> list:
    """Input positions of node ``origin`` fed by the loop: by nodes its outputs reach
    (``through_loop``), or by any node."""
    reach = {origin}
    changed = through_loop
    while changed:
        changed = False
        for ln in links:
            if ln.src in reach and ln.dst not in reach:
                reach.add(ln.dst)
                changed = True
    return sorted({ln.dst_pos for ln in links if ln.dst == origin and (not through_loop or ln.src in reach)})


def probe_span(nodes, links, stop: int, horizon_steps: int) -> tuple:
    """(horizon, steady) in ticks: how far to step the schedule, and from which tick on what
    the mocks see is the steady state (the module docstring; half the horizon, which may
    fall between two ticks, where the schedule's period does not serve). The long probe
    steps ``horizon_steps`` longest steps or delays; a jittered one at most the run's
    ``stop`` or, where the loop's passage is longer, four passages."""
    longest = max(max(n.step for n in nodes), max((ln.delay for ln in links), default=0))
    around = max(n.offset for n in nodes) + sum(n.step for n in nodes) + sum(ln.delay for ln in links)
    horizon = horizon_steps * longest
    if any(n.jitter for n in nodes):
        horizon = min(horizon, max(stop, 4 * around))
        return horizon, horizon / 2
    period = math.lcm(*(n.step for n in nodes))
    settle = -(-2 * around // period) * period
    span = settle + STEADY_PERIODS * period + -(-around // period) * period
    if span > horizon:
        return horizon, horizon / 2
    return span, settle


def run_probe(nodes, links, origin: int, stop: int, ticks_per_second: int, gauss_seidel: bool, order,
              make, horizon_steps: int) -> tuple:
    """(mock slaves, the tick their steady state starts) after stepping the schedule with
    mocks over ``probe_span``."""
    horizon, steady = probe_span(nodes, links, stop, horizon_steps)
    mocks = []
    for i, n in enumerate(nodes):
        mock = make(i, n, i == origin)
        mocks.append(Node(n.name, mock, n.step, n.offset, n.inputs, n.outputs, list(mock.out), [],
                          n.jitter, n.jitter_seed))
    Stepper(mocks, links, horizon, ticks_per_second, gauss_seidel, order).run()
    return [m.slave for m in mocks], steady


_MEMO: dict = {}
MEMO_SIZE = 64


def schedule_key(nodes, links, origin: int, stop: int, ticks_per_second: int, gauss_seidel: bool, order) -> tuple:
    """What a probe of this schedule sees: every node's name, step, offset, ports (a
    probe may pass a stamp from an input to the output of the same role) and jitter, every
    link, the origin, the stop time, the time base, the algorithm and the order (not the
    FMUs, their parameters or events, which a probe replaces)."""
    return (tuple((n.name, n.step, n.offset, tuple(n.inputs), tuple(n.outputs), n.jitter, n.jitter_seed)
                  for n in nodes),
            tuple((ln.src, ln.src_pos, ln.dst, ln.dst_pos, ln.delay) for ln in links),
            origin, stop, ticks_per_second, gauss_seidel, repr(order))


def memo(key: tuple, compute):
    """``compute()``, or its value for the same ``key`` from before (the latest
    ``MEMO_SIZE`` keys are kept)."""
    if key in _MEMO:
        return _MEMO[key]
    value = compute()
    if len(_MEMO) >= MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[key] = value
    return value

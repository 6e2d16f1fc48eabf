"""Effective delay around the feedback loop, computed by the stepping algorithm itself.

The scenario's schedule (step sizes, phase offsets, delays, Jacobi or Gauss-Seidel) is run
with time-stamp slaves in place of the FMUs: the loop's origin (the instance of the
analysis signal, the plant) publishes on every output the time at the end of its step;
every other instance passes on the oldest stamp among its inputs, as a sample-and-hold
(what the ideal actuator does, and what the controller does with the sample it takes). At
each of its steps the origin measures the age ``t - stamp`` of the oldest stamp reaching
its inputs. The mean age over a steady stretch is the effective loop delay: configured
latency, plus the master's lag, plus the mean hold of each sampler (half its period for a
staircase seen at finer steps). At low frequency it is the loop's extra phase lag divided
by the frequency (a ZOH's classic T/2 equivalent delay). The plant's own hold is not
counted: it extrapolates ``u`` with the slope ``du`` over its step.
"""
from __future__ import annotations

import math

from .probes import loop_inputs, memo, run_probe, schedule_key


class _StampSlave:
    def __init__(self, n_in, n_out, origin, loop_inputs):
        self.origin = origin
        self.loop_inputs = loop_inputs
        self.values = [math.nan] * n_in
        self.out = [0.0 if origin else math.nan] * n_out
        self.ages = []

    def set_value(self, name, value):
        pass

    def set_inputs(self, values):
        self.values = values

    def do_step(self, t, h):
        stamps = [self.values[p] for p in self.loop_inputs] if self.origin else self.values
        finite = [s for s in stamps if not math.isnan(s)]
        oldest = min(finite) if len(finite) == len(stamps) and finite else math.nan
        if self.origin:
            if not math.isnan(oldest):
                self.ages.append((t, t - oldest))
            self.out = [t + h] * len(self.out)
        else:
            self.out = [oldest] * len(self.out)

    def get_outputs(self):
        return self.out


def loop_delay(nodes, links, origin: int, ticks_per_second: int, stop: int, gauss_seidel: bool, order) -> float | None:
    """Mean loop delay (s) seen by node ``origin``; None if no loop returns to it."""
    key = ("loop delay",) + schedule_key(nodes, links, origin, stop, ticks_per_second, gauss_seidel, order)
    return memo(key, lambda: _loop_delay(nodes, links, origin, ticks_per_second, stop, gauss_seidel, order))


def _loop_delay(nodes, links, origin, ticks_per_second, stop, gauss_seidel, order):
    inputs = loop_inputs(links, origin)
    if not inputs:
        return None
    slaves, steady_from = run_probe(nodes, links, origin, stop, ticks_per_second, gauss_seidel, order,
                                    lambda i, n, is_origin: _StampSlave(len(n.inputs), len(n.outputs), is_origin,
                                                                        inputs),
                                    horizon_steps=100)
    steady = [a for t, a in slaves[origin].ages if t >= steady_from / ticks_per_second]
    if not steady:
        return None
    mean = math.fsum(steady) / len(steady)
    # the ages are float differences of tick times: a loop without delay may come out as
    # -4e-20 s, which is 0 (a millionth of a tick is no delay the clock can hold)
    return 0.0 if abs(mean) * ticks_per_second < 1e-6 else mean

"""Named measures of a run, for expectations: the master's own and a registry for a study's.

A ``Measure`` computes one value from a ``RunView`` (the recorded signals, the summary, the
study's reference signals if any). The master's measures are general: signal statistics on
the output grid and the run's own facts. A study passes its own (``registry(GENERAL,
its_measures)``); the master looks every name up there and knows nothing of what they mean.
A measure that cannot be computed raises ``NotComputable`` with the reason, which becomes a
failed expectation, never a crash.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Callable

import numpy as np

from .run import STATUSES


class NotComputable(Exception):
    """The measure has no value for this run; the message says why."""


class Arg(str, Enum):
    SIGNAL = "signal"                 # a recorded signal, "instance.variable"
    SIGNAL_OR_REFERENCE = "signal or 'reference'"   # another signal, or the same one in the reference
    FRACTION = "fraction"             # a number in (0, 1)
    SECONDS = "seconds"               # a number >= 0 (s)
    MODE = "mode number"              # an integer >= 1


class Value(str, Enum):
    NUMBER = "number"
    BOOLEAN = "boolean"
    TEXT = "text"


OF_SIGNAL = "of the signal"                    # a measure's unit: its first argument's (a signal)
OF_ANALYSIS = "of the analysis signal"         # a measure's unit: the scenario's [analysis] signal's


@dataclass(frozen=True)
class Measure:
    name: str
    unit: str                         # "-", "s", "m", OF_SIGNAL, OF_ANALYSIS (and a note after it)
    doc: str
    compute: Callable                 # (view, *args) -> value
    params: tuple = ()                # ((name, Arg), ...)
    optional: int = 0                 # how many trailing params may be left out
    value: Value = Value.NUMBER
    any_run: bool = False             # computable on a run that did not complete
    nonnegative: bool = False         # never below 0: a magnitude, a time
    values: tuple = ()                # the values a text measure takes (() for any)

    def signature(self) -> str:
        return self.name + (f"({', '.join(p for p, _ in self.params)})" if self.params else "")

    def unit_of(self, args: tuple, units: dict, analysis_signal: str = "") -> str | None:
        """The unit of this measure's value for ``args``: its own ("-" for none), or the
        unit in ``units`` ({"instance.variable": unit}) of the signal it is of; None where
        that signal declares none."""
        if self.unit.startswith(OF_ANALYSIS):
            return units.get(analysis_signal)
        if self.unit == OF_SIGNAL:
            return units.get(args[0]) if args else None
        return self.unit


def registry(*groups) -> dict:
    """{name: Measure} of several groups (lists of measures); a name given twice is a bug."""
    out = {}
    for group in groups:
        for m in (group.values() if isinstance(group, dict) else group):
            if m.name in out:
                raise ValueError(f"measure '{m.name}' is defined twice")
            out[m.name] = m
    return out


@dataclass
class RunView:
    """What a measure may read: ``time`` (s), ``signals`` {"instance.variable": array},
    ``summary`` (as summary.json), ``reference`` (the study's reference signals on the same
    time grid, or None), the scenario and its FMU files (for golden comparisons)."""

    time: np.ndarray
    signals: dict
    summary: dict
    reference: dict | None = None
    scenario: object = None
    fmu_paths: dict = field(default_factory=dict)

    @property
    def base_dir(self) -> Path:
        return self.scenario.base_dir() if self.scenario is not None else Path.cwd()

    def signal(self, name: str) -> np.ndarray:
        if name not in self.signals:
            raise NotComputable(f"'{name}' was not recorded")
        x = np.asarray(self.signals[name], float)
        if not len(x):
            raise NotComputable(f"'{name}' has no samples")
        return x

    def window(self, name: str, start: float = 0.0) -> np.ndarray:
        """A signal's samples at t >= ``start`` (s)."""
        x = self.signal(name)
        mask = np.asarray(self.time) >= start
        if not mask.any():
            raise NotComputable(f"no sample of '{name}' at or after t = {start:g} s")
        return x[mask]


def _peak(view, name, start=0.0):
    return float(np.max(np.abs(view.window(name, start))))


def _rms(view, name, start=0.0):
    x = view.window(name, start)
    return float(np.sqrt(np.mean(x * x)))


def _final(view, name):
    return float(view.signal(name)[-1])


SETTLED_TAIL = 0.05      # the share of the run's time that must stay in the band at its end: less is still moving


def settling_time(t, x, band: float = 0.02) -> float:
    """The earliest time (s) after which ``|x - x_final|`` stays within ``band`` times its
    largest value over the run (x_final: the last sample). For a step from rest this is
    the usual 2 % settling time; for a decaying oscillation, the time its envelope falls to
    2 % of the largest deviation. NotComputable where it is inside only over the last
    ``SETTLED_TAIL`` of the run's time: any signal that moves smoothly is near its last sample
    just before it, so a response still ringing at the end would seem to settle then."""
    dev = np.abs(np.asarray(x, float) - x[-1])
    top = float(np.max(dev))
    if top == 0.0:
        return float(t[0])
    outside = np.nonzero(dev > band * top)[0]
    first_inside = int(outside[-1]) + 1
    if first_inside >= len(x) - 1 or t[first_inside] > t[0] + (1.0 - SETTLED_TAIL) * (t[-1] - t[0]):
        raise NotComputable(f"does not settle within {band:.3g} of its largest deviation before the last "
                            f"{SETTLED_TAIL * 100:g} % of the run: too late to tell from a response still moving "
                            "at its end")
    return float(t[first_inside])


def _settling(view, name, band=0.02):
    return settling_time(view.time, view.signal(name), band)


def overshoot(x) -> float:
    """How far x goes past its final value, in the direction it moved from its first value,
    as a fraction of that change (0.1 = 10 %); 0 when it never passes the final value."""
    x = np.asarray(x, float)
    change = x[-1] - x[0]
    if change == 0.0:
        raise NotComputable("the first and last samples are equal: overshoot is defined for a step-like change")
    past = np.max((x - x[-1]) * math.copysign(1.0, change))
    return float(max(past, 0.0) / abs(change))


def _overshoot(view, name):
    return overshoot(view.signal(name))


def _difference(view, name, other):
    x = view.signal(name)
    if other == "reference":
        if not view.reference or name not in view.reference:
            why = (view.summary or {}).get("reference_not_made")
            raise NotComputable(f"this run has no reference for '{name}'" + (f" ({why})" if why else ""))
        y = np.asarray(view.reference[name], float)
    else:
        y = view.signal(other)
    n = min(len(x), len(y))
    if not n:
        raise NotComputable("no common samples")
    return float(np.max(np.abs(x[:n] - y[:n])))


def _summary_value(key, unit, doc, value=Value.NUMBER, nonnegative=False, values=()):
    def compute(view):
        v = view.summary.get(key)
        if v is None:
            raise NotComputable(f"the summary has no {key}")
        return v
    return Measure(key, unit, doc, compute, value=value, any_run=True, nonnegative=nonnegative, values=values)


_SIG = (("signal", Arg.SIGNAL),)
_FROM = (("start_s", Arg.SECONDS),)

GENERAL = registry([
    Measure("peak", OF_SIGNAL, "largest |value| (from start_s, default 0)", _peak, _SIG + _FROM, 1, nonnegative=True),
    Measure("rms", OF_SIGNAL, "root mean square over the output grid (from start_s, default 0)",
            _rms, _SIG + _FROM, 1, nonnegative=True),
    Measure("final", OF_SIGNAL, "the last recorded value", _final, _SIG),
    Measure("settling_time", "s", "time after which |x - final| stays within band (default 0.02) of its largest "
            "value", _settling, _SIG + (("band", Arg.FRACTION),), 1, nonnegative=True),
    Measure("overshoot", "-", "how far past the final value, as a fraction of the change from the first value",
            _overshoot, _SIG, nonnegative=True),
    Measure("max_abs_difference", OF_SIGNAL, "largest |signal - other| on the output grid; other = "
            "'reference': the same signal in the study's reference", _difference,
            _SIG + (("other", Arg.SIGNAL_OR_REFERENCE),), nonnegative=True),
    _summary_value("status", "-", f"how the run ended: {', '.join(STATUSES)}", Value.TEXT, values=STATUSES),
    _summary_value("simulated_until", "s", "the last recorded time", nonnegative=True),
    _summary_value("wall_time_s", "s", "wall time of the stepping loop", nonnegative=True),
])

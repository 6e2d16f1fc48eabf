"""Exact time base: every time in a scenario becomes an integer number of ticks.

Times are read to ``fractions.Fraction`` (``read_time``) from what the user typed:

- a number or decimal text, in seconds (``1e-4`` is exactly 1/10000), or with a unit:
  ``"10 ms"``, ``"250 us"``, ``"2 s"``;
- a fraction ``"1/700"`` (seconds, a unit may follow: ``"1/3 ms"``);
- a rate ``"700 Hz"``, ``"1.5 kHz"``: the period 1/f s, only where a period is meant (a
  step size or the output interval; ``period=True``).

A time written as a decimal is *typed*: it may carry the noise of a float
(``0.0071428571428571435``), so a scenario's time resolution applies to it (``snap``).
Fractions, rates and exact ``Fraction`` values (a sweep's computed grid) are exact by
notation and never snapped.

The clock's resolution is the least common multiple of all denominators, so every step
size, delay, phase offset, event time and output interval is a whole number of ticks and
communication points meet exactly, with no accumulated floating-point time (as libcosim's
integer clock). Its size is bounded by ``MAX_TICKS_PER_SECOND``; ``clock_for`` names the
value that would exceed it. Seconds passed to FMUs are computed as
``ticks / ticks_per_second`` each time, never summed.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from decimal import Decimal, localcontext
from fractions import Fraction

from .units import PREFIXES, exact

_EXACT = 1 << 53          # integers below it are doubles exactly

MAX_TICKS_PER_SECOND = 10 ** 15
DEFAULT_RESOLUTION = Fraction(1, 10 ** 6)   # s: delays, offsets and jitter without [simulation] time_resolution
SUGGEST_RELATIVE = 1e-9                     # a decimal this close to a simple fraction gets it suggested
SUGGEST_DIGITS = 9                          # ... when written with at least this many significant digits
SUGGEST_DENOMINATOR = 10 ** 5               # ... and the fraction's denominator is at most this

_NUMBER = r"[0-9.]+(?:[eE][+-]?[0-9]+)?"
_TIME = re.compile(rf"^([+-]?{_NUMBER})(?:\s*/\s*({_NUMBER}))?\s*(s|ms|us|µs)?$")
_RATE = re.compile(rf"^([+-]?{_NUMBER})\s*(hz|khz)$", re.IGNORECASE)
UNITS = {None: Fraction(1), "s": Fraction(1), **{p + "s": PREFIXES[p] for p in ("m", "u", "µ")}}   # _TIME's
RATES = {"hz": Fraction(1), "khz": Fraction(1000)}


@dataclass(frozen=True)
class TypedTime:
    """A time as read: ``value`` (s, exact), ``text`` as written, ``decimal``: written as a
    decimal number (so a time resolution applies to it)."""

    value: Fraction
    text: str
    decimal: bool


def _hint(period: bool) -> str:
    return ("seconds: a number, 'a/b', '10 ms', '250 us' or a rate such as '700 Hz'" if period
            else "seconds: a number, 'a/b', '10 ms' or '250 us'")


def read_time(value, what: str, period: bool = True) -> TypedTime:
    """A time (s) from a number, ``Fraction`` or text; ``what`` names the field in messages.

    ``period``: a rate ("700 Hz") is accepted as its period; elsewhere a rate is refused
    with the time it would be. Raises ``ValueError`` with a one-line message."""
    bad = ValueError(f"{what}: expected {_hint(period)}, got "
                     + (str(value).lower() if isinstance(value, bool) else repr(value)))     # as TOML writes it
    if isinstance(value, bool):
        raise bad
    if isinstance(value, Fraction):
        return TypedTime(value, str(value), False)
    if isinstance(value, int):
        return TypedTime(Fraction(value), str(value), False)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise bad
        return TypedTime(Fraction(repr(value)), repr(value), True)
    if not isinstance(value, str):
        raise bad
    text = value.strip()
    rate = _RATE.match(text)
    if rate:
        try:
            f = exact(rate.group(1)) * RATES[rate.group(2).lower()]
        except ValueError:
            raise bad from None
        if f <= 0:
            raise bad
        if not period:
            raise ValueError(f"{what}: {value!r} is a rate, not a time; write seconds, e.g. "
                             f"'{_ms(1 / f)}' or '1/{f}'")
        return TypedTime(1 / f, text, False)
    m = _TIME.match(text)
    if not m:
        raise bad
    try:
        number = exact(m.group(1))
        if m.group(2) is not None:
            number /= exact(m.group(2))
    except (ValueError, ZeroDivisionError):
        raise bad from None
    return TypedTime(number * UNITS[m.group(3)], text, m.group(2) is None)


def parse_time(value, what: str, period: bool = True) -> Fraction:
    """Seconds as an exact Fraction (``read_time``'s value)."""
    return read_time(value, what, period).value


def _ms(t: Fraction) -> str:
    return f"{float(t) * 1e3:.6g} ms"


def describe(t: Fraction) -> str:
    """A time for a message, exact: "7.143 ms", "1 us", "2.5 s"; "1/140 s (7.14286 ms)"
    where no decimal is exact."""
    if t == 0:
        return "0 s"
    d = t.denominator
    while d % 2 == 0:
        d //= 2
    while d % 5 == 0:
        d //= 5
    if d != 1:
        return f"{t} s ({_ms(t)})"
    scale, unit = next((s, u) for s, u in ((Fraction(1), "s"), (Fraction(1, 1000), "ms"), (Fraction(1, 10 ** 6), "us"),
                                           (Fraction(1, 10 ** 9), "ns"))
                       if abs(t) >= s or u == "ns")
    with localcontext() as ctx:
        ctx.prec = 60
        number = Decimal((t / scale).numerator) / Decimal((t / scale).denominator)
    text = format(number.normalize(), "f")
    return f"{text} {unit}"


def off_grid(t: TypedTime, resolution: Fraction) -> Fraction | None:
    """The nearest whole number of ``resolution`` when a typed decimal is not one, else None."""
    if not t.decimal or (t.value / resolution).denominator == 1:
        return None
    return math.floor(t.value / resolution + Fraction(1, 2)) * resolution


def simple_fraction(t: TypedTime) -> Fraction | None:
    """A simple fraction a long typed decimal stands for: within ``SUGGEST_RELATIVE`` of it,
    denominator at most ``SUGGEST_DENOMINATOR`` (0.00133333333333 -> 1/750), else None."""
    digits = len(re.sub(r"[^0-9]", "", t.text.lower().split("e")[0]).lstrip("0"))
    if not t.decimal or t.value <= 0 or digits < SUGGEST_DIGITS:
        return None
    f = t.value.limit_denominator(SUGGEST_DENOMINATOR)
    if f == t.value or abs(f - t.value) > SUGGEST_RELATIVE * t.value:
        return None
    return f


def _sci(x) -> str:
    return f"{x:.3g}".replace("e+", "e")


def clock_for(named, limit: int = MAX_TICKS_PER_SECOND) -> int:
    """Ticks per second of the common clock of ``named`` [(key, seconds)]: the least common
    multiple of the denominators. Raises ``ValueError`` naming first the value that forced
    the clock past ``limit`` ticks per second (and the one it met)."""
    tps, finest = 1, None
    for key, t in named:
        d = Fraction(t).denominator
        joined = math.lcm(tps, d)
        if joined > limit:
            partner = "" if d > limit or finest is None else f" ({finest[0]} = {finest[1]} s)"
            near = Fraction(t).limit_denominator(SUGGEST_DENOMINATOR)
            fix = (f"write \"{near}\" if that is meant" if abs(near - t) <= SUGGEST_RELATIVE * abs(t)
                   else "use times whose ratios are simple fractions")
            raise ValueError(
                f"{key}: {Fraction(t)} s cannot be scheduled together with the other times{partner}: their common "
                f"clock would need {_sci(joined)} ticks per second, more than the limit of {_sci(limit)} (a tick "
                f"finer than {1 / limit:g} s); {fix}, or set [simulation] time_resolution")
        if d > 1 and (finest is None or d > Fraction(finest[1]).denominator):
            finest = (key, Fraction(t))
        tps = joined
    return tps


class TimeBase:
    """Integer clock whose tick is ``1 / ticks_per_second`` s."""

    def __init__(self, times):
        try:
            self.ticks_per_second = clock_for([(f"time {i + 1}", t) for i, t in enumerate(times)])
        except ValueError:
            raise ValueError(
                f"the times {', '.join(str(Fraction(x)) for x in times)} s need a clock finer than "
                f"1e-15 s to meet exactly; use step sizes whose ratios are simple fractions") from None

    def ticks(self, t: Fraction) -> int:
        value = Fraction(t) * self.ticks_per_second
        assert value.denominator == 1, t
        return int(value)

    def seconds(self, ticks: int) -> float:
        return ticks / self.ticks_per_second

    def seconds_of(self, ticks):
        """``seconds`` of every tick of a sequence (integers), as a float64 array: one
        vectorised division where the ticks and the clock are below 2**53 in size (then each
        is a double exactly, and the quotient is rounded once, as Python's int division
        rounds it: the same values bit for bit), else tick by tick."""
        import numpy as np
        tps = self.ticks_per_second
        if len(ticks) and tps < _EXACT:
            exact = np.asarray(ticks)      # integers within 64 bits: a signed integer array
            if exact.dtype.kind == "i":
                if -_EXACT < int(exact.min()) and int(exact.max()) < _EXACT:
                    return exact.astype(np.float64) / float(tps)
                ticks = exact.tolist()     # Python ints: Python's division, not numpy's
        return np.array([k / tps for k in ticks], dtype=np.float64)

    def fraction(self, ticks: int) -> Fraction:
        return Fraction(ticks, self.ticks_per_second)

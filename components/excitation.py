"""Signal sources: a signal y(t) and its exact rate dy(t) for driving inputs such as a
plant's ground motion ``xg``/``vg`` or its forces. Standard library only (runs in the
Excitation FMU).

Common to every kind (the convention of the Modelica Standard Library's
``Modelica.Blocks.Sources``): with ``tau = t - start_time`` (s),
``y(t) = offset + (s(tau) if tau >= 0 else 0)`` and ``dy(t) = (s'(tau) if tau >= 0 else 0)``,
so y equals ``offset`` before ``start_time``. The shape ``s`` by ``kind`` (``Kind``):

1. ``SINE``: ``s = A sin(2 pi f tau + phase)`` (A = ``amplitude``, f = ``frequency`` Hz,
   ``phase`` rad).
2. ``CHIRP``: ``s = A sin(theta(tau) + phase)``, ``theta' = 2 pi f(tau)``, ``theta(0) = 0``,
   with the instantaneous frequency swept from ``f_start`` to ``f_stop`` (Hz) over
   ``duration`` T (s): ``sweep = 0`` linear, ``f = f0 + (f1 - f0) tau / T``,
   ``theta = 2 pi (f0 tau + (f1 - f0) tau^2 / (2 T))``; ``sweep = 1`` logarithmic
   (exponential), ``f = f0 (f1 / f0)^(tau / T)``, ``theta = 2 pi f0 (e^(kappa tau) - 1) / kappa``
   with ``kappa = ln(f1 / f0) / T`` (the forms of ``scipy.signal.chirp``). After T the
   frequency stays at ``f_stop`` with a continuous phase (y and dy are continuous).
3. ``NOISE``: band-limited white noise of RMS ``amplitude`` (one-sided PSD
   ``amplitude^2 / bandwidth`` per Hz for ``0 < f <= bandwidth``, zero above): the
   spectral representation of ``spectral`` with equal amplitudes on the lines
   ``k / record_length`` Hz up to ``bandwidth``, seeded by ``seed``; it repeats after
   ``record_length`` (s).
4. ``GROUND``: Kanai-Tajimi ground motion, the standard stochastic model of earthquake
   records: ``s = e(tau) x(tau)``, x the stationary process with the Kanai-Tajimi spectrum
   ``S(w) = S0 (w_g^4 + 4 z_g^2 w_g^2 w^2) / ((w_g^2 - w^2)^2 + 4 z_g^2 w_g^2 w^2)``
   (``omega_g`` rad/s, ``zeta_g``) truncated at ``bandwidth`` (Hz), S0 set so that the
   RMS of x is ``amplitude``; seeded as kind 3. The model is usually one of ground
   *acceleration*; here y is the process itself, in whatever unit ``amplitude`` has.
   Envelope ``e`` (P. C. Jennings, G. W. Housner, N. C. Tsai, "Simulated earthquake
   motions", EERL report, Caltech, 1968; the same form in A. Amin, A. H.-S. Ang, J. Eng.
   Mech. Div. ASCE 94(EM2), 559-583, 1968): ``(tau / t_rise)^2`` for ``tau < t_rise``
   (quadratic rise), 1 during the strong phase ``t_rise <= tau <= t_rise + t_strong``,
   then ``exp(-(tau - t_rise - t_strong) / t_decay)`` (exponential decay, time constant
   ``t_decay`` s). ``dy = e' x + e x'`` exactly.
5. ``TABLE``: linear interpolation in a CSV ``file`` of (time s, value) rows; time is
   ``tau``; the value is held before the first and after the last row (dy = 0 there),
   and dy is the slope of the segment (right-continuous: at a row, the next segment's).
6. ``PULSE``: half-sine pulse ``s = A sin(pi tau / T)`` for ``0 <= tau < T``
   (T = ``duration``), 0 after.

``amplitude`` is a peak for kinds 1, 2, 6 and an RMS for kinds 3, 4; kind 5 ignores it.
"""
from __future__ import annotations

import bisect
import csv
import math
from enum import IntEnum

from . import spectral
from .errors import ParameterError, check


class Kind(IntEnum):
    SINE = 1
    CHIRP = 2
    NOISE = 3
    GROUND = 4
    TABLE = 5
    PULSE = 6


class Sweep(IntEnum):
    LINEAR = 0
    LOG = 1


TWO_PI = 2.0 * math.pi


class Sine:
    def __init__(self, amplitude, frequency, phase):
        self.amplitude, self.omega, self.phase = amplitude, TWO_PI * frequency, phase

    def value(self, tau):
        arg = self.omega * tau + self.phase
        return self.amplitude * math.sin(arg), self.amplitude * self.omega * math.cos(arg)

    def smoothness(self):
        """(rate rad/s, breaks as tau s): the sine's own angular frequency, no break."""
        return self.omega, []


class Chirp:
    def __init__(self, amplitude, f_start, f_stop, duration, sweep, phase):
        self.amplitude, self.f0, self.f1, self.duration, self.phase = amplitude, f_start, f_stop, duration, phase
        self.log = sweep == Sweep.LOG and f_stop != f_start
        self.kappa = math.log(f_stop / f_start) / duration if self.log else 0.0
        self.theta_end = self._theta(duration)

    def _theta(self, tau):
        if self.log:
            return TWO_PI * self.f0 * math.expm1(self.kappa * tau) / self.kappa
        return TWO_PI * (self.f0 * tau + (self.f1 - self.f0) * tau * tau / (2.0 * self.duration))

    def value(self, tau):
        if tau <= self.duration:
            theta = self._theta(tau)
            f = self.f0 * math.exp(self.kappa * tau) if self.log else self.f0 + (self.f1 - self.f0) * tau / self.duration
        else:
            theta = self.theta_end + TWO_PI * self.f1 * (tau - self.duration)
            f = self.f1
        arg = theta + self.phase
        return self.amplitude * math.sin(arg), self.amplitude * TWO_PI * f * math.cos(arg)

    def smoothness(self):
        """(rate rad/s, breaks as tau s): the top of the sweep; its end T, where the
        frequency's slope ends."""
        return TWO_PI * max(self.f0, self.f1), [self.duration]


class Pulse:
    def __init__(self, amplitude, duration):
        self.amplitude, self.duration, self.rate = amplitude, duration, math.pi / duration

    def value(self, tau):
        if tau >= self.duration:
            return 0.0, 0.0
        arg = self.rate * tau
        return self.amplitude * math.sin(arg), self.amplitude * self.rate * math.cos(arg)

    def smoothness(self):
        """(rate rad/s, breaks as tau s): pi / T, and the pulse's end T (dy jumps there)."""
        return self.rate, [self.duration]


class Envelope:
    """Jennings-Housner-Tsai / Amin-Ang envelope (module docstring, kind 4): (e, e')."""

    def __init__(self, t_rise, t_strong, t_decay):
        self.t_rise, self.t_end, self.t_decay = t_rise, t_rise + t_strong, t_decay

    def value(self, tau):
        if tau < self.t_rise:
            r = tau / self.t_rise
            return r * r, 2.0 * r / self.t_rise
        if tau <= self.t_end:
            return 1.0, 0.0
        e = math.exp(-(tau - self.t_end) / self.t_decay)
        return e, -e / self.t_decay

    def smoothness(self):
        """(rate 1/s, breaks as tau s): how fast e changes relative to its top (2 / t_rise
        on the rise, 1 / t_decay in the decay), and its two corners."""
        return max(2.0 / self.t_rise if self.t_rise > 0.0 else 0.0, 1.0 / self.t_decay), [self.t_rise, self.t_end]


class Modulated:
    """``e(tau) x(tau)`` for an envelope e and a process x, with the product rule's rate."""

    def __init__(self, envelope, process):
        self.envelope, self.process = envelope, process

    def value(self, tau):
        e, de = self.envelope.value(tau)
        if e == 0.0 and de == 0.0:
            return 0.0, 0.0
        x, dx = self.process.value(tau)
        return e * x, de * x + e * dx

    def smoothness(self):
        """(rate rad/s, breaks as tau s): the product's rates added, both parts' breaks."""
        rate_e, breaks = self.envelope.smoothness()
        rate_x, more = self.process.smoothness()
        return rate_e + rate_x, breaks + more


class Table:
    """Linear interpolation in strictly increasing ``times`` (s) of ``values``."""

    def __init__(self, times, values):
        self.times, self.values = list(times), list(values)
        self.slopes = [(v1 - v0) / (t1 - t0) for t0, t1, v0, v1 in
                       zip(self.times, self.times[1:], self.values, self.values[1:])]

    def value(self, tau):
        i = bisect.bisect_right(self.times, tau) - 1
        if i < 0:
            return self.values[0], 0.0
        if i >= len(self.slopes):
            return self.values[-1], 0.0
        slope = self.slopes[i]
        return self.values[i] + slope * (tau - self.times[i]), slope

    def smoothness(self):
        """(rate rad/s, breaks as tau s): none, a straight line between rows; every row."""
        return 0.0, list(self.times)


def read_table(path: str):
    """(times, values) from a CSV file of ``time, value`` rows (s, unit of y).

    Blank lines and lines starting with ``#`` are skipped; the first remaining line may be
    a header (it is skipped when its fields are not numbers). Times must be finite and
    strictly increasing. Raises ParameterError naming the file and the line of each problem.
    """
    where = f"file = '{path}'"
    if not path:
        raise ParameterError([f"{where}: kind 5 (table) needs a CSV file of time, value rows"])
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError([f"{where}: cannot read it: {exc}"]) from None
    problems: list = []
    times, values, rows_seen, prev_line = [], [], 0, None
    for lineno, fields in enumerate(csv.reader(lines), start=1):
        if not fields or not "".join(fields).strip() or fields[0].lstrip().startswith("#"):
            continue
        rows_seen += 1
        try:
            numbers = [float(f) for f in fields]
        except ValueError:
            if rows_seen == 1:
                continue                                   # a header line
            problems.append(f"{where}, line {lineno}: not a number in {','.join(fields)!r}")
            continue
        if len(numbers) != 2:
            problems.append(f"{where}, line {lineno}: expected 2 columns (time, value), got {len(numbers)}")
            continue
        t, v = numbers
        if not (math.isfinite(t) and math.isfinite(v)):
            problems.append(f"{where}, line {lineno}: time and value must be finite, got {t!r}, {v!r}")
            continue
        if times and not t > times[-1]:
            problems.append(f"{where}, line {lineno}: time {t!r} s is not after {times[-1]!r} s on line {prev_line}")
            continue
        times.append(t)
        values.append(v)
        prev_line = lineno
    if not times and not problems:
        problems.append(f"{where}: no data rows (time, value)")
    if problems:
        raise ParameterError(problems)
    return times, values


PARAMETERS = dict(
    kind=Kind.SINE, amplitude=1e-3, offset=0.0, start_time=0.0,
    frequency=1.0, phase=0.0,
    f_start=0.1, f_stop=10.0, duration=10.0, sweep=Sweep.LINEAR,
    seed=1, bandwidth=20.0, record_length=100.0,
    omega_g=15.6, zeta_g=0.6, t_rise=2.0, t_strong=10.0, t_decay=4.0,
    file="",
)
"""Every parameter with its default (units in the module docstring and the FMU table)."""

_USES = {
    Kind.SINE: ("amplitude", "frequency", "phase"),
    Kind.CHIRP: ("amplitude", "f_start", "f_stop", "duration", "sweep", "phase"),
    Kind.NOISE: ("amplitude", "bandwidth", "record_length", "seed"),
    Kind.GROUND: ("amplitude", "bandwidth", "record_length", "seed", "omega_g", "zeta_g", "t_rise", "t_strong", "t_decay"),
    Kind.TABLE: ("file",),
    Kind.PULSE: ("amplitude", "duration"),
}
_RULES = {  # name: (test, requirement, unit)
    "amplitude": (lambda v: True, "finite", ""), "frequency": (lambda v: v >= 0.0, ">= 0", " Hz"),
    "phase": (lambda v: True, "finite", " rad"), "duration": (lambda v: v > 0.0, "> 0", " s"),
    "bandwidth": (lambda v: v > 0.0, "> 0", " Hz"), "record_length": (lambda v: v > 0.0, "> 0", " s"),
    "omega_g": (lambda v: v > 0.0, "> 0", " rad/s"), "zeta_g": (lambda v: v > 0.0, "> 0", ""),
    "t_rise": (lambda v: v >= 0.0, ">= 0", " s"), "t_strong": (lambda v: v >= 0.0, ">= 0", " s"),
    "t_decay": (lambda v: v > 0.0, "> 0", " s"),
}


def _check(kind, p) -> None:
    """Raise ParameterError naming every refused parameter that ``kind`` uses."""
    problems: list = []
    for name in ("offset", "start_time"):
        check(problems, math.isfinite(p[name]), f"{name} = {p[name]!r} must be finite")
    for name in _USES[kind]:
        if name in _RULES:
            ok, need, unit = _RULES[name]
            check(problems, math.isfinite(p[name]) and ok(p[name]), f"{name} = {p[name]!r}{unit} must be {need}")
    if kind == Kind.CHIRP:
        check(problems, p["sweep"] in tuple(Sweep), f"sweep = {p['sweep']!r} must be 0 (linear) or 1 (log)")
        low = p["sweep"] == Sweep.LOG
        for name in ("f_start", "f_stop"):
            v = p[name]
            check(problems, math.isfinite(v) and (v > 0.0 if low else v >= 0.0),
                  f"{name} = {v!r} Hz must be {'> 0 for a log sweep' if low else '>= 0'}")
    if kind in (Kind.NOISE, Kind.GROUND):
        check(problems, not p["amplitude"] < 0.0, f"amplitude = {p['amplitude']!r} must be >= 0 (an RMS value)")
    if kind in (Kind.NOISE, Kind.GROUND) and not problems:
        n = spectral.line_count(p["bandwidth"], p["record_length"])
        check(problems, 1 <= n <= spectral.MAX_LINES,
              f"bandwidth * record_length = {p['bandwidth'] * p['record_length']!r} gives {n} spectral lines; "
              f"it must be 1 to {spectral.MAX_LINES}")
    if problems:
        raise ParameterError(problems)


def make_shape(kind, p):
    """The shape s(tau) of ``kind`` (module docstring) from the parameter dict ``p``."""
    if kind == Kind.SINE:
        return Sine(p["amplitude"], p["frequency"], p["phase"])
    if kind == Kind.CHIRP:
        return Chirp(p["amplitude"], p["f_start"], p["f_stop"], p["duration"], p["sweep"], p["phase"])
    if kind == Kind.PULSE:
        return Pulse(p["amplitude"], p["duration"])
    if kind == Kind.TABLE:
        return Table(*read_table(p["file"]))
    n = spectral.line_count(p["bandwidth"], p["record_length"])
    if kind == Kind.NOISE:
        return spectral.SpectralProcess(spectral.white_amplitudes(p["amplitude"], n), p["record_length"], p["seed"])
    domega = TWO_PI / p["record_length"]
    amplitudes, _ = spectral.kanai_tajimi_amplitudes(p["amplitude"], n, domega, p["omega_g"], p["zeta_g"])
    process = spectral.SpectralProcess(amplitudes, p["record_length"], p["seed"])
    return Modulated(Envelope(p["t_rise"], p["t_strong"], p["t_decay"]), process)


def validated(params: dict, read_file: bool = False) -> tuple:
    """(kind, every parameter with its default) of ``Excitation(**params)``, or one
    ParameterError naming every refused parameter: what the constructor checks, without
    making the signal (a spectral kind's transform); ``read_file``: a table's file is read
    and checked too (the constructor reads it when it makes the signal)."""
    unknown = sorted(set(params) - set(PARAMETERS))
    if unknown:
        raise ParameterError([f"unknown parameter {name!r}; known: {', '.join(PARAMETERS)}" for name in unknown])
    p = dict(PARAMETERS, **params)
    kind = p["kind"]
    if kind not in tuple(Kind):
        raise ParameterError([f"kind = {kind!r} must be one of "
                              + ", ".join(f"{k.value} ({k.name.lower()})" for k in Kind)])
    kind = Kind(kind)
    for name, default in PARAMETERS.items():
        if isinstance(default, float):
            p[name] = float(p[name])
    _check(kind, p)
    if kind == Kind.TABLE and (read_file or not p["file"]):     # no file named: refused without reading
        read_table(p["file"])
    return kind, p


class Excitation:
    """Signal source of the module docstring. Keyword parameters: ``PARAMETERS``.

    ``value(t)`` gives ``(y, dy)`` at time t (s), a pure function of t; ``step(t, h)``
    sets the outputs ``y``, ``dy`` to their values at the end of the step, ``t + h``.
    Refused parameters raise one ParameterError naming all of them.
    """

    def __init__(self, **params):
        self.kind, p = validated(params)
        self.params = p
        self.offset, self.start_time = p["offset"], p["start_time"]
        self.shape = make_shape(self.kind, p)
        self.y, self.dy = self.value(0.0)

    def value(self, t: float):
        tau = t - self.start_time
        if tau < 0.0:
            return self.offset, 0.0
        s, ds = self.shape.value(tau)
        return self.offset + s, ds

    def smoothness(self):
        """``(rate rad/s, breaks s)``: y and dy are smooth between the times ``breaks``
        (where a kind's formula changes: the start time, a chirp's or a pulse's end, the
        envelope's corners, a table's rows) and vary no faster than ``rate``, the highest
        angular frequency in them (a spectral kind's top line; its cubic pieces join with a
        continuous slope). What a caller that integrates y needs to place its steps."""
        rate, breaks = self.shape.smoothness()
        return rate, [self.start_time] + [self.start_time + b for b in breaks]

    def reset(self, t0: float = 0.0) -> None:
        """Outputs at the start time ``t0`` (s)."""
        self.y, self.dy = self.value(t0)

    def step(self, t: float, h: float) -> None:
        self.y, self.dy = self.value(t + h)

"""Gain, phase and delay margins of the PIPO loop, which closes with positive feedback.

The characteristic equation is ``1 - k L = 0`` (eq. 8 for one floor), so the critical point
of the Nyquist plot is +1, not -1. From a loop response L on a frequency grid
(``margins_of``):

- **gain margins**: where L is real (its phase crossovers, w = 0 included, and the Nyquist
  frequency for a sampled loop), the gains ``k = 1/L`` put a root on the imaginary axis
  (the unit circle). The upper margin is the least such k above 1 (how far every g_i may be
  scaled up), the lower margin the greatest below 1: for one floor at zero delay the
  bounds of eq. (8)'s Routh array, ``k = 1/g`` (the root through s = 0 at g = 1) and
  ``k = g_min/g`` with ``g_min = -4 zeta zf / (1 - 4 zeta zf)`` (``stability.sdof_gain_bounds``);
- **phase margins**: at each gain crossover (|L| = 1) the phase lag still to go before L
  reaches +1, ``angle L mod 360`` (deg);
- **delay margin**: the least extra transport delay that brings L e^{-j w tau} to +1 at a
  gain crossover, ``(angle L mod 2 pi) / w_c`` (s). For the continuous loop this is
  ``delay.delay_margin``; for the loop with its schedule's delay it is the delay that may
  still be added.

For the sampled loop, L is the exact lifted loop ``L(e^{j w T})`` of ``sampled.py`` up to
the Nyquist frequency pi/T: its gain margins are exact (scaling every g_i scales L), and
its delay margin treats the extra delay as ``e^{-j w tau}``, exact for whole periods.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Margins:
    gain_upper: float = math.inf       # factor on every g_i; inf: none
    gain_lower: float = -math.inf      # -inf: none
    delay: float = math.inf            # s of extra transport delay; inf: none
    crossovers: list = field(default_factory=list)        # gain crossovers, see ``margins_of``
    phase_crossovers: list = field(default_factory=list)  # [{"omega_rad_s", "hz", "gain"}]

    @property
    def phase_margins_deg(self) -> list:
        return [c["margin_deg"] for c in self.crossovers]

    def to_dict(self) -> dict:
        finite = lambda v: float(v) if math.isfinite(v) else None     # noqa: E731
        return {"gain_margin_upper": finite(self.gain_upper), "gain_margin_lower": finite(self.gain_lower),
                "delay_margin_s": finite(self.delay), "phase_margins_deg": self.phase_margins_deg,
                "crossovers": self.crossovers, "phase_crossovers": self.phase_crossovers}


def _refine(lo: float, hi: float, f_lo: float, f_hi: float):
    """A zero of a real function between lo and hi, where its signs differ: regula falsi
    with the Illinois modification (superlinear, never leaves the bracket). A generator:
    it yields each point to evaluate and is sent the function's value there; it returns
    the zero (``_solved`` runs many of them together)."""
    side = 0
    for _ in range(100):
        x = hi - f_hi * (hi - lo) / (f_hi - f_lo) if f_hi != f_lo else 0.5 * (lo + hi)
        if not lo < x < hi:
            x = 0.5 * (lo + hi)
        fx = yield x
        if fx == 0 or hi - lo <= 1e-14 * max(abs(hi), 1e-300):
            return x
        if (fx > 0) == (f_hi > 0):
            hi, f_hi = x, fx
            if side == -1:
                f_lo *= 0.5
            side = -1
        else:
            lo, f_lo = x, fx
            if side == 1:
                f_hi *= 0.5
            side = 1
    return 0.5 * (lo + hi)


def _solved(loop, searches: list) -> list:
    """The zeros of ``searches`` [(f, generator of ``_refine``)], f a real function of the
    complex loop response, stepped in lockstep: each round evaluates ``loop`` once, at
    every search's next point (a frequency response costs little more for ten frequencies
    than for one). Each search takes the steps it would take alone, on values that may
    differ from a lone frequency's in the last bits (a matrix product over several rows
    may round differently), so each zero is the lone one to about 1e-15."""
    zeros, pending = [None] * len(searches), {}
    for j, (_, gen) in enumerate(searches):
        pending[j] = next(gen)
    while pending:
        values = loop(np.array(list(pending.values()), float))
        nxt = {}
        for (j, _), lv in zip(pending.items(), values):
            f, gen = searches[j]
            try:
                nxt[j] = gen.send(f(complex(lv)))
            except StopIteration as done:
                zeros[j] = done.value
        pending = nxt
    return zeros


def _gain_of(lv: complex) -> float | None:
    """The critical gain 1/L at a point where L is real (None at a pole on the axis)."""
    if lv.real == 0.0 or not math.isfinite(abs(lv)) or abs(lv.imag) > 1e-6 * abs(lv):
        return None
    return 1.0 / lv.real


def _magnitude(lv: complex) -> float:
    return abs(lv) - 1.0


def _imaginary(lv: complex) -> float:
    return lv.imag


def _values_on(loop, w) -> np.ndarray:
    """``loop(w)``; where that meets a pole on the grid (a plant without stiffness at 0 Hz,
    an undamped one at its natural frequency), point by point with NaN there: no crossover
    is found at a point where L is not defined."""
    try:
        return loop(w)
    except (np.linalg.LinAlgError, ZeroDivisionError):
        return np.array([_value_at(loop, x) for x in w])


def _value_at(loop, x: float) -> complex:
    try:
        return complex(loop(np.array([x]))[0])
    except (np.linalg.LinAlgError, ZeroDivisionError):
        return complex(math.nan, math.nan)


def margins_of(loop, w) -> Margins:
    """Margins of a loop response: ``loop(w) -> complex L`` on an ascending grid ``w``
    (rad/s; include 0 and, for a sampled loop, the Nyquist frequency to test them).
    Of the phase crossovers between grid points, the three whose interpolated gains come
    nearest 1 from above and the three from below are refined (a fine grid misranks none).
    Every crossover is refined at once (``_solved``)."""
    w = np.asarray(w, float)
    values = _values_on(loop, w)
    out = Margins()
    mag = np.abs(values) - 1.0
    gains = list(np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0])
    im = values.imag
    exact = [(w[j], None) for j in (0, len(w) - 1) if abs(im[j]) <= 1e-9 * max(abs(values[j]), 1e-300)]
    estimates = []
    for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        t = im[i] / (im[i] - im[i + 1])
        guess = (values[i] + t * (values[i + 1] - values[i])).real     # L there, interpolated
        if guess != 0.0:
            estimates.append((1.0 / guess, i))
    ups = sorted(e for e in estimates if e[0] > 1.0)[:3]
    lows = sorted((e for e in estimates if e[0] < 1.0), reverse=True)[:3]
    phases = [i for _, i in ups + lows]
    found = _solved(loop, [(_magnitude, _refine(w[i], w[i + 1], mag[i], mag[i + 1])) for i in gains]
                    + [(_imaginary, _refine(w[i], w[i + 1], im[i], im[i + 1])) for i in phases])
    crossings = [float(k) for k, _ in exact] + found[len(gains):]
    at = loop(np.array(found[:len(gains)] + crossings, float)) if found or crossings else []
    for i, wc, lv in zip(gains, found, at):
        phase = math.degrees(np.angle(complex(lv)))
        lag = phase % 360.0
        out.crossovers.append({"omega_rad_s": wc, "hz": wc / (2 * math.pi), "phase_deg": phase,
                               "margin_deg": lag, "rising": bool(mag[i + 1] > mag[i])})
        if wc > 0:
            out.delay = min(out.delay, math.radians(lag) / wc)
    for wp, lv in zip(crossings, at[len(gains):]):
        k = _gain_of(complex(lv))
        if k is None:
            continue
        out.phase_crossovers.append({"omega_rad_s": float(wp), "hz": float(wp) / (2 * math.pi), "gain": k})
        if k > 1.0:
            out.gain_upper = min(out.gain_upper, k)
        elif k < 1.0:
            out.gain_lower = max(out.gain_lower, k)
    out.phase_crossovers.sort(key=lambda c: c["omega_rad_s"])
    return out


def continuous_grid(model, points: int = 8000) -> np.ndarray:
    """0 and a logarithmic grid from 1e-3 to 50 times the highest targeted frequency (rad/s)."""
    top = max(w for w, _ in model.modes)
    return np.concatenate([[0.0], np.geomspace(1e-3 * top, 50.0 * top, points)])


def sampled_grid(model, period: float, points: int = 8000) -> np.ndarray:
    """0, a logarithmic grid up to the Nyquist frequency pi/T, and pi/T itself (rad/s)."""
    top = min(max(w for w, _ in model.modes), 0.5 * math.pi / period)
    return np.concatenate([[0.0], np.geomspace(1e-3 * top, math.pi / period, points)])


def loop_margins(model, sl=None, delay: float = 0.0, points: int = 8000) -> Margins:
    """Margins of the sampled loop ``sl`` when given, else of the continuous loop with a
    transport delay (s; 0: the ideal continuous loop)."""
    if not model.modes:
        return Margins()
    if sl is not None:
        return margins_of(sl.frequency_response, sampled_grid(model, sl.period, points))
    return margins_of(lambda w: model.loop_response(w, delay=delay), continuous_grid(model, points))

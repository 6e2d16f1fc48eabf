"""Damping estimates from a response: the logarithmic decrement, as the paper used."""
from __future__ import annotations

import math

import numpy as np


def positive_peaks(t, x, start: float = 0.0):
    """Local maxima of x with x > 0 after ``start`` (s), refined by a parabola through the
    three samples around each: arrays (times s, amplitudes)."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    idx = np.nonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:]) & (x[1:-1] > 0.0) & (t[1:-1] >= start))[0] + 1
    times, amps = [], []
    for i in idx:
        y0, y1, y2 = x[i - 1], x[i], x[i + 1]
        denom = y0 - 2.0 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom != 0.0 else 0.0
        times.append(t[i] + shift * (t[i + 1] - t[i]))
        amps.append(y1 - 0.25 * (y0 - y2) * shift)
    return np.array(times), np.array(amps)


def log_decrement(t, x, start: float = 0.0, floor: float = 0.01) -> dict:
    """Damping ratio by the logarithmic decrement of the positive peaks.

    Peaks used: every positive peak from the first after ``start`` while its amplitude is
    at least ``floor`` (1 %) times the largest peak, starting at the largest; the decrement
    ``delta`` is minus the least-squares slope of ln(amplitude) against peak number, and
    ``zeta = delta / sqrt(4 pi^2 + delta^2)``. Returns a dict with ``damping_ratio``
    (None with fewer than 3 peaks), ``delta``, ``peaks_used``, ``t_first``, ``t_last``
    and ``method`` (a sentence saying which peaks were used).
    """
    times, amps = positive_peaks(t, x, start)
    result = {"damping_ratio": None, "delta": None, "peaks_used": 0, "t_first": None, "t_last": None,
              "method": "logarithmic decrement: no oscillation found"}
    if len(amps) == 0:
        return result
    first = int(np.argmax(amps))
    keep = [first]
    for i in range(first + 1, len(amps)):
        if amps[i] < floor * amps[first]:
            break
        keep.append(i)
    if len(keep) < 3:
        result["method"] = f"logarithmic decrement: only {len(keep)} positive peaks above {floor:.0%} of the largest"
        return result
    n = np.arange(len(keep), dtype=float)
    slope = np.polyfit(n, np.log(amps[keep]), 1)[0]
    delta = -float(slope)
    zeta = delta / math.sqrt(4.0 * math.pi ** 2 + delta ** 2)
    result.update(damping_ratio=zeta, delta=delta, peaks_used=len(keep), t_first=float(times[keep[0]]),
                  t_last=float(times[keep[-1]]),
                  method=(f"logarithmic decrement: least-squares slope of ln(peak) over {len(keep)} positive peaks "
                          f"from t = {times[keep[0]]:.3f} s (largest) to t = {times[keep[-1]]:.3f} s "
                          f"(down to {floor:.0%} of the largest)"))
    return result

"""Damping estimates from a response: the logarithmic decrement, as the paper used."""
from __future__ import annotations

import math

import numpy as np

from .lowrank import Hankel, leading_singular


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
    and ``method`` (a sentence saying which peaks were used); ``grows`` (True) where the
    peaks rise to the largest, with fewer than 3 after it.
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
        peaks = "positive peak" if len(keep) == 1 else "positive peaks"
        result["method"] = f"logarithmic decrement: only {len(keep)} {peaks} above {floor:.0%} of the largest"
        if first >= 2 and len(amps) - first < 3:      # the largest among the last: the peaks rise to it
            result["method"] = (f"logarithmic decrement: none, the response grows: its {len(amps)} positive peaks "
                                f"rise to the largest, {amps[first]:.4g} at t = {times[first]:.3f} s, "
                                "with fewer than 3 after it")
            result["grows"] = True
        return result
    n = np.arange(len(keep), dtype=float)
    logs = np.log(amps[keep])
    if not np.all(np.isfinite(logs)):     # LAPACK may never return on a NaN: none is given to it
        result["method"] = "logarithmic decrement: a peak is not finite"
        return result
    slope = np.polyfit(n, logs, 1)[0]
    delta = -float(slope)
    zeta = delta / math.sqrt(4.0 * math.pi ** 2 + delta ** 2)
    result.update(damping_ratio=zeta, delta=delta, peaks_used=len(keep), t_first=float(times[keep[0]]),
                  t_last=float(times[keep[-1]]),
                  method=(f"logarithmic decrement: least-squares slope of ln(peak) over {len(keep)} positive peaks "
                          f"from t = {times[keep[0]]:.3f} s (largest) to t = {times[keep[-1]]:.3f} s "
                          f"(down to {floor:.0%} of the largest)"))
    return result


def fit_window_end(t, x, start: float = 0.0, floor: float = 0.01) -> float:
    """Time (s) after which |x| stays below ``floor`` times its largest value after ``start``:
    where a decrement with the same floor stops, so a fit ends with the same peaks."""
    t = np.asarray(t, float)
    x = np.abs(np.asarray(x, float))
    mask = t >= start
    if not mask.any():
        return float(t[-1]) if len(t) else 0.0
    above = np.nonzero(mask & (x >= floor * x[mask].max()))[0]
    return float(t[min(above[-1] + 1, len(t) - 1)]) if len(above) else float(t[-1])


def median(x) -> float:
    """The median of ``x`` (the mean of the middle two of an even count), as ``np.median``
    gives it, without the import of ``numpy.ma`` that ``np.median`` makes (20 ms)."""
    x = np.asarray(x, float).ravel()
    if not len(x):
        return math.nan
    half = len(x) // 2
    part = np.partition(x, [half - 1, half] if len(x) % 2 == 0 else [half])
    return float(part[half] if len(x) % 2 else (part[half - 1] + part[half]) / 2.0)


def modal_fit(t, x, start: float = 0.0, n_modes: int | None = None, max_modes: int = 8,
              max_samples: int = 1500, tol: float = 1e-6, stop: float | None = None) -> dict:
    """Damped sinusoids fitted to a free response by the matrix pencil method.

    The response from ``start`` to ``stop`` (s; None: the end) is taken at a uniform step (every k-th sample, so at
    most ``max_samples``) and written as ``x(t) = sum_i a_i exp(lambda_i t)``: the lambda_i
    are the eigenvalues of the pencil of a Hankel matrix of the samples, truncated to the
    ``2 n_modes`` largest singular values (or, if ``n_modes`` is None, those above ``tol``
    times the largest, at most ``2 max_modes``); the a_i by least squares. Only the leading
    singular values and vectors are computed (``leading_singular``), never the full SVD of
    the Hankel matrix. Returns a dict:
    ``modes`` (list of {frequency_hz, damping_ratio, amplitude (m), share}), sorted by
    amplitude, the largest first; ``residual`` (rms misfit / rms signal); ``method``.
    ``share`` is a mode's amplitude over the sum of all amplitudes.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    mask = (t >= start) & (t <= (t[-1] if stop is None else stop))
    t, x = t[mask], x[mask]
    out = {"modes": [], "residual": None, "method": "modal fit: not enough samples"}
    if len(t) < 12:
        return out
    stride = max(1, int(math.ceil(len(t) / max_samples)))
    t, y = t[::stride], x[::stride]
    if not np.all(np.isfinite(y)):      # LAPACK may never return on a NaN: none is given to it
        out["method"] = "modal fit: the response is not finite"
        return out
    dt = median(np.diff(t))
    n = len(y)
    pencil = n // 3
    rows = n - pencil
    sing, vh = leading_singular(Hankel(y, rows, pencil + 1), 2 * (n_modes or max_modes) + 16)
    if sing[0] == 0.0:
        out["method"] = "modal fit: the response is zero"
        return out
    if n_modes is None:
        order = int(min(np.sum(sing > tol * sing[0]), 2 * max_modes))
    else:
        order = 2 * n_modes
    order = max(1, min(order, pencil))
    v = vh[:order].conj().T
    z = np.linalg.eigvals(np.linalg.pinv(v[:-1]) @ v[1:]).astype(complex)    # real when every pole is: log(-x) needs complex
    vander, scale = _vandermonde(z, n)
    if not np.all(np.isfinite(vander)):
        out["method"] = "modal fit: the poles found are not finite"   # LAPACK may never return on a NaN
        return out
    coef, *_ = np.linalg.lstsq(vander, y.astype(complex), rcond=None)
    fit = (vander @ coef).real
    with np.errstate(over="ignore", under="ignore"):
        amps = coef * scale
    rms = float(np.sqrt(np.mean(y ** 2)))
    residual = float(np.sqrt(np.mean((fit - y) ** 2)) / rms) if rms > 0 else 0.0
    modes = _pencil_modes(z, amps, dt)
    osc = [md for md in modes if md["oscillating"]]
    listing = ", ".join(f"{md['damping_ratio']:.4f} at {md['frequency_hz']:.3f} Hz ({md['share']:.0%})" for md in osc[:4])
    out.update(modes=modes, residual=residual, order=order, samples=n, dt=dt,
               method=(f"modal fit (matrix pencil, {order} poles, {n} samples at {dt:.4g} s from t = {t[0]:.3f} s, "
                       f"misfit {residual:.1e}): damping {listing}"))
    return out


def _pencil_modes(z, amps, dt: float) -> list:
    """The modes of the pencil's poles z (one of each conjugate pair) with their amplitudes
    (m) at the first sample: frequency (Hz), damped frequency (Hz), damping ratio, amplitude
    and share of the summed amplitudes, the largest first."""
    lam = np.log(z) / dt
    modes = []
    for zi, li, ai in zip(z, lam, amps):
        if li.imag < 0:
            continue
        mag = abs(li)
        amplitude = 2.0 * abs(ai) if zi.imag != 0.0 else abs(ai)   # a conjugate pair; a real pole (a negative one oscillates at the Nyquist frequency)
        modes.append({"frequency_hz": mag / (2 * math.pi), "damped_hz": li.imag / (2 * math.pi),
                      "damping_ratio": float(-li.real / mag) if mag > 0 else 0.0,
                      "amplitude": float(amplitude), "oscillating": bool(li.imag > 0)})
    total = sum(md["amplitude"] for md in modes) or 1.0
    for md in modes:
        md["share"] = md["amplitude"] / total
    modes.sort(key=lambda md: -md["amplitude"])
    return modes


def _vandermonde(z, n: int) -> tuple:
    """The columns z_i^k, k = 0..n-1, each written so that its largest entry is 1 (for
    |z_i| > 1, z_i^(k - n + 1)): a growing pole found in a short or diverging response
    overflows neither the matrix nor the least squares. Returns (matrix, scale) with
    scale_i the factor from a column's coefficient to its amplitude at the first sample."""
    k = np.arange(n)[:, None]
    grows = np.abs(z) > 1.0
    with np.errstate(over="ignore", under="ignore", invalid="ignore", divide="ignore"):
        inv = np.where(grows, 1.0 / np.where(z == 0, 1.0, z), z)
        base = np.where(grows, inv, z)                         # each column a power of its base
        power = np.where(grows[None, :], n - 1 - k, k)
        vander = np.where(base[None, :] == 0, power == 0, np.exp(power * np.log(base)[None, :]))
        scale = np.where(grows, inv ** (n - 1), 1.0)
    return vander, scale


def dominant_damping(fit: dict, min_share: float = 0.05):
    """Damping ratio of the least-damped oscillating mode carrying at least ``min_share`` of
    the fitted amplitude: the mode the response's tail decays with (None if none)."""
    modes = [md for md in fit.get("modes", []) if md["oscillating"] and md["share"] >= min_share]
    return min((md["damping_ratio"] for md in modes), default=None)


def sine_amplitude(t, x, frequency_hz: float, start: float = 0.0) -> complex:
    """Complex amplitude A of the steady sine in x at ``frequency_hz`` (x ~ Re(A e^{j w t}),
    w = 2 pi f; unit of x): least squares of x on [1, cos w t, sin w t] over the whole
    periods from ``start`` (s) to the end, the last of them kept. A ratio of two such
    amplitudes is a frequency response (e.g. x1/xg, a transmissibility)."""
    t, x, first, period = _whole_periods(t, x, frequency_hz, start)
    return _sine_fit(t, x, frequency_hz, first, t[-1])


def sine_drift(t, x, frequency_hz: float, start: float = 0.0) -> float | None:
    """How far x is from a steady sine over the window of ``sine_amplitude``: the relative
    change of its amplitude from the window's first whole period to its last (0: steady;
    0.1: the last period's amplitude is 10 % above the first's). 0 for a window of one
    period; None when x is at rest in the first."""
    t, x, first, period = _whole_periods(t, x, frequency_hz, start)
    if t[-1] - first < 2.0 * period - 1e-9:
        return 0.0
    early = abs(_sine_fit(t, x, frequency_hz, first, first + period))
    late = abs(_sine_fit(t, x, frequency_hz, t[-1] - period, t[-1]))
    return late / early - 1.0 if early > 0 else None


def _whole_periods(t, x, frequency_hz: float, start: float) -> tuple:
    """(t, x, the first whole period's start s, the period s) of the whole periods from
    ``start`` to the end, the last kept; ValueError for less than one."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    period = 1.0 / frequency_hz
    whole = math.floor((t[-1] - start) / period + 1e-9)
    if whole < 1:
        raise ValueError(f"less than one period of {frequency_hz:g} Hz after t = {start:g} s")
    return t, x, t[-1] - whole * period, period


def _sine_fit(t, x, frequency_hz: float, lo: float, hi: float) -> complex:
    """The least-squares complex amplitude of the sine at ``frequency_hz`` in x on [lo, hi] (s)."""
    mask = (t >= lo - 1e-12) & (t <= hi + 1e-12)
    w = 2.0 * math.pi * frequency_hz
    ts = t[mask]
    if not np.all(np.isfinite(x[mask])):     # LAPACK may never return on a NaN
        raise ValueError(f"the response is not finite after t = {ts[0]:g} s")
    basis = np.column_stack([np.ones_like(ts), np.cos(w * ts), np.sin(w * ts)])
    coef = np.linalg.lstsq(basis, x[mask], rcond=None)[0]
    return complex(coef[1], -coef[2])
"""The continuous PIPO loop with a pure transport delay tau (s): roots and delay margin.

With the loop ``L(s) = H(s) A(s) P(s)`` of ``linear.LoopModel`` (positive feedback), a
delay tau anywhere in the loop gives the characteristic equation ``1 - L(s) e^{-s tau} = 0``.

- ``delay_margin``: the smallest tau >= 0 at which a root reaches the imaginary axis: at a
  frequency w where |L(j w)| = 1, ``angle L(j w) - w tau = 2 pi k`` (the loop closes with
  +1), so tau = (angle L(j w) - 2 pi k) / w, the least non-negative over every crossing w and
  integer k. ``inf`` when |L(j w)| < 1 at every w (stable for any delay).
- ``delayed_roots``: the closed-loop roots at tau, each followed by continuation from its
  tau = 0 value (the eigenvalues of the closed-loop matrix) with Newton's method on
  ``1 - L(s) e^{-s tau}``; the delay's own infinitely many roots far in the left half plane
  are not followed (``follow_roots`` follows any given starting roots).
- ``unstable_roots``: the exact number of roots in the right half plane at tau, all of them
  counted, the delay's own too: it changes only when a root crosses the imaginary axis, at a
  crossing frequency w_c and the delays ``tau_k = (angle L(j w_c) + 2 pi k) / w_c``, by two
  (a pair), into the right half plane where |L(j w)| falls through 1 and out of it where it
  rises: with ``F = 1 - L e^{-s tau}``, ``ds/dtau = s / (L'/L - tau)`` at a root, and at
  s = j w the sign of its real part is that of ``-d|L(j w)|/dw`` (the crossing direction of
  K. L. Cooke, P. van den Driessche, Funkcialaj Ekvacioj 29, 77-90, 1986).
"""
from __future__ import annotations

import cmath
import math

import numpy as np


def _loop_at(model, s: complex) -> complex:
    """L(s) at a complex s (same blocks as LoopModel.loop_response, continuous)."""
    p = model.plant_first_at(s)
    h = sum(g * (2 * model.zeta_f * w * s + w * w) / (s * s + 2 * model.zeta_f * w * s + w * w) for w, g in model.modes)
    act = 1.0 if model.actuator is None else complex(model.actuator_at(np.array([s]))[0])
    if not cmath.isfinite(act):           # at a pole of the actuator (or far out in s): as a singular solve
        raise np.linalg.LinAlgError("Singular matrix")
    return complex(h * act * p)


def gain_crossings(model, w_max: float | None = None, points: int = 20000) -> list:
    """[(w_c rad/s, +1 where |L(j w)| rises through 1 or -1 where it falls)] of the
    continuous loop: where |L| > 1 starts or stops holding on a logarithmic grid between
    1e-3 and 50 times the highest targeted frequency (``w_max`` in place of the latter),
    each crossing narrowed to a few floats' width (``_narrow``)."""
    if not model.modes:
        return []
    top = max(w for w, _ in model.modes)
    w = np.geomspace(*sorted((1e-3 * top, w_max or 50.0 * top)), points)
    above = np.abs(model.loop_response(w)) > 1.0
    at = np.flatnonzero(above[1:] != above[:-1])
    if not len(at):
        return []
    found = _narrow(model, w[at], w[at + 1], above[at])
    return [(float(wc), 1 if above[i + 1] else -1) for wc, i in zip(found, at)]


NARROW_POINTS = 32        # a bracket's sub-intervals per round of _narrow


def _narrow(model, lo, hi, left_above) -> np.ndarray:
    """The crossings of |L(j w)| = 1 in the brackets ``lo``..``hi`` (rad/s; |L| > 1 at
    ``lo`` where ``left_above``), all narrowed together: each round evaluates |L| at
    ``NARROW_POINTS`` - 1 points spaced geometrically inside every bracket, in one
    vectorised call, and keeps the sub-interval where the side of 1 first changes; a
    round divides the bracket's log-width by ``NARROW_POINTS`` (log2 of it halvings of a
    bisection), until it is a few floats wide (8 rounds from the default grid's spacing)."""
    frac = np.arange(1, NARROW_POINTS) / NARROW_POINTS
    rows = np.arange(len(lo))
    for _ in range(60):
        ratio = hi / lo
        if np.all(ratio - 1.0 <= 4.0 * np.finfo(float).eps):
            break
        grid = lo[:, None] * ratio[:, None] ** frac[None, :]
        changed = (np.abs(model.loop_response(grid)) > 1.0) != left_above[:, None]
        first = np.where(changed.any(axis=1), changed.argmax(axis=1), NARROW_POINTS - 1)
        ends = np.concatenate([lo[:, None], grid, hi[:, None]], axis=1)
        lo, hi = ends[rows, first], ends[rows, first + 1]
    return np.sqrt(lo * hi)


def delay_margin(model, w_max: float | None = None, points: int = 20000) -> dict:
    """{"tau": s (inf if none), "omega": rad/s of the crossing, "crossings": [rad/s]}."""
    crossings = [wc for wc, _ in gain_crossings(model, w_max, points)]
    best, at = math.inf, None
    for wc in crossings:
        phase = math.atan2(_loop_at(model, 1j * wc).imag, _loop_at(model, 1j * wc).real)
        tau = (phase % (2 * math.pi)) / wc        # least non-negative angle / w
        if tau < best:
            best, at = tau, wc
    return {"tau": best, "omega": at, "crossings": crossings}


def unstable_roots(model, tau: float, crossings=None) -> int:
    """The number of roots of ``1 - L(s) e^{-s tau} = 0`` with Re s > 0 (see the module
    docstring); ``crossings`` from ``gain_crossings`` when already known."""
    count = int(np.sum(np.linalg.eigvals(model.state_matrix(True)).real > 0))
    for wc, rising in (gain_crossings(model) if crossings is None else crossings):
        first = (np.angle(_loop_at(model, 1j * wc)) % (2 * math.pi)) / wc    # tau_0 of this w_c
        period = 2 * math.pi / wc
        if tau > first:
            count += 2 * (-rising) * (int(math.floor((tau - first) / period)) + 1)
    return max(count, 0)


def delayed_roots(model, tau: float, steps: int | None = None) -> np.ndarray:
    """Closed-loop roots (1/s) at delay tau by continuation from tau = 0 (see module doc)."""
    roots = np.linalg.eigvals(model.state_matrix(True))
    return follow_roots(model, roots[roots.imag >= 0], tau, steps)


def _residual(model, s: complex, t: float) -> complex:
    """``1 - L(s) e^{-s t}``; NaN where it overflows or s is a pole of L (a division by
    zero, a singular solve): ``_newton`` halves a step that lands there."""
    try:
        return 1.0 - _loop_at(model, s) * cmath.exp(-s * t)
    except (OverflowError, ZeroDivisionError, np.linalg.LinAlgError):
        return complex(math.nan, math.nan)


def _newton(model, s: complex, t: float) -> complex:
    """A root of ``1 - L(s) e^{-s t}`` near s: Newton's method (finite-difference slope) with
    each step halved until the residual falls, so a root beside a pole of L, where the
    residual is steep, stays put instead of being thrown away."""
    f = _residual(model, s, t)
    for _ in range(50):
        eps = 1e-7 * max(1.0, abs(s))
        df = (_residual(model, s + eps, t) - f) / eps
        if df == 0 or not np.isfinite(df):
            break
        ds = f / df
        for _ in range(30):
            trial = s - ds
            ft = _residual(model, trial, t)
            if np.isfinite(ft) and abs(ft) < abs(f):
                break
            ds *= 0.5
        else:
            break
        s, f = trial, ft
        if abs(ds) < 1e-12 * max(1.0, abs(s)):
            break
    return s


def _loop_many(model, s: np.ndarray) -> np.ndarray:
    """``_loop_at`` at every complex s of a flat array, as array operations (the plant's x1
    by ``plant_first_many``, the actuator's ratio of polynomials); inf or NaN where it
    overflows or s is a pole."""
    with np.errstate(all="ignore"):
        p = model.plant_first_many(s)
        h = sum(g * (2 * model.zeta_f * w * s + w * w) / (s * s + 2 * model.zeta_f * w * s + w * w)
                for w, g in model.modes)
        return h * model.actuator_at(s) * p


def _residual_many(model, s: np.ndarray, t: float) -> np.ndarray:
    """``_residual`` at every s of a flat array, as array operations; NaN or inf where it
    overflows or s is a pole of L (``_newton_many`` rejects a trial step there)."""
    with np.errstate(all="ignore"):
        return 1.0 - _loop_many(model, s) * np.exp(-s * t)


def _newton_many(model, s: np.ndarray, t: float) -> np.ndarray:
    """``_newton`` for every s of a flat array at once: the same steps for each (a
    finite-difference slope, each step halved until the residual falls, up to 30 times; a
    root stops where its step fails or has converged), the residuals of those still moving
    in one batched evaluation per trial."""
    s = np.array(s, complex)
    f = _residual_many(model, s, t)
    moving = np.arange(len(s))
    for _ in range(50):
        if not len(moving):
            break
        sm, fm = s[moving], f[moving]
        eps = 1e-7 * np.maximum(1.0, np.abs(sm))
        with np.errstate(all="ignore"):
            df = (_residual_many(model, sm + eps, t) - fm) / eps
        slope = (df != 0) & np.isfinite(df)
        moving, sm, fm, df = moving[slope], sm[slope], fm[slope], df[slope]
        ds = fm / df
        trial = sm - ds
        ft = _residual_many(model, trial, t)
        falls = np.isfinite(ft) & (np.abs(ft) < np.abs(fm))
        for _ in range(29):               # the 30 trials of _newton: ds halved after each that fails
            if falls.all():
                break
            again = ~falls
            ds[again] *= 0.5
            trial[again] = sm[again] - ds[again]
            ft[again] = _residual_many(model, trial[again], t)
            falls = np.isfinite(ft) & (np.abs(ft) < np.abs(fm))
        moving, trial, ft, ds = moving[falls], trial[falls], ft[falls], ds[falls]
        s[moving], f[moving] = trial, ft
        moving = moving[~(np.abs(ds) < 1e-12 * np.maximum(1.0, np.abs(trial)))]
    return s


def follow_roots(model, roots, tau: float, steps: int | None = None) -> np.ndarray:
    """The roots at delay tau (s) of the branches that start at ``roots`` (1/s) at tau = 0,
    in the same order: Newton's method on ``1 - L(s) e^{-s tau}`` along tau (for a chain of
    floors every root's step at once, ``_newton_many``; for one floor root by root). A start
    that does not solve ``1 - L(s) = 0`` is a mode the loop does not see (a pole cancelled
    in L, such as one of the servo's); no delay in the loop moves it, so it is kept."""
    roots = np.asarray(roots, complex)
    if tau == 0:
        return roots
    top = max(abs(roots)) if len(roots) else 1.0
    if not math.isfinite(top) or tau * top > 100.0:
        raise ValueError(f"delay {tau} s is {tau * top:.3g} times the fastest root's time scale: "
                         "continuation from tau = 0 is not meaningful there")
    steps = steps or max(4, int(math.ceil(tau * top / 0.05)))     # tau |s| grows by at most 0.05 a step
    out = roots.copy()
    # a start that is not a root of the loop is unmoved by its delay; the others move together
    loop = np.array([k for k, r in enumerate(roots) if abs(1.0 - _loop_at(model, complex(r))) < 1e-6], int)
    for k in range(1, steps + 1):
        if model.n > 1:       # L's plant part in array operations: all the roots at once
            out[loop] = _newton_many(model, out[loop], tau * k / steps)
        else:                 # one floor: Python's complex arithmetic, root by root, costs less
            out[loop] = [_newton(model, complex(z), tau * k / steps) for z in out[loop]]
    return out

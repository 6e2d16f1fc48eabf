"""The continuous PIPO loop with a pure transport delay tau (s): roots and delay margin.

With the loop ``L(s) = H(s) A(s) P(s)`` of ``linear.LoopModel`` (positive feedback), a
delay tau anywhere in the loop gives the characteristic equation ``1 - L(s) e^{-s tau} = 0``.

- ``delay_margin``: the smallest tau >= 0 at which a root reaches the imaginary axis: at a
  frequency w where |L(j w)| = 1, ``angle L(j w) - w tau = 2 pi k`` (the loop closes with
  +1), so tau = (angle L(j w) - 2 pi k) / w, the least non-negative over every crossing w and
  integer k. ``inf`` when |L(j w)| < 1 at every w (stable for any delay).
- ``delayed_roots``: the closed-loop roots at tau, each followed by continuation from its
  tau = 0 value (the eigenvalues of the closed-loop matrix) with Newton's method on
  ``1 - L(s) e^{-s tau}`` (``follow_roots`` follows any given starting roots), checked
  against every root within reach (``spectrum``), and with the delay's own roots that came
  within reach (``roots_at``); its infinitely many others, farther left, are not listed.
- ``spectrum``: every root of ``1 - L(s) e^{-s tau}`` with |s| up to a given reach, from the
  eigenvalues of the delayed loop's infinitesimal generator discretised by Chebyshev
  collocation (D. Breda, S. Maset, R. Vermiglio, SIAM J. Sci. Comput. 27(2), 482-495, 2005),
  each refined by Newton's method on the exact equation. A continuation can jump from its
  branch to a neighbour's, and it never meets the delay's own roots, which come in from the
  far left as tau grows and can end nearer the axis than the loop's (the paper's SDOF loop
  with g = 0.01 at 2 s: its own roots damped 0.14 and more, one of the delay's 0.003).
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


def delayed_roots(model, tau: float) -> np.ndarray:
    """Closed-loop roots (1/s) at delay tau: the loop's own, followed from tau = 0, then the
    delay's own within reach (``roots_at``)."""
    roots = np.linalg.eigvals(model.state_matrix(True))
    followed, others, _ = roots_at(model, roots[roots.imag >= 0], tau)
    return np.concatenate([followed, others])


def continuation_steps(tau: float, top: float) -> int:
    """``follow_roots``'s steps to tau (s) for a fastest root of |s| = top (1/s): tau |s|
    grows by at most 0.05 a step."""
    return max(4, int(math.ceil(tau * top / 0.05)))


MAX_MOVE = 0.25        # of |s|: the most a root may move in one continuation step


def follow_roots(model, roots, tau: float, steps: int | None = None) -> np.ndarray:
    """The roots at delay tau (s) of the branches that start at ``roots`` (1/s) at tau = 0,
    in the same order (``_follow``, which also says whether a step was forced)."""
    return _follow(model, roots, tau, steps)[0]


def _follow(model, roots, tau: float, steps: int | None = None) -> tuple:
    """(roots at tau, forced): Newton's method along tau on the determinant of the delayed
    loop's characteristic matrix (``det_newton``), every root's step at once. A step where a
    root does not converge or moves by more than ``MAX_MOVE`` of its |s| (it left its
    branch) is halved, down to 1/1024 of a step; one that fails even then is taken as it
    is, and ``forced`` says so. Before each step a real root is set 1e-6 of its |s| above
    the axis, so that two real roots that meet can go on as a complex pair (Newton's method
    from a real start stays real; from there it returns to the axis while the root is
    real). A mode the loop does not see (a pole cancelled in L, such as one of the servo's)
    is a root of that determinant at every delay, and stays where it is."""
    roots = np.asarray(roots, complex)
    if tau == 0:
        return roots, False
    top = max(abs(roots)) if len(roots) else 1.0
    if not math.isfinite(top) or tau * top > 100.0:
        raise ValueError(f"delay {tau} s is {tau * top:.3g} times the fastest root's time scale: "
                         "continuation from tau = 0 is not meaningful there")
    step = tau / (steps or continuation_steps(tau, top))
    out, at, dt, forced = roots, 0.0, step, False
    while at < tau:
        to = min(tau, at + dt)
        scale = np.maximum(1.0, np.abs(out))
        start = np.where(np.abs(out.imag) <= 1e-9 * scale, out.real + 1e-6j * scale, out)
        new, converged = det_newton(model, start, to)
        good = converged & (np.abs(new - out) <= MAX_MOVE * scale)
        if not good.all() and dt > step / 1024:
            dt /= 2
            continue
        forced |= not good.all()
        out, at, dt = new, to, min(step, 2 * dt)
    return _on_axis(out), forced


def _on_axis(s: np.ndarray) -> np.ndarray:
    """s with the imaginary parts that are rounding (at most 1e-9 of |s|) set to 0."""
    return np.where(np.abs(s.imag) <= 1e-9 * np.maximum(1.0, np.abs(s)), s.real + 0j, s)


def det_newton(model, s, tau: float, iterations: int = 30) -> tuple:
    """(roots, converged): Newton's method from each s (1/s) on det T(s) = 0, with
    ``T(s) = s I - A0 - b e_1^T e^{-s tau}`` (``cut_loop``), whose zeros are the delayed
    loop's roots, those of modes L does not see too; det T has no poles (``1 - L e^{-s tau}``
    is steep beside a pole of L, where a root of a nearly cancelled mode sits, and a step
    from there can land on another branch). The step is ``-1 / tr(T^{-1} T')`` (det T' / det
    T by Jacobi's formula), ``T' = I + tau b e_1^T e^{-s tau}``; all the roots at once.
    ``converged``: the last step was below 1e-12 of |s|."""
    a0, b = cut_loop(model)
    n = a0.shape[0]
    delayed = np.zeros((n, n))
    delayed[:, 0] = b
    eye = np.eye(n)
    s = np.array(s, complex)
    converged = np.zeros(len(s), bool)
    active = np.arange(len(s))
    with np.errstate(all="ignore"):
        for _ in range(iterations):
            if not len(active):
                break
            sa = s[active]
            e = np.exp(-sa * tau)
            t = sa[:, None, None] * eye - a0 - e[:, None, None] * delayed
            dt = eye + (tau * e)[:, None, None] * delayed
            step = np.full(len(sa), np.nan, complex)
            ok = np.isfinite(t).all(axis=(1, 2))
            if ok.any():
                try:
                    step[ok] = 1.0 / np.trace(np.linalg.solve(t[ok], dt[ok]), axis1=1, axis2=2)
                except np.linalg.LinAlgError:      # one exactly singular: each on its own
                    step[ok] = [_one_step(ti, di) for ti, di in zip(t[ok], dt[ok])]
            fine = np.isfinite(step)
            s[active[fine]] = sa[fine] - step[fine]
            done = fine & (np.abs(step) <= 1e-12 * np.maximum(1.0, np.abs(sa)))
            converged[active[done]] = True
            active = active[fine & ~done]
    return s, converged


def _one_step(t, dt) -> complex:
    """``det_newton``'s step for one matrix: 0 where T is exactly singular (at a root)."""
    try:
        return 1.0 / np.trace(np.linalg.solve(t, dt))
    except np.linalg.LinAlgError:
        return 0.0


SPECTRAL_REACH = 1.5        # ``roots_at`` checks every root within this many times the loop's fastest |s| at tau = 0
SPARE_NODES = 24            # collocation nodes beyond tau * reach (``spectrum``)
REFOLLOW = 16               # a continuation the check finds wrong is redone with this many times its steps,
MOST_STEPS = 4000           # up to this many


def cut_loop(model) -> tuple:
    """(A0, b): the loop's state equation with the plant's first displacement, which the
    controller reads, delayed: ``x' = A0 x + b x1(t - tau)``, and ``A0 + b e_1^T`` the closed
    loop at tau = 0 (``state_matrix``), where x1 is the first state. Only the first column
    carries x1: the plant's own part stays in A0, the controller's path goes into b."""
    closed = model.state_matrix(True)
    plant_a = model.plant()[0]
    a0 = closed.copy()
    a0[:, 0] = 0.0
    a0[:plant_a.shape[0], 0] = plant_a[:, 0]
    return a0, closed[:, 0] - a0[:, 0]


def _chebyshev(n: int) -> tuple:
    """(x, D): the n + 1 Chebyshev points x_j = cos(pi j / n) on [-1, 1] (x_0 = 1) and the
    matrix D with (D f)_j = p'(x_j) for the polynomial p through f at those points."""
    j = np.arange(n + 1)
    x = np.cos(np.pi * j / n)
    weight = np.where((j == 0) | (j == n), 2.0, 1.0) * (-1.0) ** j
    d = np.outer(weight, 1.0 / weight) / (x[:, None] - x[None, :] + np.eye(n + 1))
    return x, d - np.diag(d.sum(axis=1))


def _generator(model, tau: float, nodes: int) -> np.ndarray:
    """The delayed loop's infinitesimal generator, discretised: states x (``cut_loop``) and
    the delayed x1's history at the collocation points theta_j = tau (x_j - 1) / 2,
    j = 1..nodes (theta_0 = 0 is x1 itself); on them d/dt = d/dtheta (the history moves
    along), ``D`` scaled by 2 / tau, and x' = A0 x + b x1(theta_nodes = -tau)."""
    a0, b = cut_loop(model)
    n = a0.shape[0]
    d = _chebyshev(nodes)[1] * (2.0 / tau)
    g = np.zeros((n + nodes, n + nodes))
    g[:n, :n] = a0
    g[:n, -1] = b
    g[n:, 0] = d[1:, 0]
    g[n:, n:] = d[1:, 1:]
    return g


def spectrum(model, tau: float, reach: float) -> np.ndarray:
    """Every root of the delayed loop with Im s >= 0 and |s| <= ``reach`` (1/s), each once,
    ordered by |s|: the eigenvalues of ``_generator`` with tau * reach + ``SPARE_NODES``
    nodes (enough for a root within reach: its history e^{s theta} over [-tau, 0] is then
    resolved), each refined by ``det_newton`` on the exact equation and kept where that
    converges. The modes L does not see are among them, as they are roots at every delay."""
    nodes = int(math.ceil(tau * reach)) + SPARE_NODES
    eig = np.linalg.eigvals(_generator(model, tau, nodes))
    near = eig[(eig.imag >= -1e-9 * np.maximum(1.0, np.abs(eig))) & (np.abs(eig) <= 1.2 * reach)]
    refined, converged = det_newton(model, near.real + 1j * np.abs(near.imag), tau)
    found = []
    for s in sorted((_folded(z) for z in refined[converged] if abs(z) <= reach), key=abs):
        if not any(_same(s, t) for t in found):
            found.append(s)
    return np.array(found, complex)


def _same(a: complex, b: complex) -> bool:
    """Whether two roots (1/s), each converged by Newton's method, are one."""
    return abs(a - b) <= 1e-6 * max(1.0, abs(a), abs(b))


def _folded(s: complex) -> complex:
    """s or its conjugate, whichever has Im >= 0 (roots of a real loop come in pairs)."""
    return complex(s.real, abs(s.imag))


def _unclaimed(starts, followed, found, reach: float) -> tuple:
    """(roots of ``found`` no followed branch ends on, whether the branches are wrong): two
    ending on one root, or one within ``reach`` (1/s) ending on none of ``found``. A complex
    root of ``found`` stands for itself and its conjugate: two branches may end on it, one
    on each, by the sign of their end's imaginary part, or by their start's, for a start on
    the real axis (two real roots that met go on as a complex pair, and both may have
    followed the root above the axis)."""
    claimed, wrong = set(), False
    # complex starts first: their slot is their end's side; a real start may then take either
    order = sorted(range(len(starts)), key=lambda k: starts[k].imag == 0)
    for start, s in ((starts[k], followed[k]) for k in order):
        hits = [j for j, t in enumerate(found) if _same(_folded(s), t)]
        if not hits:
            wrong |= not abs(s) >= reach * (1.0 - 1e-6)       # NaN too
            continue
        j = hits[0]
        if found[j].imag == 0:
            slots = [(j, 0)]
        else:
            side = 1 if s.imag >= 0 else -1
            slots = [(j, side)] + ([(j, -side)] if start.imag == 0 else [])
        free = [slot for slot in slots if slot not in claimed]
        wrong |= not free
        claimed.update(free[:1])
    return [t for j, t in enumerate(found) if not any(c[0] == j for c in claimed)], wrong


def roots_at(model, starts, tau: float) -> tuple:
    """(followed, others, notes) at delay tau (s): the branches from ``starts`` (1/s, the
    loop's roots at tau = 0) followed to tau (``follow_roots``), in their order; ``others``
    the roots within reach (``SPECTRAL_REACH`` times the fastest start's |s|, ``spectrum``)
    that no branch ends on: the delay's own, come in from the far left; ``notes``
    ``{"refollowed": bool, "ambiguous": bool}``. Where two branches end on one root, or one
    ends on no root of the spectrum (``_checked``), or a step was forced (``_follow``), the
    continuation jumped: it is redone with ``REFOLLOW`` times its steps, and what is still
    unclaimed after that is listed in ``others``; "ambiguous" says the redone one is still
    wrong (its branches' chain modes are then not to be trusted, and a branch forced
    through a step may end off any root; every root of ``others`` is one). Raises
    ValueError where ``follow_roots`` does."""
    starts = np.asarray(starts, complex)
    followed, forced = _follow(model, starts, tau)
    if tau == 0 or not len(starts):
        return followed, np.array([], complex), {"refollowed": False, "ambiguous": False}
    others, wrong = _checked(model, starts, followed, tau)
    still = False
    if wrong or forced:
        steps = min(REFOLLOW * continuation_steps(tau, float(max(abs(starts)))), MOST_STEPS)
        followed, forced = _follow(model, starts, tau, steps)
        others, still = _checked(model, starts, followed, tau)
    return followed, np.array(others, complex), {"refollowed": wrong or forced, "ambiguous": still or forced}


FARTHEST = 200.0        # tau |s|: the farthest a followed root is checked (``_checked``)


def _checked(model, starts, followed, tau: float) -> tuple:
    """(the delay's own roots within reach, whether the branches are wrong): ``_unclaimed``
    against the ``spectrum`` out to ``SPECTRAL_REACH`` times the fastest start's |s|, or
    farther, to the farthest followed root, so that a branch that ended out there is
    checked too (one beyond tau |s| = ``FARTHEST`` is wrong); the delay's own roots are
    those within the first reach."""
    reach = SPECTRAL_REACH * float(max(abs(starts)))
    far = float(max(abs(followed)))
    wide = min(max(reach, 1.05 * far), max(reach, FARTHEST / tau))
    others, wrong = _unclaimed(starts, followed, spectrum(model, tau, wide), wide)
    return [t for t in others if abs(t) <= reach], wrong or not far <= wide

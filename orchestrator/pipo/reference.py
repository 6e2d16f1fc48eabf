"""Monolithic continuous-time reference of a scenario.

The same plant and PIPO controller parameters as the co-simulation, with an ideal actuator
(``u`` = the controller's command, ``du`` its rate), no sampling, no latency, no moving
average and no saturation: the closed loop of eq. (23)-(24), integrated from the same
initial conditions through the same events (controller enable with its ramp, force
pulses) and the same ground motion (``excitation.ground_motion``: the actuator's base at
``xg``, so k1 and c1 act on ``x1 - (xg + u)``). Comparing a run with it shows how much
sampling, latency and the actuator changed the answer. ``controlled=False`` gives the
same plant without control (every g_i = 0, the actuator held at u = 0): the uncontrolled
response a run's plot shows beside the controlled one.

Between events the loop is linear and time-invariant, so each such piece is solved exactly
on the output grid (``exact_piece``: one matrix exponential per distinct interval). Under
ground motion the pieces also end at the ground's corners (``excitation.ground_with_smoothness``:
an Excitation's start, a pulse's end, the envelope's corners), and the ground's share of
each interval, the integral of ``e^{A (h - s)} Bg g(t + s)``, is taken by Gauss-Legendre
quadrature on the ground's own values (``driven_piece``), fine enough for its rate. A
piece across the switch-on ramp (a time-varying gain) is solved on the same grid by
three-stage Gauss-Legendre collocation (``varying_piece``, order 6). The rest is
integrated, with scipy's ``solve_ivp`` (DOP853, rtol 1e-10; Radau for a stiff loop),
imported for it alone: a piece whose output intervals take more than eight lengths, one
too fast for its grid (a driven piece of more than ``MAX_GROUND_NODES`` quadrature nodes,
a ramp of more than ``MAX_SUBSTEPS`` parts of an interval: a stiff loop, a ground far faster
than the outputs, a ramp of a few outputs), and a ramp under a ground of many corners. A
ground faster still, more than ``MAX_INTEGRATED_CYCLES`` of its cycles over a piece left to
the integrator (a sine of kHz on a run of seconds: minutes of solve_ivp and gigabytes of its
steps), gives no reference. A ground with more than ``MAX_BREAKS`` corners in the run (a long table:
a recorded earthquake) does not end pieces at them: an output interval with a corner
inside takes the ground's share part by part between its corners
(``_cornered_shares``). A spectral ground (noise, earthquake) is
a cubic between its nodes, ``T0 / M`` apart (``components.spectral``), so the slope of its
rate ``vg`` has a corner at each, where the quadrature's order drops; on mdof-earthquake
the reference moves by 3e-11 of its peak from one to eight quadrature parts per interval.
On the built-in scenarios, against DOP853 at rtol 1e-13: within 3e-9 of each signal's
peak under the earthquake (mdof-earthquake), 1e-11 under a sine, 5e-13 across the ramp
(the experiments), where the DOP853 at rtol 1e-10 this replaces was within 1e-7; in a
fifth of its time, or less.
"""
from __future__ import annotations

import itertools
import re

import numpy as np

from components.pipo import N_MODES, filter_state_space, smooth_ramp
from components.plant import chain_matrices

from .excitation import ground_with_smoothness
from .roles import find_roles, plant_dofs, value as _param


class ClosedLoop:
    """Continuous closed loop ``p' = (A0 + r A1 + r' A2) p + Bd d`` of eq. (23)-(24).

    State p = [x (m); v (m/s); q_1; ...; q_m] for the active PIPO filters; ``r`` is the
    controller's switch-on factor (1 = fully on). ``u_row``, ``du_row`` give the command
    u = r (u_row p) and du = r (du_row p) + r' (u_row p).
    """

    def __init__(self, m, k, c, omegas, gains, zeta_f):
        """``bg``: the columns of [xg (m), vg (m/s)] in p', the ground entering as u and du do."""
        n = len(m)
        self.n = n
        mass, stiff, damp = (np.array(a) for a in chain_matrices(m, k, c))
        minv = np.diag(1.0 / np.asarray(m, float))
        self.modes = [(w, g) for w, g in zip(omegas, gains) if g != 0.0]
        nq = 2 * len(self.modes)
        size = 2 * n + nq
        a0 = np.zeros((size, size))
        a0[:n, n:2 * n] = np.eye(n)
        a0[n:2 * n, :n] = -minv @ stiff
        a0[n:2 * n, n:2 * n] = -minv @ damp
        u_row = np.zeros(size)
        du_row = np.zeros(size)
        for j, (w, g) in enumerate(self.modes):
            a, b, cmat, d = (np.array(x, float) for x in filter_state_space(w, g, zeta_f))
            s = 2 * n + 2 * j
            a0[s:s + 2, s:s + 2] = a
            a0[s:s + 2, 0] = b[:, 0]
            u_row[s:s + 2] = cmat[0]
            du_row[s:s + 2] = cmat[1]
            du_row[0] += d[1]
        force_u = np.zeros(size)
        force_u[n] = k[0] / m[0]        # acceleration of mass 1 per metre of u
        force_du = np.zeros(size)
        force_du[n] = c[0] / m[0]       # per m/s of du
        self.a0 = a0
        self.a1 = np.outer(force_u, u_row) + np.outer(force_du, du_row)
        self.a2 = np.outer(force_du, u_row)
        self.bg = np.column_stack([force_u, force_du])
        self.bd = np.zeros((size, n))
        self.bd[n:2 * n, :] = minv
        self.u_row, self.du_row = u_row, du_row

    @property
    def ac(self) -> np.ndarray:
        """Closed-loop matrix with the controller fully on (eq. 23-24)."""
        return self.a0 + self.a1


def build_closed_loop(scn, loaded, controlled: bool = True):
    roles = find_roles(scn, loaded)
    plant, ctrl = roles.plant, roles.controller
    if not roles.loop:
        return None, plant, ctrl
    lp, pp = loaded[plant], scn.instances[plant].parameters
    n = plant_dofs(lp)
    m = [_param(lp, pp, f"m{i}") for i in range(1, n + 1)]
    k = [_param(lp, pp, f"k{i}") for i in range(1, n + 1)]
    c = [_param(lp, pp, f"c{i}") for i in range(1, n + 1)]
    lc, pc = loaded[ctrl], scn.instances[ctrl].parameters
    omegas = [_param(lc, pc, f"omega{i}") for i in range(1, N_MODES + 1)]
    gains = [_param(lc, pc, f"g{i}") if controlled else 0.0 for i in range(1, N_MODES + 1)]
    return ClosedLoop(m, k, c, omegas, gains, _param(lc, pc, "zeta_f")), plant, ctrl


GAUSS_NODES = 3          # Gauss-Legendre nodes per step of a driven piece: exact for an input of degree 5
STEP_RATE = 0.25         # rad: the most (rate of the input + spectral radius of the loop) x step a driven step spans
MAX_SUBSTEPS = 16        # steps per output interval of a varying piece; beyond, the piece is integrated
MAX_GROUND_NODES = 30_000_000  # quadrature nodes of a driven piece (the ground's values: about 10 s); beyond, integrated
CHUNK_NODES = 1 << 20          # of them evaluated at once (48 MB): the memory does not grow with the piece
MAX_INTEGRATED_CYCLES = 2000   # of the ground's fastest rate over a piece solve_ivp integrates; beyond, no reference
MAX_BREAKS = 64          # corners of the ground motion a reference ends pieces at; beyond, ``_cornered_shares``


def _intervals(t0: float, t1: float, ts, max_steps: int):
    """The intervals from ``t0`` through the times ``ts`` to ``t1`` (s): (steps, which, lengths):
    each interval's length, the index of its distinct length (to rounding), one length of
    each; None when there are more than ``max_steps`` distinct lengths."""
    steps = np.diff(np.concatenate([[t0], ts, [t1]]))
    scale = float(steps.max()) if len(steps) and steps.max() > 0 else 1.0
    distinct, which = np.unique(np.round(steps / scale, 12), return_inverse=True)
    if len(distinct) > max_steps:
        return None
    return steps, which, [float(steps[which == k][0]) for k in range(len(distinct))]


def _recur(maps, which, drive, p, count: int):
    """``p <- Phi p + drive_k`` over the intervals (``maps[which[k]]`` = Phi): the states at
    the ends of the first ``count`` intervals as columns, and the last state."""
    out = np.empty((len(p), count))
    y = np.asarray(p, float)
    for k, i in enumerate(which.tolist()):
        y = maps[i] @ y + drive[k]
        if k < count:
            out[:, k] = y
    return out, y


def _flow(a, c, h: float):
    """(Phi, Gamma) = (e^{a h}, the response to the constant input ``c`` over ``h`` s)."""
    from components.linalg import expm
    size = len(c)
    aug = np.zeros((size + 1, size + 1))
    aug[:size, :size], aug[:size, size] = a, c
    e = np.array(expm((aug * h).tolist()))
    return e[:size, :size], e[:size, size]


def exact_piece(a, c, p, t0: float, t1: float, ts, max_steps: int = 8):
    """Solution of ``p' = a p + c`` from ``p`` at ``t0`` (s) to ``t1``: (states at
    the times ``ts`` in [t0, t1] as columns, p(t1)), exact to rounding: each interval is
    ``p <- Phi p + Gamma`` with ``[Phi Gamma] = expm([[a, c], [0, 0]] dt)``, one matrix
    exponential per distinct interval (``components.linalg.expm``, the plant FMU's own).
    None when the intervals between the times take more than ``max_steps`` lengths."""
    cut = _intervals(t0, t1, ts, max_steps)
    if cut is None:
        return None
    steps, which, lengths = cut
    flows = [_flow(a, c, h) for h in lengths]
    drive = np.array([g for _, g in flows])[which]
    return _recur([phi for phi, _ in flows], which, drive, p, len(ts))


def driven_piece(a, c, bg, ground, p, t0: float, t1: float, ts, rate: float, max_steps: int = 8, corners=()):
    """Solution of ``p' = a p + c + bg g(t)`` with ``g`` (``ground``: t -> (xg m, vg m/s))
    smooth on [t0, t1] but at ``corners`` (s) and varying no faster than ``rate`` rad/s:
    (states at ``ts`` as columns, p(t1)), as ``exact_piece`` with the ground's share of
    each interval, the integral of ``e^{a (h - s)} bg g(t + s)`` over it, by Gauss-Legendre
    quadrature (``GAUSS_NODES`` nodes on each of S equal parts of the interval, S the least
    for which (rate + the spectral radius of a) times a part is at most ``STEP_RATE``: for
    a ground smooth on the interval its error is then about 1e-10 of the ground's share; a
    corner in a derivative of g within the interval lowers the order, the module
    docstring). An interval with one of ``corners`` inside is integrated piecewise between
    them (``_cornered_shares``). None beyond ``max_steps`` distinct intervals or
    ``MAX_GROUND_NODES`` nodes in all: the caller integrates the piece instead."""
    from components.linalg import expm
    cut = _intervals(t0, t1, ts, max_steps)
    if cut is None:
        return None
    steps, which, lengths = cut
    fastest = rate + float(np.max(np.abs(np.linalg.eigvals(a)))) if len(a) else rate
    span = fastest * max(lengths) / STEP_RATE
    if not np.isfinite(span) or max(1.0, np.ceil(span)) * GAUSS_NODES * len(steps) > MAX_GROUND_NODES:
        return None
    parts = max(1, int(np.ceil(span)))
    x, w = np.polynomial.legendre.leggauss(GAUSS_NODES)
    fractions = ((np.arange(parts)[:, None] + (1.0 + x[None, :]) / 2.0) / parts).ravel()   # of an interval
    weights = np.tile(w / (2.0 * parts), parts)
    starts = np.concatenate([[t0], ts])[:len(steps)]
    flows = [_flow(a, c, h) for h in lengths]
    gains = [np.stack([wq * h * np.array(expm((a * (h * (1.0 - f))).tolist())) @ bg
                       for f, wq in zip(fractions, weights)]) for h in lengths]     # per length: nodes x size x 2
    drive = np.empty((len(steps), len(p)))
    chunk = max(1, CHUNK_NODES // len(fractions))       # intervals whose ground values are held at once
    for lo in range(0, len(steps), chunk):
        hi = min(lo + chunk, len(steps))
        nodes = starts[lo:hi, None] + steps[lo:hi, None] * fractions[None, :]
        g = np.fromiter(itertools.chain.from_iterable(map(ground, nodes.ravel().tolist())), float,
                        2 * nodes.size).reshape(hi - lo, len(fractions), 2)      # no tuple per node kept
        for k in range(len(lengths)):
            sel = which[lo:hi] == k
            drive[lo:hi][sel] = np.einsum("knj,nij->ki", g[sel], gains[k]) + flows[k][1]
    if len(corners):
        shares = _cornered_shares(a, bg, ground, starts, steps, corners, fastest)
        if shares is None:
            return None
        for k, share in shares.items():
            drive[k] = share + flows[which[k]][1]
    return _recur([phi for phi, _ in flows], which, drive, p, len(ts))


MAX_CONDITION = 1e8       # of a's eigenvectors, for the kernels of ``_cornered_shares``


def _cornered_shares(a, bg, ground, starts, steps, corners, fastest: float):
    """{interval index: the ground's share of that interval} for each interval (from
    ``starts`` (s), ``steps`` long) with a corner strictly inside: the integral taken part
    by part between its corners, Gauss-Legendre on each part as ``driven_piece``'s, with the
    kernels ``e^{a tau} bg`` at the nodes' own tau from a's eigenvectors, V e^{L tau} V^-1
    (one decomposition for every node of every such interval). None when the eigenvectors
    are too ill-conditioned (``MAX_CONDITION``): the caller integrates the piece."""
    corners = np.asarray(sorted(corners), float)
    ends = starts + steps
    where = np.searchsorted(starts, corners, side="right") - 1
    inside = (where >= 0) & (corners > starts[np.clip(where, 0, None)]) & (corners < ends[np.clip(where, 0, None)])
    if not inside.any():
        return {}
    lam, vec = np.linalg.eig(a)
    if not np.all(np.isfinite(lam)) or np.linalg.cond(vec) > MAX_CONDITION:
        return None
    left = np.linalg.solve(vec, bg.astype(complex))                          # V^-1 bg
    x, w = np.polynomial.legendre.leggauss(GAUSS_NODES)
    jobs = []                                                                # (interval, node time s, weight s, tau s)
    for k in np.unique(where[inside]).tolist():
        cuts = [starts[k]] + corners[inside & (where == k)].tolist() + [ends[k]]
        for lo, hi in zip(cuts, cuts[1:]):
            n_parts = max(1, int(np.ceil(fastest * (hi - lo) / STEP_RATE)))
            width = (hi - lo) / n_parts
            for j in range(n_parts):
                mid = lo + (j + 0.5) * width
                for xq, wq in zip(x, w):
                    at = mid + 0.5 * width * xq
                    jobs.append((k, at, 0.5 * width * wq, ends[k] - at))
    k_of = np.array([j[0] for j in jobs])
    g = np.array([ground(j[1]) for j in jobs], float)                         # nodes x 2
    weight = np.array([j[2] for j in jobs])
    tau = np.array([j[3] for j in jobs])
    modal = np.exp(np.outer(tau, lam)) * (left @ g.T).T * weight[:, None]    # nodes x size: e^{L tau} V^-1 bg g w
    shares = (modal @ vec.T).real                                            # nodes x size
    out = {}
    for k in np.unique(k_of).tolist():
        out[k] = shares[k_of == k].sum(axis=0)
    return out


# three-stage Gauss-Legendre collocation (order 6; J. C. Butcher, Math. Comp. 18 (1964)
# 50-64; E. Hairer, G. Wanner, Solving Ordinary Differential Equations II, Table IV.5.2)
_R15 = 15.0 ** 0.5
GAUSS3_C = np.array([0.5 - _R15 / 10.0, 0.5, 0.5 + _R15 / 10.0])
GAUSS3_A = np.array([[5.0 / 36.0, 2.0 / 9.0 - _R15 / 15.0, 5.0 / 36.0 - _R15 / 30.0],
                     [5.0 / 36.0 + _R15 / 24.0, 2.0 / 9.0, 5.0 / 36.0 - _R15 / 24.0],
                     [5.0 / 36.0 + _R15 / 30.0, 2.0 / 9.0 + _R15 / 15.0, 5.0 / 36.0]])
GAUSS3_B = np.array([5.0 / 18.0, 4.0 / 9.0, 5.0 / 18.0])
VARYING_STEP_RATE = 0.1   # rad: the most (rate of the loop's change + its spectral radius) x step of a varying piece


def varying_piece(matrix_at, force_at, p, t0: float, t1: float, ts, rate: float):
    """Solution of ``p' = M(t) p + f(t)`` (``matrix_at(t)``, ``force_at(t)``, smooth on
    [t0, t1]) from ``p`` at ``t0`` (s): (states at ``ts`` as columns, p(t1)), by
    three-stage Gauss-Legendre collocation (order 6, A-stable) on the intervals between
    the times, each in S equal steps, S the least for which ``rate`` (rad/s: how fast M
    and f change, plus M's spectral radius) times a step is at most ``VARYING_STEP_RATE``;
    each step one linear solve of the three stages. None beyond ``MAX_SUBSTEPS`` steps per
    interval (a stiff loop): the caller integrates the piece instead."""
    steps = np.diff(np.concatenate([[t0], ts, [t1]]))
    span = rate * float(steps.max(initial=0.0)) / VARYING_STEP_RATE
    if not np.isfinite(span) or span > MAX_SUBSTEPS:
        return None
    parts = max(1, int(np.ceil(span)))
    n = len(p)
    eye = np.eye(3 * n)
    out = np.empty((n, len(ts)))
    y = np.asarray(p, float)
    t = float(t0)
    for k, step in enumerate(steps.tolist()):
        h = step / parts
        for part in range(parts):
            at = t + part * h + GAUSS3_C * h
            ms = np.stack([matrix_at(x) for x in at.tolist()])               # 3 x n x n
            fs = np.stack([force_at(x) for x in at.tolist()])                # 3 x n
            big = eye - h * (GAUSS3_A[:, :, None, None] * ms[None]).transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)
            stages = np.linalg.solve(big, np.tile(y, 3) + h * (GAUSS3_A @ fs).ravel()).reshape(3, n)
            y = y + h * (GAUSS3_B @ (np.einsum("sij,sj->si", ms, stages) + fs))
        t += step
        if k < len(ts):
            out[:, k] = y
    return out, y


def simulate_reference(scn, loaded, t_eval, controlled: bool = True, signals=None) -> dict | None:
    """Reference signals on ``t_eval`` (s): {"plant.x1": array, ..., "controller.u_cmd": ...}.

    None when the scenario has no Plant{n}DOF and PIPOController instance (or the loop is
    too stiff to integrate). ``signals``: the run's recorded signals on ``t_eval``, for
    ground motion that no Excitation drives. Steps: the loop and its initial state, the
    events as a schedule of pieces, each piece solved (``_solve_piece``), the outputs."""
    loop, plant, ctrl = build_closed_loop(scn, loaded, controlled)
    if loop is None:
        return None
    n = loop.n
    lp, pp = loaded[plant], scn.instances[plant].parameters
    lc, pc = loaded[ctrl], scn.instances[ctrl].parameters
    p = np.zeros(loop.a0.shape[0])
    p[:n] = [_param(lp, pp, f"x{i}_start") for i in range(1, n + 1)]
    p[n:2 * n] = [_param(lp, pp, f"v{i}_start") for i in range(1, n + 1)]
    enabled = bool(_param(lc, pc, "enable"))
    ramp = _Ramp(float(_param(lc, pc, "ramp_time")), 0.0 if enabled else None)
    forces = np.array([_param(lp, pp, f"d{i}") for i in range(1, n + 1)], float)
    ground, smooth = ground_with_smoothness(scn, loaded, plant, t_eval, signals)    # recorded: on t_eval
    changes = _changes(scn, plant, ctrl)
    t_eval = np.asarray(t_eval, float)
    stop = float(t_eval[-1])
    if smooth is not None:            # the corners within the run; many: inside the pieces' intervals
        smooth = (smooth[0], [t for t in smooth[1] if 0.0 < t < stop])
    corners = smooth[1] if smooth is not None and len(smooth[1]) <= MAX_BREAKS else ()
    method = _method(loop, stop)
    if method is None:
        return None
    state = {"enable": enabled, **{f"d{i + 1}": forces[i] for i in range(n)}}
    prior = dict(state)
    pieces, ci = [], 0
    for a, b in zip(*_bounds(changes, stop, ramp, state, corners)):
        while ci < len(changes) and changes[ci][0] <= a:       # the events due at the piece's start
            _apply_change(changes[ci], state, prior, ramp)
            ci += 1
        d = np.array([state[f"d{i + 1}"] for i in range(n)], float)
        mask = (t_eval >= a) & ((t_eval < b) | (b >= stop))
        solved = _solve_piece(loop, ramp, ground, d, p, a, b, t_eval[mask], method, smooth)
        if solved is None:
            return None
        (ts, ys, factors), p = solved
        if len(ts):
            pieces.append((ts, ys, factors))
    return _reference_outputs(loop, plant, ctrl, pieces)


class _Ramp:
    """The controller's switch-on factor r(t) and its rate (1/s): smooth over ``ramp_time``
    (s) from ``t_on`` (s; None: switched off)."""

    def __init__(self, ramp_time: float, t_on):
        self.ramp_time, self.t_on = ramp_time, t_on

    def factor(self, t):
        if self.t_on is None:
            return 0.0, 0.0
        if self.ramp_time <= 0.0:
            return 1.0, 0.0
        r, slope = smooth_ramp((t - self.t_on) / self.ramp_time)
        return r, slope / self.ramp_time

    def steady(self, a: float) -> bool:
        """r is constant from ``a`` (s) on."""
        return self.t_on is None or self.ramp_time <= 0.0 or a >= self.t_on + self.ramp_time


def _changes(scn, plant: str, ctrl: str) -> list:
    """[(time s, key, value)] of the events on the controller's ``enable`` and the plant's
    forces ``d_i``, sorted; a pulse's end has value None (back to the value before)."""
    changes = []
    for ev in scn.events:
        inst, var = ev.target.split(".", 1)
        if inst == ctrl and var == "enable":
            changes.append((float(ev.time), "enable", bool(ev.value)))
            if ev.duration is not None:
                changes.append((float(ev.time + ev.duration), "enable", None))
        elif inst == plant and re.fullmatch(r"d\d+", var):
            changes.append((float(ev.time), var, float(ev.value)))
            if ev.duration is not None:
                changes.append((float(ev.time + ev.duration), var, None))
    changes.sort(key=lambda x: x[0])
    return changes


def _method(loop, stop: float):
    """DOP853, Radau for a stiff loop (a tiny mass, a huge stiffness), or None beyond reason
    (an explicit integrator would take millions of steps)."""
    with np.errstate(all="ignore"):
        rho = float(np.max(np.abs(np.linalg.eigvals(loop.a0 + loop.a1)))) if loop.a0.size else 0.0
    if not np.isfinite(rho) or rho * max(stop, 1e-9) > 1e8:
        return None
    return "Radau" if rho * max(stop, 1e-9) > 2e4 else "DOP853"


def _ramp_starts(changes: list, state: dict, ramp: _Ramp) -> list:
    """The times (s) a ramp starts after t = 0, as ``_apply_change`` will start them: an
    ``enable`` event, or the end of a pulse that switched the controller off."""
    state, prior, probe = dict(state), dict(state), _Ramp(ramp.ramp_time, ramp.t_on)
    starts = []
    for change in changes:
        before = probe.t_on
        _apply_change(change, state, prior, probe)
        if probe.t_on is not None and probe.t_on != before:
            starts.append(probe.t_on)
    return starts


def _bounds(changes: list, stop: float, ramp: _Ramp, state: dict, corners=()) -> tuple:
    """(starts, ends) of the pieces (s): split at every event, ramp end, corner of the
    ground motion (``corners``, s) and the stop; ``state``: the events' values at t = 0."""
    ramp_time = ramp.ramp_time
    ramp_ends = [t + ramp_time for t in _ramp_starts(changes, state, ramp)] if ramp_time > 0 else []
    bounds = sorted({0.0, stop, *[c[0] for c in changes if c[0] < stop], *[t for t in ramp_ends if t < stop],
                     *[t for t in corners if 0.0 < t < stop]})
    if ramp.t_on is not None and ramp_time > 0:
        bounds = sorted(set(bounds) | {min(stop, ramp_time)})
    return bounds[:-1], bounds[1:]


def _apply_change(change, state: dict, prior: dict, ramp: _Ramp) -> None:
    """One event at the start of a piece: the new value (a pulse's end: the prior one), and
    the ramp's start on a rising ``enable``."""
    t, key, value = change
    if value is None:
        value = prior[key]
    else:
        prior[key] = state[key]
    if key == "enable" and value and not state["enable"]:
        ramp.t_on = t
    if key == "enable" and not value:
        ramp.t_on = None
    state[key] = value


def _solve_piece(loop, ramp: _Ramp, ground, d, p, a: float, b: float, ts, method: str, smooth=None):
    """((ts, states on ts, r and r' on ts), state at b) of one piece [a, b] (s): on the grid
    (``_on_grid``) where it can be, else by ``solve_ivp`` (``_integrated``). None if it fails."""
    solved = _on_grid(loop, ramp, ground, d, p, a, b, ts, smooth)
    if solved is None:
        if ground is not None and smooth is not None and smooth[0] * (b - a) / (2 * np.pi) > MAX_INTEGRATED_CYCLES:
            return None       # too fast for the grid and too long to integrate (module docstring)
        solved = _integrated(loop, ramp, ground, d, p, a, b, ts, method)
        if solved is None:
            return None
    ys, p = solved
    return (ts, ys, np.array([ramp.factor(t) for t in ts])), p


def _on_grid(loop, ramp: _Ramp, ground, d, p, a: float, b: float, ts, smooth):
    """(states on ts, state at b) of a piece solved on the output grid: where r is constant,
    exactly without ground motion (``exact_piece``) and with a ground that is smooth on the
    piece (``smooth``: its rate and corners, ``excitation.ground_with_smoothness``) by
    ``driven_piece``; across the switch-on ramp by ``varying_piece``. None where these
    refuse (a stiff loop, a ground of many corners)."""
    force = loop.bd @ d
    inner = [t for t in smooth[1] if a < t < b] if smooth is not None else []     # corners no piece ends at
    if ramp.steady(a):
        a_mat = loop.a0 + ramp.factor(a)[0] * loop.a1
        if ground is None:
            return exact_piece(a_mat, force, p, a, b, ts)
        return driven_piece(a_mat, force, loop.bg, ground, p, a, b, ts, smooth[0], corners=inner) \
            if smooth is not None else None
    if ground is not None and (smooth is None or inner):
        return None

    def matrix_at(t):
        r, rdot = ramp.factor(t)
        return loop.a0 + r * loop.a1 + rdot * loop.a2
    force_at = (lambda t: force) if ground is None else (lambda t: force + loop.bg @ ground(t))
    fastest = float(np.max(np.abs(np.linalg.eigvals(loop.ac)))) + np.pi / ramp.ramp_time \
        + (smooth[0] if smooth is not None else 0.0)      # the loop's, the ramp's cosine's and the ground's
    return varying_piece(matrix_at, force_at, p, a, b, ts, fastest)


def _integrated(loop, ramp: _Ramp, ground, d, p, a: float, b: float, ts, method: str):
    """(states on ts, state at b) of a piece by scipy's ``solve_ivp`` (imported for this
    alone), or None if it fails."""
    from scipy.integrate import solve_ivp
    factor = ramp.factor

    def free(t, y, d=d):
        r, rdot = factor(t)
        return loop.a0 @ y + r * (loop.a1 @ y) + rdot * (loop.a2 @ y) + loop.bd @ d

    def moved(t, y, d=d):           # free's sum, then the ground's term, in one call
        r, rdot = factor(t)
        return loop.a0 @ y + r * (loop.a1 @ y) + rdot * (loop.a2 @ y) + loop.bd @ d + loop.bg @ ground(t)

    sol = solve_ivp(free if ground is None else moved, (a, b), p, method=method, rtol=1e-10, atol=1e-13,
                    dense_output=True)
    if not sol.success:
        return None
    return (sol.sol(ts) if len(ts) else None), sol.y[:, -1]


def _reference_outputs(loop, plant: str, ctrl: str, pieces: list) -> dict:
    """The pieces joined: time (s), every x_i (m) and v_i (m/s), u_cmd (m) and du_cmd (m/s)."""
    n = loop.n
    t_all = np.concatenate([x[0] for x in pieces])
    y_all = np.concatenate([x[1] for x in pieces], axis=1)
    r_all = np.concatenate([x[2] for x in pieces])
    u_raw = loop.u_row @ y_all
    out = {"time": t_all}
    for i in range(n):
        out[f"{plant}.x{i + 1}"] = y_all[i]
        out[f"{plant}.v{i + 1}"] = y_all[n + i]
    out[f"{ctrl}.u_cmd"] = r_all[:, 0] * u_raw
    out[f"{ctrl}.du_cmd"] = r_all[:, 0] * (loop.du_row @ y_all) + r_all[:, 1] * u_raw
    return out

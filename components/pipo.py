"""Digital SIMO PIPO controller, paper eq. (4)-(5) and (14)-(21). Standard library only.

Each targeted mode i has the PIPO filter of eq. (5),
``H_i(s) = g_i (2 zf w_i s + w_i^2) / (s^2 + 2 zf w_i s + w_i^2)``, driven by the measured
first-floor displacement x (m); the command is the sum of the filter outputs (eq. 14-21):
``u = u_1 + ... + u_m`` (m). The controller is sampled: its sample period T (s) is its
communication step. At each sample it reads x, passes it through an optional moving average
of ``ma_window`` samples, evaluates every filter's output and rate, and updates the filter
states; the command holds until the next sample.

Discretisations (per filter, per sample period, computed once and cached):
``TUSTIN``: bilinear transform pre-warped at w_i, so the discrete filter's response equals
``H_i(j w_i)`` exactly at the targeted frequency; ``ZOH``: the exact discretisation of the
filter under a zero-order-held input (the filter's output at the sample instants equals
the continuous filter's for a staircase input). The rate output ``du`` (m/s) is the same
discretisation applied to ``s H_i(s)``, so it is consistent with ``u``.
"""
from __future__ import annotations

import math

from . import linalg
from .errors import InputValueError, ParameterError, check

TUSTIN = 1
ZOH = 2
METHODS = {TUSTIN: "tustin", ZOH: "zoh"}
N_MODES = 4


def filter_state_space(omega: float, gain: float, zeta_f: float):
    """Continuous state space of eq. (5) with outputs [u; du]: (A, B, C, D) as lists.

    State q = [q1, q2], q1' = q2, q2' = -w^2 q1 - 2 zf w q2 + x;
    ``u = g (w^2 q1 + 2 zf w q2)`` and ``du = u'`` (so C_du = C_u A, D_du = C_u B).
    """
    a = [[0.0, 1.0], [-omega * omega, -2.0 * zeta_f * omega]]
    b = [[0.0], [1.0]]
    c_u = [gain * omega * omega, 2.0 * gain * zeta_f * omega]
    c_du = linalg.matmul([c_u], a)[0]
    d_du = linalg.matmul([c_u], b)[0][0]
    return a, b, [c_u, c_du], [0.0, d_du]


def discretise(omega: float, gain: float, zeta_f: float, period: float, method: int):
    """Discrete filter (Phi, Gamma, Cd, Dd) for sample ``period`` (s) by ``method``."""
    a, b, c, d = filter_state_space(omega, gain, zeta_f)
    if method == ZOH:
        aug = linalg.block([[linalg.scale(a, period), linalg.scale(b, period)]]) + [[0.0, 0.0, 0.0]]
        e = linalg.expm(aug)
        phi = linalg.sub(e, 0, 2, 0, 2)
        gamma = [row[0] for row in linalg.sub(e, 0, 2, 2, 3)]
        return phi, gamma, c, d
    # Tustin pre-warped at omega: s = (2 / Tp) (z - 1) / (z + 1) with Tp = 2 tan(w T / 2) / w
    tp = 2.0 * math.tan(omega * period / 2.0) / omega
    half = linalg.scale(a, tp / 2.0)
    ima = linalg.add(linalg.identity(2), half, -1.0)
    phi = linalg.solve(ima, linalg.add(linalg.identity(2), half))
    gamma_m = linalg.solve(ima, linalg.scale(b, tp))
    ima_inv = linalg.inverse(ima)
    cd = linalg.matmul(c, ima_inv)
    dd = [d[i] + 0.5 * linalg.matmul([c[i]], gamma_m)[0][0] for i in range(2)]
    return phi, [row[0] for row in gamma_m], cd, dd


MAX_MA_WINDOW = 1_000_000     # samples (1000 s at 1 ms): the window is a list of that many samples


def validate_controller(omegas, gains, zeta_f, method, ma_window, ramp_time, u_limit, period=None):
    """Raise ParameterError naming every refused parameter."""
    problems: list = []
    check(problems, math.isfinite(zeta_f) and zeta_f > 0.0, f"zeta_f = {zeta_f!r} must be > 0")
    check(problems, method in METHODS,
          f"discretization = {method!r} must be one of " + ", ".join(f"{k} ({v})" for k, v in METHODS.items()))
    check(problems, int(ma_window) == ma_window and 1 <= ma_window <= MAX_MA_WINDOW,
          f"ma_window = {ma_window!r} samples must be an integer from 1 to {MAX_MA_WINDOW}")
    check(problems, math.isfinite(ramp_time) and ramp_time >= 0.0, f"ramp_time = {ramp_time!r} s must be >= 0")
    check(problems, u_limit > 0.0, f"u_limit = {u_limit!r} m must be > 0")
    for i, (w, g) in enumerate(zip(omegas, gains), start=1):
        check(problems, math.isfinite(g), f"g{i} = {g!r} must be finite")
        if g != 0.0:
            check(problems, math.isfinite(w) and w > 0.0, f"omega{i} = {w!r} rad/s must be > 0 when g{i} != 0")
            if period is not None and method == TUSTIN and math.isfinite(w) and w > 0.0:
                check(problems, w * period < math.pi,
                      f"omega{i} = {w!r} rad/s is at or above the Nyquist frequency pi/T = {math.pi / period:.6g} rad/s "
                      f"of the sample period T = {period!r} s (Tustin pre-warping needs omega T < pi)")
    if problems:
        raise ParameterError(problems)


def smooth_ramp(s: float):
    """Raised-cosine switch-on: value and slope (per unit s) for s in [0, 1]."""
    if s >= 1.0:
        return 1.0, 0.0
    if s <= 0.0:
        return 0.0, 0.0
    return 0.5 * (1.0 - math.cos(math.pi * s)), 0.5 * math.pi * math.sin(math.pi * s)


class PIPOController:
    """Sampled SIMO PIPO controller (paper eq. 14-21); see the module docstring.

    Parameters: ``omegas`` (rad/s) and ``gains`` (gain 0 switches a mode off), ``zeta_f``,
    ``method`` (TUSTIN or ZOH), ``ma_window`` (samples, 1 = off), ``ramp_time`` (s, raised
    cosine switch-on when ``enable`` becomes true; 0 = instant), ``u_limit`` (m, command
    saturation; the rate is 0 while saturated).
    """

    def __init__(self, omegas, gains, zeta_f=0.3, method=TUSTIN, ma_window=1, ramp_time=0.0, u_limit=1.0):
        self.omegas = [float(w) for w in omegas]
        self.gains = [float(g) for g in gains]
        self.zeta_f = float(zeta_f)
        self.method = int(method)
        self.ma_window = int(ma_window) if float(ma_window).is_integer() else ma_window
        self.ramp_time = float(ramp_time)
        self.u_limit = float(u_limit)
        validate_controller(self.omegas, self.gains, self.zeta_f, self.method, self.ma_window,
                            self.ramp_time, self.u_limit)
        self._cache: dict = {}
        self._banks: dict = {}       # period -> the filter bank compiled for it (``_compile_bank``)
        self.reset()

    def retune(self, omegas, gains, zeta_f, u_limit) -> None:
        """Change the tunable parameters mid-run, keeping the filter states."""
        omegas, gains = [float(w) for w in omegas], [float(g) for g in gains]
        validate_controller(omegas, gains, float(zeta_f), self.method, self.ma_window, self.ramp_time, float(u_limit))
        self.omegas, self.gains, self.zeta_f, self.u_limit = omegas, gains, float(zeta_f), float(u_limit)
        self._cache.clear()
        self._banks.clear()

    def reset(self) -> None:
        self.q = [[0.0, 0.0] for _ in self.omegas]
        self._buffer: list = []
        self._pos = 0
        self._was_enabled = False
        self._t_on = 0.0
        self.u = 0.0
        self.du = 0.0
        self.u_modes = [0.0] * len(self.omegas)

    def _filters(self, period: float):
        cached = self._cache.get(period)
        if cached is None:
            validate_controller(self.omegas, self.gains, self.zeta_f, self.method, self.ma_window,
                                self.ramp_time, self.u_limit, period)
            cached = [(i, discretise(w, g, self.zeta_f, period, self.method))
                      for i, (w, g) in enumerate(zip(self.omegas, self.gains)) if g != 0.0]
            self._cache[period] = cached
        return cached

    def _average(self, x: float) -> float:
        n = self.ma_window
        if n == 1:
            return x
        if not self._buffer:
            self._buffer = [x] * n  # start from the first sample: no switch-on transient
        self._buffer[self._pos] = x
        self._pos = (self._pos + 1) % n
        return math.fsum(self._buffer) / n

    def sample(self, t: float, period: float, x: float, enable: bool) -> None:
        """Take the sample at time ``t`` (s) with sample period ``period`` (s).

        Sets ``u`` (m), ``du`` (m/s) and ``u_modes`` to the command held over
        ``[t, t + period)``, then advances the filter states to the next sample. A
        measurement that is not finite is refused (InputValueError), the filters' state
        untouched (they would hold it for good, and no saturation bounds a NaN command), the
        command held still (its rate 0), or 0 if ``enable`` is off.
        """
        if not -math.inf < x < math.inf:
            self._was_enabled = self._was_enabled and bool(enable)
            self.u, self.du = (self.u, 0.0) if enable else (0.0, 0.0)     # held still; off is off
            raise InputValueError(f"the measured x = {x!r} m is not finite: the sample is refused and the command "
                                  f"held (u_cmd = {self.u!r} m, du_cmd = 0); the filters would keep a NaN for good, "
                                  "and u_limit does not bound a NaN command")
        xf = self._average(x) if self.ma_window != 1 else x
        bank = self._banks.get(period)
        if bank is None:
            bank = self._banks[period] = _compile_bank(self._filters(period))
        u_sum, du_sum = bank(self.q, self.u_modes, xf)
        if enable and not self._was_enabled:
            self._t_on = t
        self._was_enabled = bool(enable)
        if not enable:
            self.u = self.du = 0.0
            return
        if self.ramp_time > 0.0:
            r, slope = smooth_ramp((t - self._t_on) / self.ramp_time)
            u, du = r * u_sum, r * du_sum + slope / self.ramp_time * u_sum
        else:
            u, du = u_sum, du_sum
        if abs(u) > self.u_limit:
            u, du = math.copysign(self.u_limit, u), 0.0
        self.u, self.du = u, du


def _compile_bank(filters):
    """One sample of the active filters (``PIPOController._filters``) as a function of plain
    floats, ``bank(q, modes, xf) -> (u_sum, du_sum)``: each filter's output ``y`` and rate
    ``dy`` from its state ``q[i]`` and the sample ``xf``, its state advanced (a new list in
    ``q[i]``), ``y`` written to ``modes[i]``. The same products and sums, in the same order,
    as the loop it replaces (``u_sum = 0.0 + y_1 + y_2 ...``), with the discretisation's
    entries written in as constants (``repr`` reads back exactly): the numbers are bit for
    bit the same, and a sample makes no lookup and no call."""
    lines = ["def bank(q, modes, xf):"]
    ys, dys = [], []
    for i, (phi, gamma, cd, dd) in filters:
        c = [[float(v) for v in row] for row in cd]
        lines += [f"    a, b = q[{i}]",
                  f"    y{i} = {c[0][0]!r} * a + {c[0][1]!r} * b + {float(dd[0])!r} * xf",
                  f"    dy{i} = {c[1][0]!r} * a + {c[1][1]!r} * b + {float(dd[1])!r} * xf",
                  f"    q[{i}] = [{float(phi[0][0])!r} * a + {float(phi[0][1])!r} * b + {float(gamma[0])!r} * xf, "
                  f"{float(phi[1][0])!r} * a + {float(phi[1][1])!r} * b + {float(gamma[1])!r} * xf]",
                  f"    modes[{i}] = y{i}"]
        ys.append(f"y{i}")
        dys.append(f"dy{i}")
    lines.append(f"    return {' + '.join(['0.0'] + ys)}, {' + '.join(['0.0'] + dys)}")
    namespace: dict = {}
    exec(compile("\n".join(lines), "<PIPO filter bank>", "exec"), namespace)
    return namespace["bank"]

"""Stationary random signals by spectral representation, evaluated exactly on a fixed grid.

Standard library only: this module runs inside the Excitation FMU.

A zero-mean stationary process with two-sided power spectral density ``S(omega)`` is
simulated as a sum of cosines with seeded, independent, uniformly distributed phases
(M. Shinozuka, G. Deodatis, "Simulation of stochastic processes by spectral representation",
Appl. Mech. Rev. 44(4), 191-204, 1991, eq. 45-46)::

    x(t) = sum_{k=1..N} a_k cos(omega_k t + phi_k),   omega_k = k domega,
    a_k = 2 sqrt(S(omega_k) domega),   domega = 2 pi / T0,   phi_k ~ U[0, 2 pi)

so that ``E[x^2] = sum a_k^2 / 2 = 2 sum S(omega_k) domega`` (the two-sided integral of S
over ``|omega| <= N domega``), and x repeats with period ``T0`` (s). The phases are drawn in
order k = 1..N from ``random.Random(seed)`` (Mersenne Twister: the same seed gives the same
phases on every platform and Python version).

Evaluation: x and its exact derivative ``x'(t) = -sum a_k omega_k sin(omega_k t + phi_k)``
are computed at the nodes ``t_j = j T0 / M`` (j = 0..M-1, M a power of two at least
``OVERSAMPLE`` N) by one inverse FFT (Shinozuka-Deodatis 1991, Sec. "FFT technique";
values and derivatives as the real and imaginary parts of one transform). Between nodes
the signal is *defined* as the cubic Hermite interpolant of the node values and node
derivatives, and its derivative as the interpolant's exact derivative, so ``dx`` is the
derivative of ``x`` to rounding. The interpolant differs from the cosine sum by at most
``sum a_k (omega_k dt)^4 / 384`` (``dt = T0 / M``; about 6e-5 a_N for the top line at
``OVERSAMPLE = 16``). The signal is a pure function of t: it does not depend on the steps a
host takes, so the same seed gives the same values bit for bit at the same times.
"""
from __future__ import annotations

import cmath
import math
import operator
import random
from array import array

OVERSAMPLE = 16
MAX_LINES = 65536   # spectral lines N; the node table then holds at most 2**20 samples


def kanai_tajimi_shape(omega: float, omega_g: float, zeta_g: float) -> float:
    """Kanai-Tajimi spectral shape, ``S(omega) / S0`` (dimensionless).

    ``(w_g^4 + 4 z_g^2 w_g^2 w^2) / ((w_g^2 - w^2)^2 + 4 z_g^2 w_g^2 w^2)``: white noise
    of intensity S0 filtered by a soil layer of frequency ``omega_g`` (rad/s) and damping
    ratio ``zeta_g`` (K. Kanai, Bull. Earthq. Res. Inst. 35, 309-325, 1957; H. Tajimi,
    Proc. 2nd World Conf. Earthq. Eng., Tokyo, 781-798, 1960).
    """
    wg2 = omega_g * omega_g
    cross = 4.0 * zeta_g * zeta_g * wg2 * omega * omega
    return (wg2 * wg2 + cross) / ((wg2 - omega * omega) ** 2 + cross)


def inverse_fft(x: list) -> list:
    """``X_j = sum_k x_k exp(+2 pi i j k / M)`` for a list of M = 2**p complex numbers.

    Iterative radix-2 (Cooley-Tukey), no 1/M factor; twiddles computed directly, not by
    recurrence. Returns a new list.
    """
    n = len(x)
    if n & (n - 1):
        raise ValueError(f"FFT length {n} is not a power of two")
    order = [0]
    while len(order) < n:                     # bit-reversed index order
        order = [2 * r for r in order] + [2 * r + 1 for r in order]
    data = [x[r] for r in order]
    twiddles = [cmath.rect(1.0, 2.0 * math.pi * k / n) for k in range(n // 2)]
    add, sub, mul = operator.add, operator.sub, operator.mul
    size = 2
    while size <= n:
        half = size // 2
        w = twiddles[:: n // size]
        for start in range(0, n, size):
            mid = start + half
            a = data[start:mid]
            b = list(map(mul, data[mid:start + size], w))
            data[start:mid] = map(add, a, b)
            data[mid:start + size] = map(sub, a, b)
        size *= 2
    return data


class SpectralProcess:
    """Stationary process ``x(t)`` of the module docstring, with its exact rate.

    ``amplitudes`` are a_1..a_N (unit of x), ``period`` is T0 (s), ``seed`` an integer.
    ``value(t)`` returns ``(x, dx)`` (unit of x, unit/s) for any real t.
    """

    def __init__(self, amplitudes, period: float, seed: int):
        self.amplitudes = [float(a) for a in amplitudes]
        self.period = float(period)
        self.seed = int(seed)
        n = len(self.amplitudes)
        rng = random.Random(self.seed)
        self.phases = [2.0 * math.pi * rng.random() for _ in range(n)]
        self.domega = 2.0 * math.pi / self.period
        size = 1
        while size < OVERSAMPLE * max(n, 1):
            size *= 2
        self.nodes = size
        self.dt = self.period / size
        self._per_dt = size / self.period
        self.x, self.dx = self._node_values()

    def direct(self, t: float):
        """``(x, dx)`` at t from the cosine sum itself (slow; for checks)."""
        x = dx = 0.0
        for k, (a, phi) in enumerate(zip(self.amplitudes, self.phases), start=1):
            w = k * self.domega
            x += a * math.cos(w * t + phi)
            dx -= a * w * math.sin(w * t + phi)
        return x, dx

    def _node_values(self):
        """x and dx at the M nodes from one transform of a Hermitian pair of spectra."""
        m, n = self.nodes, len(self.amplitudes)
        scale = n * self.domega or 1.0       # dx is carried as dx / scale: both parts O(x)
        spec = [0j] * m
        for k, (a, phi) in enumerate(zip(self.amplitudes, self.phases), start=1):
            c = cmath.rect(0.5 * a, phi)                     # x part:  c e^{+i w t} + conj
            r = 1j * (k * self.domega / scale) * c           # dx part: i w c e^{+i w t} + conj
            spec[k] += c + 1j * r
            spec[m - k] += c.conjugate() + 1j * r.conjugate()
        z = inverse_fft(spec)
        return array("d", (v.real for v in z)), array("d", (v.imag * scale for v in z))

    def value(self, t: float):
        """Cubic Hermite interpolant of the node values and its exact derivative at t (s)."""
        u = math.fmod(t, self.period) * self._per_dt
        if u < 0.0:
            u += self.nodes
        j = int(u)
        s = u - j
        if j >= self.nodes:                  # u rounded up to M
            j, s = 0, 0.0
        j1 = j + 1 if j + 1 < self.nodes else 0
        dt = self.dt
        y0, y1 = self.x[j], self.x[j1]
        m0, m1 = self.dx[j] * dt, self.dx[j1] * dt
        s2 = s * s
        s3 = s2 * s
        y = (2.0 * s3 - 3.0 * s2 + 1.0) * y0 + (s3 - 2.0 * s2 + s) * m0 \
            + (3.0 * s2 - 2.0 * s3) * y1 + (s3 - s2) * m1
        dy = ((6.0 * s2 - 6.0 * s) * (y0 - y1) + (3.0 * s2 - 4.0 * s + 1.0) * m0 + (3.0 * s2 - 2.0 * s) * m1) / dt
        return y, dy

    def smoothness(self):
        """``(rate rad/s, breaks s)``: the top line's angular frequency, and no break: the
        cubic pieces join with a continuous slope, so x and dx are continuous (dx's own
        slope has a corner at each node, ``T0 / M`` apart, too many to list)."""
        return len(self.amplitudes) * self.domega, []


def line_count(bandwidth: float, period: float) -> int:
    """Number N of lines ``k / T0 <= bandwidth`` (Hz), k >= 1."""
    return int(math.floor(bandwidth * period * (1.0 + 1e-12)))


def white_amplitudes(rms: float, n: int) -> list:
    """Equal amplitudes a_k with ``sum a_k^2 / 2 = rms^2``: flat spectrum up to line n."""
    return [rms * math.sqrt(2.0 / n)] * n


def kanai_tajimi_amplitudes(rms: float, n: int, domega: float, omega_g: float, zeta_g: float):
    """Amplitudes for the Kanai-Tajimi spectrum truncated at ``n domega`` (rad/s).

    Returns ``(amplitudes, s0)``: S0 (unit^2 s/rad, two-sided) is set so that the stationary
    variance ``2 sum S(omega_k) domega`` equals ``rms^2``.
    """
    shape = [kanai_tajimi_shape(k * domega, omega_g, zeta_g) for k in range(1, n + 1)]
    s0 = rms * rms / (2.0 * domega * math.fsum(shape))
    return [2.0 * math.sqrt(s0 * g * domega) for g in shape], s0

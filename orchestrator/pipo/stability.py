"""Stability of the PIPO loop: Routh-Hurwitz of eq. (8)-(9) and the eigenvalues of eq. (23)-(24).

- ``sdof_polynomial``: the closed-loop characteristic polynomial of eq. (8);
- ``routh_array`` / ``routh_hurwitz``: the Routh array and its verdict for any polynomial;
- ``sdof_gain_bounds``: the exact gain interval the Routh array of eq. (8) gives. The paper
  states ``0 < g < 1`` (eq. 9); the array's last test, ``g + 4 (1 - g) zeta zf > 0``,
  allows a slightly negative g as well (the plant's own damping carries it), so eq. (9) is
  sufficient, and exact at zeta = 0;
- ``closed_loop_matrix``: ``Ac`` assembled literally from eq. (16)-(24) (plant state
  z = [x; x'], controller state v = [u_1..u_m; u_1'..u_m']) for any chain and any set of modes;
- ``modal_table``: frequency (Hz) and damping ratio of every mode of a state matrix.

numpy only; every function takes plain numbers (m in kg, k in N/m, c in N s/m, omega in rad/s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def sdof_polynomial(wn: float, zeta: float, zeta_f: float, g: float) -> np.ndarray:
    """Coefficients (highest power first) of eq. (8), for wn (rad/s), zeta, zeta_f and gain g."""
    return np.array([1.0,
                     2.0 * (zeta + zeta_f) * wn,
                     2.0 * (1.0 + 2.0 * (1.0 - g) * zeta * zeta_f) * wn ** 2,
                     2.0 * (1.0 - g) * (zeta + zeta_f) * wn ** 3,
                     (1.0 - g) * wn ** 4])


def routh_array(coeffs) -> np.ndarray:
    """The Routh array of a polynomial (highest power first): one row per power of s.

    A zero in the first column (a marginal case) is replaced by a tiny positive number,
    the textbook epsilon method; the verdict then reads the signs around it.
    """
    a = np.asarray(coeffs, float)
    a = np.trim_zeros(a, "f")
    n = len(a)
    cols = (n + 1) // 2
    table = np.zeros((n, cols))
    table[0, :len(a[0::2])] = a[0::2]
    table[1, :len(a[1::2])] = a[1::2]
    eps = 1e-12 * max(1.0, float(np.max(np.abs(a))))
    for i in range(2, n):
        if table[i - 1, 0] == 0.0:
            table[i - 1, 0] = eps
        for j in range(cols - 1):
            table[i, j] = (table[i - 1, 0] * table[i - 2, j + 1] - table[i - 2, 0] * table[i - 1, j + 1]) / table[i - 1, 0]
    return table


@dataclass
class RouthVerdict:
    stable: bool
    sign_changes: int      # = number of roots in the right half plane
    first_column: list
    on_axis: bool = False  # an entry within rounding of 0: a root on the imaginary axis


def _terms(table, i: int) -> float:
    """The size of the two terms whose difference is the first-column entry of row ``i``
    (``routh_array``): what rounding in that entry is relative to (0 for a coefficient)."""
    if i < 2 or table[i - 1, 0] == 0.0:
        return 0.0
    return max(abs(table[i - 2, 1]), abs(table[i - 2, 0] * table[i - 1, 1] / table[i - 1, 0]))


def routh_hurwitz(coeffs) -> RouthVerdict:
    """Stable iff every coefficient and every first-column entry is positive (same sign); an
    entry within rounding of 0 (``MARGINAL`` of the terms it is the difference of, whatever
    the polynomial's scale) is a root on the axis: not stable, whichever sign it came out."""
    table = routh_array(coeffs)
    col = table[:, 0]
    signs = np.sign(col)
    changes = int(np.sum(signs[1:] != signs[:-1]))
    on_axis = any(abs(col[i]) <= MARGINAL * _terms(table, i) for i in range(len(col)))
    stable = bool(np.all(col > 0) or np.all(col < 0)) and not on_axis
    return RouthVerdict(stable, changes, [float(v) for v in col], on_axis)


def sdof_gain_bounds(zeta: float, zeta_f: float) -> tuple:
    """(g_min, g_max): eq. (8) is Hurwitz iff g_min < g < g_max.

    From the Routh array of eq. (8): the s^0 row needs ``1 - g > 0``; the s^1 row needs
    ``g + 4 (1 - g) zeta zeta_f > 0``, i.e. ``g > -4 zeta zf / (1 - 4 zeta zf)``; the
    s^2 row, ``1 + g + 4 (1 - g) zeta zf > 0``, is then implied. Paper eq. (9): 0 < g < 1.
    """
    p = 4.0 * zeta * zeta_f
    return (-p / (1.0 - p) if p < 1.0 else -math.inf), 1.0


def closed_loop_matrix(m, k, c, omegas, gains, zeta_f) -> np.ndarray:
    """``Ac`` of eq. (24) for a chain (per-floor m, k, c) and PIPO modes (omega_i, g_i).

    Built as the paper writes it: Axx, Axu from eq. (12), Auu, Aux from eq. (16)-(18),
    Em from eq. (21); modes with g_i = 0 are left out.
    """
    from components.plant import chain_matrices
    n = len(m)
    modes = [(float(w), float(g)) for w, g in zip(omegas, gains) if g != 0.0]
    nm = len(modes)
    mass, stiff, damp = (np.array(a, float) for a in chain_matrices(m, k, c))
    minv = np.linalg.inv(mass)
    axx = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ stiff, -minv @ damp]])
    bu = np.zeros((n, 2))
    bu[0] = [k[0], c[0]]                                       # eq. (10): row 1 = [k1, c1]
    axu = np.vstack([np.zeros((n, 2)), minv @ bu])
    if nm == 0:
        return axx
    om = np.diag([w for w, _ in modes])                          # Omega_m, eq. (16)
    lam = np.diag([w * w for w, _ in modes])                     # Lambda_m
    g_omega = np.array([[g * w] for w, g in modes])              # G_omega
    g_lambda = np.array([[g * w * w] for w, g in modes])         # G_lambda
    e1 = np.zeros((1, n))
    e1[0, 0] = 1.0
    auu = np.block([[np.zeros((nm, nm)), np.eye(nm)], [-lam, -2.0 * zeta_f * om]])   # eq. (18)
    aux = np.block([[np.zeros((nm, n)), np.zeros((nm, n))],
                    [g_lambda @ e1, 2.0 * zeta_f * g_omega @ e1]])
    em = np.block([[np.ones((1, nm)), np.zeros((1, nm))], [np.zeros((1, nm)), np.ones((1, nm))]])  # eq. (21)
    return np.block([[axx, axu @ em], [aux, auu]])              # eq. (24)


@dataclass
class Mode:
    eigenvalue: complex        # 1/s
    omega_n: float             # rad/s, |lambda|
    frequency_hz: float        # undamped natural frequency |lambda| / 2 pi (Hz)
    damped_hz: float           # Im(lambda) / 2 pi (Hz); 0 for a real eigenvalue
    damping_ratio: float       # -Re(lambda) / |lambda|
    plant_share: float         # fraction of the eigenvector's norm in the first n_plant states


def modal_table(a, n_plant_states: int | None = None, basis=None) -> list:
    """Modes of the state matrix ``a``: one per complex pair (Im > 0) or real eigenvalue,
    sorted by frequency. ``plant_share`` uses the first ``n_plant_states`` states of the
    eigenvectors, taken in ``basis`` (a matrix T: p_basis = T p) if given."""
    a = np.asarray(a, float)
    vals, vecs = np.linalg.eig(a)
    if basis is not None:
        vecs = np.asarray(basis) @ vecs
    n_plant = a.shape[0] if n_plant_states is None else n_plant_states
    modes = []
    for lam, vec in zip(vals, vecs.T):
        if lam.imag < -1e-12 * max(1.0, abs(lam)):
            continue
        mag = abs(lam)
        share = float(np.linalg.norm(vec[:n_plant]) ** 2 / np.linalg.norm(vec) ** 2)
        zeta = -lam.real / mag if mag > 0 else (1.0 if lam.real < 0 else -1.0)
        modes.append(Mode(complex(lam), mag, mag / (2 * math.pi), max(lam.imag, 0.0) / (2 * math.pi), zeta, share))
    return sorted(modes, key=lambda md: (md.omega_n, -md.damping_ratio))


MARGINAL = 1e-9     # a root this near the stability boundary, relative to the loop's scale, is on it


def decays(real_parts, scale: float) -> bool:
    """Whether every root with these real parts (1/s) lies left of the imaginary axis by more
    than ``MARGINAL`` times ``scale`` (the loop's largest |s|, 1/s): a root on the axis,
    which rounding leaves a little either side (s = 0 at eq. 8's bound g = 1), is marginal,
    not asymptotically stable, whichever side its rounding fell."""
    return bool(np.all(np.asarray(real_parts, float) < -MARGINAL * max(float(scale), 1.0)))


def is_stable(a) -> bool:
    """All eigenvalues in the open left half plane (eq. 23: real parts negative), farther
    than rounding from the axis (``decays``)."""
    eig = np.linalg.eigvals(np.asarray(a, float))
    return decays(eig.real, float(np.max(np.abs(eig))) if eig.size else 0.0)


def _mass_normalised(m, k) -> tuple:
    """(M^-1/2 K M^-1/2, M^-1/2 as a vector) of the chain with the actuator held; a
    ValueError for masses that are not positive or values that are not finite (LAPACK
    may never return on a NaN: none is given to it)."""
    from components.plant import chain_matrices
    mass, stiff, _ = (np.array(a, float) for a in chain_matrices(m, k, [0.0] * len(m)))
    masses = np.diag(mass)
    if not (np.all(np.isfinite(masses)) and np.all(masses > 0.0) and np.all(np.isfinite(stiff))):
        raise ValueError(f"the chain needs finite positive masses (kg) and finite stiffnesses (N/m): m = {list(m)}, "
                         f"k = {list(k)}")
    d = 1.0 / np.sqrt(masses)
    return d[:, None] * stiff * d[None, :], d


def chain_natural_frequencies(m, k) -> np.ndarray:
    """Undamped natural frequencies (rad/s, ascending) of the chain: sqrt of eig(K, M),
    with the actuator held (u = 0)."""
    scaled, _ = _mass_normalised(m, k)
    lam = np.linalg.eigvalsh(scaled)
    return np.sqrt(np.clip(lam, 0.0, None))


def chain_mode_shapes(m, k) -> np.ndarray:
    """Columns: undamped mode shapes of the chain (mass-normalised), in the order of
    ``chain_natural_frequencies``; floor 1's entry of each is made positive."""
    scaled, d = _mass_normalised(m, k)
    _, vecs = np.linalg.eigh(scaled)
    shapes = d[:, None] * vecs
    return shapes * np.sign(shapes[0])[None, :]

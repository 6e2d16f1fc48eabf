"""Shear-chain plant with a series displacement actuator, paper eq. (1)-(3) and (10)-(13).

Standard library only: this module runs inside the plant FMU.

``M x'' + C x' + K x = e1 (k1 w + c1 w') + d``, with ``M = diag(m_i)`` (kg), tridiagonal
``K`` (N/m) and ``C`` (N s/m) of a shear chain whose first spring ``k1`` and damper ``c1``
connect mass 1 to the actuator's moving end. The actuator's base rides on the ground, so
that end is at ``w = xg + u`` (m): ground displacement ``xg`` plus actuator stroke ``u``,
and spring and damper act on ``x1 - (xg + u)`` and ``v1 - (vg + du)``. The displacements
``x_i`` are absolute (inertial frame). For n = 1 and ``xg = 0`` this is eq. (1):
``m x'' + c x' + k x = c u' + k u + d``; for ``u = 0`` it is the classical base-excited
oscillator, whose transmissibility is ``X/Xg = (c s + k) / (m s^2 + c s + k)``.

Input hold over one step of length h, starting at t0 (exact, no internal step):
``u(t) = u(t0) + du(t0) (t - t0)``, ``u'(t) = du(t0)``, the ground the same way
``xg(t) = xg(t0) + vg(t0) (t - t0)``, ``xg'(t) = vg(t0)``, and the forces ``d_i`` held at
``d_i(t0)``. Under that hold the state at t0 + h is computed from the matrix exponential of
the system augmented with the input's value and slope, so the result does not depend on any
internal step and is exact to rounding. Only the sum ``w = xg + u`` (and its slope
``vg + du``) enters; with ``xg = vg = 0`` the sum is not formed at all, so every operation
is the one made without ground motion (results bit for bit unchanged).
"""
from __future__ import annotations

import math
import operator

from . import linalg
from .errors import ParameterError, check


def chain_matrices(m, k, c):
    """Mass, stiffness and damping matrices of the shear chain, eq. (11)-(12).

    ``m``, ``k``, ``c`` are per-floor lists (kg, N/m, N s/m); floor i is joined to floor
    i-1 by ``k_i``, ``c_i`` (floor 0 being the actuator).
    """
    n = len(m)
    mass = linalg.zeros(n, n)
    stiff = linalg.zeros(n, n)
    damp = linalg.zeros(n, n)
    for i in range(n):
        mass[i][i] = float(m[i])
        for mat, vals in ((stiff, k), (damp, c)):
            mat[i][i] = vals[i] + (vals[i + 1] if i + 1 < n else 0.0)
            if i + 1 < n:
                mat[i][i + 1] = mat[i + 1][i] = -vals[i + 1]
    return mass, stiff, damp


def validate_chain(m, k, c, x0, v0) -> None:
    """Raise ParameterError naming every refused parameter (m_i > 0, k_i >= 0, c_i >= 0)."""
    problems: list = []
    n = len(m)
    for name, vals in (("m", m), ("k", k), ("c", c), ("x", x0), ("v", v0)):
        check(problems, len(vals) == n, f"{name}: expected {n} values, got {len(vals)}")
    for i in range(n):
        check(problems, math.isfinite(m[i]) and m[i] > 0.0, f"m{i + 1} = {m[i]!r} kg must be > 0")
        check(problems, math.isfinite(k[i]) and k[i] >= 0.0, f"k{i + 1} = {k[i]!r} N/m must be >= 0")
        check(problems, math.isfinite(c[i]) and c[i] >= 0.0, f"c{i + 1} = {c[i]!r} N s/m must be >= 0")
    for name, unit, vals in (("x", "m", x0), ("v", "m/s", v0)):
        for i, val in enumerate(vals):
            check(problems, math.isfinite(val), f"{name}{i + 1}_start = {val!r} {unit} must be finite")
    if problems:
        raise ParameterError(problems)


class ShearChain:
    """n-DOF shear chain driven by a series displacement actuator (paper eq. 10-13).

    Parameters are per-floor sequences: ``m`` (kg), ``k`` (N/m), ``c`` (N s/m), initial
    displacements ``x0`` (m) and velocities ``v0`` (m/s). ``step(h, u, du, d, xg, vg)``
    advances by ``h`` seconds under the input hold stated in the module docstring.
    """

    def __init__(self, m, k, c, x0=None, v0=None):
        n = len(m)
        self.n = n
        self.m = [float(x) for x in m]
        self.k = [float(x) for x in k]
        self.c = [float(x) for x in c]
        self.x0 = [float(x) for x in (x0 if x0 is not None else [0.0] * n)]
        self.v0 = [float(x) for x in (v0 if v0 is not None else [0.0] * n)]
        validate_chain(self.m, self.k, self.c, self.x0, self.v0)
        self._cache: dict = {}
        self._build_continuous()
        self.reset()

    def reset(self) -> None:
        """Return to the initial conditions (state and outputs at t0, inputs zero)."""
        self.state = self.x0 + self.v0
        self.acc = self.accelerations(0.0, 0.0, [0.0] * self.n)

    def _build_continuous(self) -> None:
        n = self.n
        mass, stiff, damp = chain_matrices(self.m, self.k, self.c)
        minv = [[(1.0 / self.m[i] if i == j else 0.0) for j in range(n)] for i in range(n)]
        self._minv_k = linalg.matmul(minv, stiff)
        self._minv_c = linalg.matmul(minv, damp)
        a_low = [[-x for x in rk] + [-y for y in rc] for rk, rc in zip(self._minv_k, self._minv_c)]
        a_up = [[0.0] * n + [1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
        self.a = a_up + a_low  # state matrix, state = [x; v]
        self.b = [[0.0] * n for _ in range(n)] + minv  # force input matrix (2n x n)
        # accelerations a = -M^-1 K x - M^-1 C v + M^-1 f, as one row per floor
        self._acc_rows = [a_low[i] + minv[i] for i in range(n)]

    def discretisation(self, h: float):
        """Exact discretisation for a step of ``h`` s, computed once per step size.

        Returns one (2n x (3n + 1)) matrix S so that the state after the step is
        ``S @ [z; f0; f1]`` with z the state, ``f0 = e1 (k1 u + c1 du) + d`` (N) the force
        at the start of the step and ``f1 = k1 du`` (N/s) the slope of the force on mass 1.
        """
        cached = self._cache.get(h)
        if cached is not None:
            return cached
        n = self.n
        size = 4 * n
        aug = linalg.zeros(size, size)
        for i in range(2 * n):
            for j in range(2 * n):
                aug[i][j] = self.a[i][j] * h
            for j in range(n):
                aug[i][2 * n + j] = self.b[i][j] * h
        for j in range(n):
            aug[2 * n + j][3 * n + j] = h
        e = linalg.expm(aug)
        s = [row[: 3 * n + 1] for row in e[: 2 * n]]
        self._cache[h] = s
        return s

    def forces(self, u: float, du: float, d, xg: float = 0.0, vg: float = 0.0) -> list:
        """Force on each mass from the actuator, the ground and the disturbances (N).

        ``u`` (m), ``du`` (m/s): actuator stroke and rate; ``xg`` (m), ``vg`` (m/s): ground
        displacement and velocity under the actuator's base; ``d`` (N) per floor.
        """
        if xg or vg:
            u, du = xg + u, vg + du
        f = list(d)
        f[0] += self.k[0] * u + self.c[0] * du
        return f

    def accelerations(self, u: float, du: float, d, xg: float = 0.0, vg: float = 0.0) -> list:
        """Absolute accelerations (m/s^2) of every mass for the current state and inputs."""
        w = self.state + self.forces(u, du, d, xg, vg)
        return [sum(map(operator.mul, row, w)) for row in self._acc_rows]

    def step(self, h: float, u: float, du: float, d, xg: float = 0.0, vg: float = 0.0) -> None:
        """Advance by ``h`` s with u extrapolated at slope du, xg at slope vg, d held (exact).

        The same arithmetic, in the same order, as ``forces`` and ``accelerations`` (the
        results are bit for bit those of the plain version), written out: it runs every step.
        The ground enters only through the base position ``xg + u`` (m) and rate ``vg + du``
        (m/s), both extrapolated linearly; for ``xg = vg = 0`` they are not formed.
        """
        if xg or vg:
            u, du = xg + u, vg + du
        s = self._cache.get(h)
        if s is None:
            s = self.discretisation(h)
        k0, c0 = self.k[0], self.c[0]
        f = list(d)
        d0 = f[0]
        f[0] = d0 + (k0 * u + c0 * du)
        w = self.state + f
        w.append(k0 * du)
        mul = operator.mul
        self.state = state = [sum(map(mul, row, w)) for row in s]
        f[0] = d0 + (k0 * (u + du * h) + c0 * du)
        w = state + f
        self.acc = [sum(map(mul, row, w)) for row in self._acc_rows]

    def compiled_step(self, h: float, attributes: tuple | None = None, bound: tuple | None = None):
        """``step`` for a step of ``h`` s as one function of plain floats, made once per
        step size: ``f(x_1..x_n, v_1..v_n, u, du, d_1..d_n, xg, vg)`` returns the tuple
        ``(x_1..x_n, v_1..v_n, a_1..a_n)`` after the step (m, m/s, m/s^2).

        The numbers are those of ``step`` followed by reading ``state`` and ``acc``, bit for
        bit while the state is finite: the same products and sums in the same order (each
        row ``0.0 + s_0 w_0 + s_1 w_1 + ...``, as ``sum`` forms it), with the
        discretisation's entries written into the function as constants (``repr`` of a
        float reads back exactly), and without the terms that add nothing (a zero entry of
        the acceleration rows; the forces above the first floor when they are zero) and
        without multiplying by an entry of 1.0 (a unit mass's force term). It holds no
        state, allocates nothing but its result, and makes no call; it is what an FMU calls
        on every step (``fmu/wrappers.py``), where ``step`` would build several lists and
        call ``sum`` once per row.

        ``attributes``: (names of the 3n + 4 arguments, names of the 3n results) of an
        object's attributes; the function is then ``f(obj)``, reading its arguments from
        ``obj`` and writing the results to it, one statement each (no call, no tuple).

        ``bound`` (``(obj, other)``, with ``attributes``): the function is ``f(t, dt)`` (s, s)
        on that object, the form of an FMU's doStep: for ``dt == h`` it steps ``obj`` and
        returns True; for another step it returns ``other(t, dt)``, and if the step raises
        (before it writes anything) ``other(t, dt, exception)``."""
        cache = self._cache.setdefault("compiled", {})
        if bound is not None and attributes is None:
            raise ValueError("bound: a step bound to an object needs the attributes it reads and writes")
        key = (h, attributes, None if bound is None else id(bound[0]))     # one ``other`` per object
        fn = cache.get(key)
        if fn is None:
            fn = cache[key] = _compile_step(self.n, self.discretisation(h), self._acc_rows, self.k[0], self.c[0], h,
                                            attributes, bound)
        return fn

    @property
    def x(self) -> list:
        """Absolute displacements (m)."""
        return self.state[: self.n]

    @property
    def v(self) -> list:
        """Velocities (m/s)."""
        return self.state[self.n:]


def _weighted_sum(row, names, zero=()) -> str:
    """``0.0 + c_0 * w_0 + ...`` without the terms whose constant is 0.0 or whose name is
    in ``zero`` (a value known to be +-0.0): each would add +-0.0 to a sum that starts at
    0.0 and so is never -0.0, which leaves it unchanged (for a finite w; an infinite state
    makes the plain sum NaN, this one not). A constant 1.0 is not multiplied by: 1.0 * w is w
    exactly, for every float w."""
    terms = [w if float(c) == 1.0 else f"{float(c)!r} * {w}"
             for c, w in zip(row, names) if float(c) != 0.0 and w not in zero]
    return " + ".join(["0.0"] + terms)


def _compile_step(n: int, s_rows, acc_rows, k0: float, c0: float, h: float, attributes=None, bound=None):
    """The function of ``ShearChain.compiled_step``, written out and compiled."""
    xs = [f"x{i}" for i in range(n)]
    vs = [f"v{i}" for i in range(n)]
    ds = [f"d{i}" for i in range(n)]
    new = [f"y{i}" for i in range(2 * n)]
    acc = [f"a{i}" for i in range(n)]
    params = xs + vs + ["u", "du"] + ds + ["xg", "vg"]
    if attributes is None:
        lines = [f"def plant_step({', '.join(params)}):"]
    else:
        reads, writes = attributes
        if len(reads) != len(params) or len(writes) != len(new + acc):
            raise ValueError(f"attributes: {len(params)} arguments and {len(new + acc)} results expected")
        lines = ["def plant_step(obj):"] + [f"    {p} = obj.{a}" for p, a in zip(params, reads)]
    lines += ["    if xg or vg:",
             "        u, du = xg + u, vg + du",
             f"    f0 = d0 + ({k0!r} * u + {c0!r} * du)",
             f"    f1 = {k0!r} * du"]
    start = xs + vs + ["f0"] + ds[1:] + ["f1"]                 # [z; f0; f1] of ``discretisation``
    end = new + ["f0"] + ds[1:]                                # [x; v; f] after the step
    def body(zero=()):
        return ([f"{y} = {_weighted_sum(row, start, zero)}" for y, row in zip(new, s_rows)]
                + [f"f0 = d0 + ({k0!r} * (u + du * {h!r}) + {c0!r} * du)"]
                + [f"{a} = {_weighted_sum(row, end, zero)}" for a, row in zip(acc, acc_rows)])

    if n > 1:
        # without forces above the first floor (d_2..d_n zero, the usual case) their terms
        # are left out (``_weighted_sum``), bit for bit
        lines.append(f"    if {' or '.join(ds[1:])}:")
        lines += [f"        {line}" for line in body()]
        lines.append("    else:")
        lines += [f"        {line}" for line in body(set(ds[1:]))]
    else:
        lines += [f"    {line}" for line in body()]
    if attributes is None:
        lines.append(f"    return ({', '.join(new + acc)},)")
    else:
        lines += [f"    obj.{a} = {y}" for a, y in zip(attributes[1], new + acc)]
    namespace: dict = {}
    if bound is not None:           # the body one level in, under the step-size check and a try
        lines = (["def plant_step(t, dt):", f"    if dt != {h!r}:", "        return other(t, dt)", "    try:"]
                 + ["    " + line for line in lines[1:]]
                 + ["    except BaseException as exc:", "        return other(t, dt, exc)", "    return True"])
        namespace.update(obj=bound[0], other=bound[1])
    exec(compile("\n".join(lines), f"<plant step, {n} floors, h = {h!r} s>", "exec"), namespace)
    return namespace["plant_step"]

"""Linear model of a scenario's loop: plant, PIPO controller and a linearised actuator.

``LoopModel`` holds the numbers (floors m_i kg, k_i N/m, c_i N s/m; PIPO modes omega_i
rad/s, g_i, zeta_f; the actuator) and gives

- ``state_matrix()``: the closed loop's state matrix. With the ideal actuator it is ``Ac``
  of eq. (23)-(24) (in another state basis: filter states q instead of u_i, u_i'); with the
  servo it adds the servo's linear dynamics (PID in speed mode, first-order speed loop;
  the dead band and the saturations are left out: they are not linear);
- frequency responses at s = j w: the plant ``x1/u`` (eq. 12 with u' = s u), the
  controller (eq. 5 summed over the modes, eq. 19), the actuator ``u/u_cmd``, the loop
  ``L = H A P`` (the loop closes with positive feedback: characteristic equation 1 - L = 0,
  eq. 8 for one floor), the closed loop ``x1/d_j``, and the transmissibility ``x_i/xg``
  from ground motion to every floor (the plant's ``xg`` input), open and closed loop,
  continuous, with a transport delay or sampled;
- the *sampled* controller: the FMU's own discretisation (Tustin pre-warped, or ZOH) at its
  sample period T with its moving average, evaluated at z = e^{j w T}, and the loop delay
  of the schedule as e^{-j w tau}, so the phase that sampling costs at each targeted
  frequency can be read off.
"""
from __future__ import annotations

import cmath
from dataclasses import dataclass, field

import numpy as np

from components.pipo import N_MODES, TUSTIN, discretise, filter_state_space
from components.plant import chain_matrices

from .roles import SERVO, find_roles, own_model, plant_numbers, value as _value

SOLVE_BLOCK_BYTES = 1 << 23     # of matrices per batched solve: a block of frequencies fits in the caches
SERVO_DEFAULTS = None  # filled lazily from components.servo.Servo()


def _servo_defaults() -> dict:
    global SERVO_DEFAULTS
    if SERVO_DEFAULTS is None:
        from components.servo import Servo
        SERVO_DEFAULTS = dict(Servo().params)
    return SERVO_DEFAULTS


@dataclass
class LoopModel:
    m: list                      # kg per floor
    k: list                      # N/m
    c: list                      # N s/m
    omegas: list = field(default_factory=list)   # rad/s, targeted modes
    gains: list = field(default_factory=list)
    zeta_f: float = 0.3
    actuator: dict | None = None  # None = ideal; else servo parameters (kp, ki, kd, kff, tau_v)
    period: float | None = None   # controller sample period (s); None = continuous
    method: int = TUSTIN
    ma_window: int = 1
    loop_delay: float = 0.0       # s, the schedule's loop delay (sampled responses only)

    def __post_init__(self):
        pairs = [(float(w), float(g)) for w, g in zip(self.omegas, self.gains) if g != 0.0]
        self.modes = pairs
        self.n = len(self.m)

    # ------------------------------------------------------------ blocks
    def _once(self, key, build):
        """``build()`` on first use, kept on the instance (``dataclasses.replace`` starts afresh)."""
        if key not in self.__dict__:
            self.__dict__[key] = build()
        return self.__dict__[key]

    def plant(self):
        """(A, B, Bd): z = [x; x'] (m, m/s), inputs [u (m), du (m/s)], forces d (N); built once."""
        return self._once("_plant_blocks", self._build_plant)

    def chain(self):
        """(M, K, C): the chain's mass (kg), stiffness (N/m) and damping (N s/m) matrices,
        eq. (11)-(12); built once."""
        return self._once("_chain", lambda: tuple(np.array(a, float) for a in chain_matrices(self.m, self.k, self.c)))

    def _build_plant(self):
        n = self.n
        mass, stiff, damp = self.chain()
        minv = np.diag(1.0 / np.diag(mass))
        a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ stiff, -minv @ damp]])
        b = np.zeros((2 * n, 2))
        b[n, 0] = self.k[0] / self.m[0]
        b[n, 1] = self.c[0] / self.m[0]
        bd = np.vstack([np.zeros((n, n)), minv])
        return a, b, bd

    def controller(self):
        """(Aq, Bq, Cq, Dq): filter states q, input x1 (m), outputs [u_cmd (m); du_cmd (m/s)]."""
        nq = 2 * len(self.modes)
        aq, bq = np.zeros((nq, nq)), np.zeros((nq, 1))
        cq, dq = np.zeros((2, nq)), np.zeros((2, 1))
        for j, (w, g) in enumerate(self.modes):
            a, b, c, d = (np.array(x, float) for x in filter_state_space(w, g, self.zeta_f))
            s = slice(2 * j, 2 * j + 2)
            aq[s, s], bq[s, 0], cq[:, s] = a, b[:, 0], c
            dq[:, 0] += d
        return aq, bq, cq, dq

    def actuator_blocks(self):
        """(Aa, Ba, Ca, Da), built once; see ``_build_actuator``."""
        return self._once("_actuator_blocks", self._build_actuator)

    def _build_actuator(self):
        """(Aa, Ba, Ca, Da): inputs [u_cmd, du_cmd], outputs [u, du]. Ideal: Da = I.

        Servo (components/servo.py, linear part): states [u, v, integral e dt],
        ``v_cmd = kff du_cmd + kp e + ki int(e) + kd (du_cmd - v)``, ``tau_v v' = v_cmd - v``.
        """
        if self.actuator is None:
            return np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.eye(2)
        p = {**_servo_defaults(), **self.actuator}
        kp, ki, kd, kff, tau = (float(p[x]) for x in ("kp", "ki", "kd", "kff", "tau_v"))
        aa = np.array([[0.0, 1.0, 0.0],
                       [-kp / tau, -(1.0 + kd) / tau, ki / tau],
                       [-1.0, 0.0, 0.0]])
        ba = np.array([[0.0, 0.0], [kp / tau, (kff + kd) / tau], [1.0, 0.0]])
        ca = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        if ki == 0.0:   # the integrator is then neither seen nor felt: leave out its zero eigenvalue
            aa, ba, ca = aa[:2, :2], ba[:2], ca[:, :2]
        return aa, ba, ca, np.zeros((2, 2))

    # ------------------------------------------------------------ closed loop
    def state_matrix(self, controlled: bool = True) -> np.ndarray:
        """Closed-loop state matrix, states [z; q; actuator]; ``controlled=False``: the
        plant alone with the actuator held at u = 0."""
        a, b, _ = self.plant()
        if not controlled:
            return a
        aq, bq, cq, dq = self.controller()
        aa, ba, ca, da = self.actuator_blocks()
        n2, nq, na = a.shape[0], aq.shape[0], aa.shape[0]
        ex = np.zeros((1, n2))
        ex[0, 0] = 1.0
        top = [a + b @ da @ dq @ ex, b @ da @ cq, b @ ca]
        mid = [bq @ ex, aq, np.zeros((nq, na))]
        bot = [ba @ dq @ ex, ba @ cq, aa]
        return np.block([top, mid, bot])

    @property
    def n_plant_states(self) -> int:
        return 2 * self.n

    def physical_basis(self) -> np.ndarray:
        """T with p_phys = T p: each filter's states q_j replaced by its output and rate
        [u_j (m), u_j' (m/s)], the basis of eq. (17), so eigenvector shares compare metres
        with metres."""
        a = self.state_matrix(True)
        t = np.eye(a.shape[0])
        n2 = 2 * self.n
        for j, (w, g) in enumerate(self.modes):
            _, _, c, d = (np.array(x, float) for x in filter_state_space(w, g, self.zeta_f))
            r = n2 + 2 * j
            t[r:r + 2, :] = 0.0
            t[r:r + 2, r:r + 2] = c
            t[r + 1, 0] = d[1]
        return t

    # ------------------------------------------------------------ frequency responses
    def plant_responses(self, w) -> np.ndarray:
        """x_i/u (m/m) of every floor at s = j w (w in rad/s), with u' = s u: shape
        (n floors,) + w's shape. The ground ``xg`` enters the plant exactly as ``u`` does
        (spring k1 and damper c1 act on x1 - (xg + u), ``components/plant.py``), so this is
        also each floor's response to ground motion with the actuator held (u = 0)."""
        return self.plant_at(1j * np.asarray(w, float))

    def plant_at(self, s, block_bytes: int = SOLVE_BLOCK_BYTES) -> np.ndarray:
        """x_i/u (m/m) of every floor at the complex frequencies ``s`` (1/s, any shape), with
        u' = s u: shape (n floors,) + s's shape. From the chain's second-order form (eq.
        11-12), ``(s^2 M + s C + K) x = (k1 + c1 s) u e_1``: a division for one floor, else
        one batched LAPACK solve of the n x n matrices per block of frequencies (at most
        ``block_bytes`` of them), a quarter of the first-order system's 2n x 2n. At a pole
        (a singular matrix) numpy's LinAlgError, for one floor as LAPACK gives it for more."""
        mass, stiff, damp = self.chain()
        s = np.asarray(s, complex)
        flat = s.ravel()
        force = self.k[0] + self.c[0] * flat
        if self.n == 1:
            den = (flat * mass[0, 0] + damp[0, 0]) * flat + stiff[0, 0]
            if np.any(den == 0):
                raise np.linalg.LinAlgError("Singular matrix")
            x = (force / den)[:, None]
        else:
            x = np.empty((len(flat), self.n), complex)
            rows = max(1, block_bytes // (16 * self.n * self.n))
            for i in range(0, len(flat), rows):
                part = flat[i:i + rows, None, None]
                rhs = np.zeros((len(part), self.n, 1), complex)
                rhs[:, 0, 0] = force[i:i + rows]
                x[i:i + rows] = np.linalg.solve((part * mass + damp) * part + stiff, rhs)[..., 0]
        return x.T.reshape((self.n,) + s.shape)

    def plant_first_many(self, s: np.ndarray) -> np.ndarray:
        """x1/u (m/m) at the complex frequencies of the flat array ``s`` (1/s): the chain's
        dynamic stiffness ``s^2 M + s C + K`` is tridiagonal (eq. 11-12, each floor tied to
        the next), so x1 comes from reducing it from the top floor down (a continued
        fraction), a few array operations per floor and no matrix solve (where the reduction
        meets an upper floor's own antiresonance, ``plant_at``'s solve instead); inf or NaN
        at a pole (``delay``'s Newton steps, which call it for every root at once, reject
        those)."""
        mass, stiff, damp = self.chain()
        s = np.asarray(s, complex)
        with np.errstate(all="ignore"):
            z = (s * mass[-1, -1] + damp[-1, -1]) * s + stiff[-1, -1]
            for i in range(self.n - 2, -1, -1):
                tie = damp[i + 1, i] * s + stiff[i + 1, i]
                z = (s * mass[i, i] + damp[i, i]) * s + stiff[i, i] - tie * tie / z
            x1 = (self.k[0] + self.c[0] * s) / z
        if self.n > 1:          # an upper floor at its own antiresonance (z = 0 there): the solve's value
            for i in np.flatnonzero(~np.isfinite(x1)):
                try:
                    x1[i] = self.plant_at(s[i:i + 1])[0, 0]
                except np.linalg.LinAlgError:
                    pass                                   # a pole of x1 itself: stays inf or NaN
        return x1

    def plant_first_at(self, s: complex) -> complex:
        """x1/u (m/m) at one complex frequency ``s`` (1/s): ``plant_at``'s value, for one
        floor in Python's complex arithmetic (``delay``'s Newton steps make a hundred such
        calls a run, each a tenth of the array call's cost), for more by
        ``plant_first_many``."""
        if self.n > 1:
            value = complex(self.plant_first_many(np.array([s]))[0])
            if not cmath.isfinite(value):
                raise np.linalg.LinAlgError("Singular matrix")
            return value
        mass, stiff, damp = self._once("_floor", lambda: tuple(float(a[0, 0]) for a in self.chain()))
        den = (s * mass + damp) * s + stiff
        if den == 0:
            raise np.linalg.LinAlgError("Singular matrix")
        return (float(self.k[0]) + float(self.c[0]) * s) / den

    def plant_response(self, w) -> np.ndarray:
        """x1/u (m/m) at s = j w (w in rad/s), with u' = s u (eq. 1 for one floor, eq. 12):
        ``plant_first_many`` (for one floor the same arithmetic as ``plant_at``'s)."""
        s = 1j * np.asarray(w, float)
        return self.plant_first_many(s.ravel()).reshape(s.shape)

    def controller_response(self, w) -> np.ndarray:
        """u_cmd/x1 of the continuous controller, sum of eq. (5) over the modes."""
        s = 1j * np.asarray(w, float)
        h = np.zeros(s.shape, complex)
        for om, g in self.modes:
            h += g * (2 * self.zeta_f * om * s + om ** 2) / (s ** 2 + 2 * self.zeta_f * om * s + om ** 2)
        return h

    def sampled_controller_response(self, w) -> np.ndarray:
        """u_cmd/x1 of the digital controller at z = e^{j w T}: the FMU's discretisation
        of each filter and its moving average (window N: (1 + z^-1 + ... + z^-(N-1)) / N)."""
        if self.period is None:
            return self.controller_response(w)
        wt = np.asarray(w, float) * self.period
        z = np.exp(1j * wt)
        h = np.zeros(z.shape, complex)
        for om, g in self.modes:
            phi, gamma, cd, dd = discretise(om, g, self.zeta_f, self.period, self.method)
            phi, gamma = np.array(phi), np.array(gamma)
            c0, d0 = np.array(cd[0]), dd[0]
            x = solve_at(z.ravel(), phi, np.broadcast_to(gamma.astype(complex), (z.size, 2)))
            h += (x @ c0 + d0).reshape(z.shape)
        if self.ma_window > 1:
            h *= sum(z ** (-k) for k in range(self.ma_window)) / self.ma_window
        return h

    def actuator_response(self, w) -> np.ndarray:
        """u/u_cmd with du_cmd = s u_cmd (1 for the ideal actuator)."""
        s = 1j * np.asarray(w, float)
        return self.actuator_at(s.ravel()).reshape(s.shape)

    def actuator_at(self, s: np.ndarray) -> np.ndarray:
        """u/u_cmd at the complex frequencies of the flat array ``s`` (1/s), with du_cmd =
        s u_cmd: 1 for the ideal actuator, else the servo's linear part as a ratio of
        polynomials in s (``actuator_polynomials``), evaluated by Horner's rule."""
        s = np.asarray(s, complex)
        if self.actuator is None:
            return np.ones(s.shape, complex)
        num, den = self.actuator_polynomials()
        with np.errstate(all="ignore"):
            return np.polyval(num, s) / np.polyval(den, s)

    def actuator_polynomials(self) -> tuple:
        """(numerator, denominator) coefficients in s, highest power first, of u/u_cmd of the
        servo's linear part (the blocks of ``_build_actuator``), built once: from s u = v,
        ``tau s v = (kff + kd) s u_cmd + kp e + ki e / s - kd v - v`` with e = u_cmd - u,
        ``((kff + kd) s^2 + kp s + ki) / (tau s^3 + (1 + kd) s^2 + kp s + ki)``; without the
        integrator (ki = 0) the common s is left out, as the blocks leave out its state."""
        def build():
            p = {**_servo_defaults(), **self.actuator}
            kp, ki, kd, kff, tau = (float(p[x]) for x in ("kp", "ki", "kd", "kff", "tau_v"))
            if ki == 0.0:
                return np.array([kff + kd, kp]), np.array([tau, 1.0 + kd, kp])
            return np.array([kff + kd, kp, ki]), np.array([tau, 1.0 + kd, kp, ki])
        return self._once("_actuator_polynomials", build)

    def loop_response(self, w, sampled: bool = False, delay: float | None = None) -> np.ndarray:
        """L = H A P (positive feedback: closed loop 1 - L = 0). ``sampled``: the digital
        controller and the loop delay e^{-j w tau}. ``delay`` (s): that transport delay
        instead (on the continuous controller too); None = the loop delay when sampled,
        none when continuous."""
        return self._controller_path(w, sampled, delay) * self.plant_response(w)

    def _controller_path(self, w, sampled: bool, delay: float | None) -> np.ndarray:
        """u/x1 round the controller and the actuator: H A, with the delay of ``loop_response``."""
        w = np.asarray(w, float)
        h = self.sampled_controller_response(w) if sampled else self.controller_response(w)
        tau = (self.loop_delay if sampled else 0.0) if delay is None else float(delay)
        if tau:
            h = h * np.exp(-1j * w * tau)
        return h * self.actuator_response(w)

    def transmissibility(self, w, controlled: bool = True, sampled: bool = False,
                         delay: float | None = None) -> np.ndarray:
        """x_i/xg (m/m) from ground motion to every floor at s = j w: shape (n floors,) + w's.

        With ``xg + u`` at the base of spring k1 (``plant_responses``: P_i = x_i/u) and the
        loop closed through x1, ``u = H A e^{-s tau} x1``, so ``x1 = P_1 (xg + u)`` gives
        ``x_i/xg = P_i / (1 - L)`` with ``L = H A P_1 e^{-s tau}`` (``loop_response``; for one
        floor and the ideal actuator ``x1/xg = G / (1 - G H e^{-s tau})``, G the plant of
        eq. 1 and H the filter of eq. 5). ``controlled=False``: the plant alone, ``P_i``,
        the classical base-excited chain. ``sampled`` and ``delay`` as in ``loop_response``."""
        p = self.plant_responses(w)
        if not controlled or not self.modes:
            return p
        return p / (1.0 - self._controller_path(w, sampled, delay) * p[0])

    def closed_loop_response(self, w, floor: int = 1, controlled: bool = True) -> np.ndarray:
        """x1/d_floor (m/N) of the continuous closed loop (open loop: ``controlled=False``)."""
        acl = self.state_matrix(controlled)
        _, _, bd = self.plant()
        bcol = np.zeros(acl.shape[0])
        bcol[:bd.shape[0]] = bd[:, floor - 1]
        s = 1j * np.asarray(w, float)
        x = solve_at(s.ravel(), acl, np.broadcast_to(bcol.astype(complex), (s.size, len(bcol))))
        return x[:, 0].reshape(s.shape)


def solve_at(s, a, rhs, block_bytes: int = SOLVE_BLOCK_BYTES) -> np.ndarray:
    """x_k with (s_k I - a) x_k = rhs_k for every complex s_k of the flat array ``s``
    (``rhs``: one row per s_k, of n values or of n x k, k right-hand sides): shape
    (len(s), n) or (len(s), n, k). One batched LAPACK solve per block of frequencies (at
    most ``block_bytes`` of matrices), each matrix by the same ``gesv`` as a single
    ``np.linalg.solve``, so the numbers are those of a loop over the frequencies (and, for
    several right-hand sides, those of one solve each: LAPACK's ``getrs`` treats each column
    alone)."""
    a = np.asarray(a)
    n = a.shape[0]
    rhs = np.asarray(rhs)
    columns = rhs.ndim == 3
    out = np.empty((len(s), n) + rhs.shape[2:], complex)
    if n == 0:
        return out
    eye = np.eye(n)
    step = max(1, block_bytes // (16 * n * n))
    for i in range(0, len(s), step):
        si = s[i:i + step]
        part = rhs[i:i + step] if columns else rhs[i:i + step, :, None]
        x = np.linalg.solve(si[:, None, None] * eye - a, part)
        out[i:i + step] = x if columns else x[..., 0]
    return out


def loop_model(scn, loaded, loop_delay: float = 0.0) -> LoopModel | None:
    """The LoopModel of a scenario (None without a Plant{n}DOF and a PIPOController).

    The actuator is the servo's linear part when the instance driving the plant's ``u`` is
    a ServoActuator, else ideal."""
    roles = find_roles(scn, loaded)
    plant, ctrl = roles.plant, roles.controller
    if not roles.loop:
        return None
    m, k, c = plant_numbers(loaded[plant], scn.instances[plant].parameters)
    lc, pc = loaded[ctrl], scn.instances[ctrl].parameters
    omegas = [float(_value(lc, pc, f"omega{i}")) for i in range(1, N_MODES + 1)]
    gains = [float(_value(lc, pc, f"g{i}")) for i in range(1, N_MODES + 1)]
    actuator = None
    driver = roles.actuator
    if driver is not None and own_model(loaded[driver]) == SERVO:
        la, pa = loaded[driver], scn.instances[driver].parameters
        actuator = {p: float(_value(la, pa, p)) for p in ("kp", "ki", "kd", "kff", "tau_v")}
    return LoopModel(m, k, c, omegas, gains, float(_value(lc, pc, "zeta_f")), actuator,
                     float(scn.instances[ctrl].step_size), int(_value(lc, pc, "discretization")),
                     int(_value(lc, pc, "ma_window")), loop_delay)

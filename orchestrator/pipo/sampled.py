"""The sampled loop: the digital controller, the plant as the FMU integrates it, the latency.

The co-simulated loop with an ideal actuator is linear and periodic with the controller's
sample period T. Over one period, from the sample instant t_k:

- the controller takes x1(t_k) (through its moving average), outputs ``y_k = [u_k; du_k]``
  with its own discretisation (Tustin pre-warped or ZOH, ``components.pipo.discretise``)
  and updates its filter states;
- the plant takes its N = T/h steps of h, each with the FMU's own exact hold (u
  extrapolated at slope du, ``components.plant.ShearChain.discretisation``); the command
  it applies at the plant step starting at t is the latest y_m with ``t_m + L <= t``, where
  the arrival latency L (s) is measured on the scenario's own schedule: the master's lag,
  the configured delays and the actuator's step, as whole and fractional samples.

With the latency L = (a N + r) plant steps (0 <= r < N), the plant steps of period k apply
the commands y_{k-a} and, for its first r steps, y_{k-a-1}. Delaying the controller's
input instead of its output (the controller is linear and starts at rest, so the commands
are the same), the state is ``[z (plant); q' (filters, fed by the samples D periods back,
D = a + (r > 0)); the past D + ma_window - 1 samples of x1]``: a scalar delay line, so
every eigenvalue of the map is one of the loop (a line of past commands would add a
nilpotent block whose zero eigenvalues rounding scatters to radius eps^(1/D)). The
one-period map is linear; its matrix ``M`` is built column by column by applying the map
to unit vectors. The loop is stable iff every eigenvalue of M lies in the
unit circle; an eigenvalue z gives the equivalent continuous root s = ln(z)/T (1/s), its
frequency (Hz) and damping ratio.

The same loop as transfer functions in z (``loop_transfer``): the plant from the commands
``y_k = [u_k; du_k]`` to the samples of x1, ``z_{k+1} = Az z_k + sum_b B_b y_{k-b}``
(``command_blocks``: each of the N plant steps applies the command the latency selects),
``P(z) = e1' (z I - Az)^-1 sum_b B_b z^-b``; the controller from x1 to y_k,
``C(z) = sum_i (Cd_i (z I - Phi_i)^-1 Gamma_i + Dd_i) MA(z)``; the loop ``L(z) = P(z) C(z)``
closes with positive feedback, so the eigenvalues of M off the poles of P and C are the
roots of ``1 - L(z) = 0``, and on the unit circle ``L(e^{j w T})`` gives the sampled loop's
exact gain margins (``margins.py``). Left out: the switch-on ramp and saturation (the
controller is fully on), and the servo's dynamics (only the ideal actuator is modelled).
"""
from __future__ import annotations

import copy
import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from components.pipo import discretise
from components.plant import ShearChain

from ..cosim.probes import loop_inputs, memo, run_probe, schedule_key
from .linear import solve_at
from .roles import SERVO, find_roles, own_model


class _ArrivalSlave:
    """Stamp slave: the origin publishes the time of its output (its step's end); the
    others pass on the newest stamp they hold, but for an output ``u`` or ``du`` of an FMU
    with an input ``u_cmd`` (the actuator contract: the ideal actuator's u is its u_cmd, its
    du its du_cmd), which passes on that input's stamp (``du`` the one of ``du_cmd`` where
    the FMU has it, and none, never fed, where that is not connected; of ``u_cmd`` where
    the FMU has no ``du_cmd``): a delay on ``u_cmd`` alone is the plant's u's, not hidden by
    an undelayed ``du_cmd``. ``inputs``: the connected inputs, in the order set;
    ``variables``: every variable name of the FMU. The origin logs when each stamp arrives
    at each of its loop inputs."""

    def __init__(self, n_out, origin, loop_inputs, inputs=(), outputs=(), variables=()):
        self.origin = origin
        self.loop_inputs = loop_inputs
        self.values = []
        self.out = [0.0 if origin else -math.inf] * n_out
        self.arrivals_at = {p: {} for p in loop_inputs}
        # per output: the input whose stamp it passes on (None: the newest; -1: none, never fed)
        self.follows = [None] * n_out
        if "u_cmd" in inputs:
            for j, name in enumerate(outputs[:n_out]):
                own = f"{name}_cmd"
                if name not in ("u", "du"):
                    continue
                self.follows[j] = list(inputs).index(own) if own in inputs and own in variables else \
                    -1 if own in variables else list(inputs).index("u_cmd")

    def set_value(self, name, value):
        pass

    def set_inputs(self, values):
        self.values = values

    def do_step(self, t, h):
        if self.origin:
            for p in self.loop_inputs:
                stamp = self.values[p]
                if stamp > -math.inf:
                    self.arrivals_at[p].setdefault(round(stamp, 12), t)
            self.out = [t + h] * len(self.out)
        else:
            newest = max(self.values) if self.values else -math.inf
            self.out = [newest if k is None or k >= len(self.values) else -math.inf if k < 0 else self.values[k]
                        for k in self.follows]

    def get_outputs(self):
        return self.out


@dataclass(frozen=True)
class Arrivals:
    """How the commands computed from the plant's output instants reach its loop inputs, on
    the schedule, per input (its name): the latency (s) from an output instant to the start
    of the first plant step that applies a command computed from it, and the spacing (s) of
    the instants that arrive (None where either is not constant)."""
    at: dict            # input name -> latency, s
    spacing: dict       # input name -> spacing of the arriving instants, s


def loop_arrivals(system) -> Arrivals | None:
    """``Arrivals`` of the system's analysed instance (None where it has no loop inputs)."""
    origin_name = system.scn.analysis_signal.split(".", 1)[0]
    if origin_name not in system.names:
        return None
    origin = system.names.index(origin_name)
    key = ("loop arrivals",) + schedule_key(system.nodes, system.links, origin, system.stop,
                                              system.tb.ticks_per_second, system.gauss_seidel, system.order) \
        + (tuple(_variables(system, n) for n in system.nodes),)     # which stamp each output passes on
    return memo(key, lambda: _arrivals(system, origin))


def _arrivals(system, origin: int) -> Arrivals | None:
    inputs = loop_inputs(system.links, origin, through_loop=True)
    if not inputs:
        return None
    slaves, steady_from = run_probe(system.nodes, system.links, origin, system.stop, system.tb.ticks_per_second,
                                    system.gauss_seidel, system.order,
                                    lambda i, n, is_origin: _ArrivalSlave(len(n.outputs), is_origin, inputs,
                                                                          n.inputs, n.outputs, _variables(system, n)),
                                    horizon_steps=200)
    steady = steady_from / system.tb.ticks_per_second
    probe = slaves[origin]
    names = system.nodes[origin].inputs
    # an input no stamp ever reaches is not fed by the loop (the ideal actuator's du where its
    # du_cmd is not connected: its start value, 0, throughout): left out, as one not connected
    at = {names[p]: _constant(probe.arrivals_at[p], steady) for p in inputs if probe.arrivals_at[p]}
    return Arrivals({n: v[0] for n, v in at.items()}, {n: v[1] for n, v in at.items()})


def _variables(system, node) -> tuple:
    """Every variable name of the FMU of ``node`` (none where the system has not loaded it);
    for this project's servo, none but ``u_cmd`` of the command inputs: its u and du are both
    its own motion, driven by the position command (``du_cmd`` only feeds forward), so both
    pass on the stamp of ``u_cmd``."""
    loaded = system.loaded.get(node.name)
    if loaded is None:
        return ()
    if own_model(loaded) == SERVO:
        return tuple(v for v in loaded.variables if v != "du_cmd")
    return tuple(loaded.variables)


def _constant(arrivals: dict, steady: float) -> tuple:
    """(latency, spacing) (s) of the stamps {sent: arrived} sent from ``steady`` on, each
    None where it is not the same for all of them."""
    late = sorted((s, t) for s, t in arrivals.items() if s >= steady)
    if not late:
        return None, None
    latencies = Counter(round(t - s, 12) for s, t in late)
    latency, n = latencies.most_common(1)[0]
    gaps = {round(b[0] - a[0], 12) for a, b in zip(late, late[1:])}
    return (latency if n == len(late) else None), (gaps.pop() if len(gaps) == 1 else None)


def period_problem(period: float, plant_step: float) -> str:
    """Why a controller period (s) is no whole number of plant steps (s), or ""."""
    n_steps = period / plant_step
    if abs(n_steps - round(n_steps)) > 1e-9 * n_steps or round(n_steps) < 1:
        return f"controller period {period} s is not a whole number of plant steps {plant_step} s"
    return ""


@dataclass
class SampledLoop:
    """Lifted one-period model (see the module docstring). Times in s."""

    m: list
    k: list
    c: list
    modes: list           # [(omega rad/s, g)]
    zeta_f: float
    period: float         # controller sample period T
    plant_step: float     # h, T / h an integer
    latency: float        # L, from an x1 instant to the first plant step applying its command (u)
    method: int = 1
    ma_window: int = 1
    latency_du: float | None = None     # the same for du where it differs (None: L); math.inf: du never fed

    def __post_init__(self):
        if not (self.ma_window >= 1 and int(self.ma_window) == self.ma_window):
            raise ValueError(f"ma_window = {self.ma_window!r} is not a whole number of samples >= 1 (the controller "
                             "refuses it)")
        problem = period_problem(self.period, self.plant_step)
        if problem:
            raise ValueError(problem)
        self.n_steps = int(round(self.period / self.plant_step))
        self.lag_steps = self._whole_steps(self.latency)
        self.lag_periods, self.lag_rest = divmod(self.lag_steps, self.n_steps)     # a, r (of u)
        self.du_fed = self.latency_du is None or math.isfinite(self.latency_du)
        du_steps = self.lag_steps if self.latency_du is None or not self.du_fed else self._whole_steps(self.latency_du)
        # per command channel (0: u, 1: du): (a, r), its plant steps applying y_{k-a-1} first
        self.channels = [divmod(self.lag_steps, self.n_steps)] + ([divmod(du_steps, self.n_steps)] if self.du_fed else [])
        self.n = len(self.m)
        chain = ShearChain(self.m, self.k, self.c)
        s = np.array(chain.discretisation(self.plant_step))
        n = self.n
        self.sz = s[:, :2 * n]
        f0 = s[:, 2 * n]           # response to the force on mass 1 at the step's start
        f1 = s[:, 3 * n]           # ... and to its slope
        self.gu = f0 * self.k[0]
        self.gdu = f0 * self.c[0] + f1 * self.k[0]
        self.depth = max(a + (1 if r else 0) for a, r in self.channels)              # D
        self.past = self.depth + self.ma_window - 1        # past x1 samples kept
        self._set_controller()

    def latency_entries(self) -> dict:
        """{"latency_s": of u} and, where du's differs, {"latency_du_s": of du, None where the
        loop does not feed it} (s): the report's and the verdict's entries."""
        out = {"latency_s": self.latency}
        if self.latency_du is not None:
            out["latency_du_s"] = self.latency_du if self.du_fed else None
        return out

    def _whole_steps(self, latency: float) -> int:
        lag = latency / self.plant_step
        steps = int(round(lag))
        if abs(lag - steps) > 1e-6 or steps < 0:
            raise ValueError(f"latency {latency} s is not a whole number of plant steps {self.plant_step} s")
        return steps

    def _back(self, channel: int, j: int) -> int:
        """How many samples back the command that plant step j of a period applies on a
        channel (0: u, 1: du) was computed."""
        a, r = self.channels[channel]
        return a + 1 if j < r else a

    def _backs(self) -> list:
        """Every ``_back`` some plant step uses, the deepest first."""
        return sorted({self._back(c, j) for c in range(len(self.channels)) for j in range(self.n_steps)},
                      reverse=True)

    def _set_controller(self) -> None:
        self.filters = [tuple(np.array(a, float) for a in discretise(w, g, self.zeta_f, self.period, self.method))
                        for w, g in self.modes]
        self.size = 2 * self.n + 2 * len(self.modes) + self.past

    def with_controller(self, modes, zeta_f: float) -> "SampledLoop":
        """The same plant, schedule and latency under other PIPO modes [(omega rad/s, g)] and
        zeta_f; the plant's discretisation is kept (``tune`` evaluates many controllers)."""
        new = copy.copy(self)
        new.modes, new.zeta_f = [(float(w), float(g)) for w, g in modes], float(zeta_f)
        new.__dict__.pop("_blocks", None)
        new._set_controller()
        return new

    def with_latency(self, latency: float) -> "SampledLoop":
        """The same loop with another arrival latency (s, whole plant steps); a du arriving
        later or earlier than u keeps its difference."""
        return SampledLoop(self.m, self.k, self.c, self.modes, self.zeta_f, self.period, self.plant_step,
                           latency, self.method, self.ma_window,
                           None if self.latency_du is None else latency + (self.latency_du - self.latency))

    def _split(self, p):
        n2, nq = 2 * self.n, 2 * len(self.modes)
        return p[:n2], p[n2:n2 + nq], p[n2 + nq:]

    def _filtered(self, samples, back: int) -> float:
        """The moving average the controller took ``back`` periods ago (samples[0] = x1_k)."""
        return samples[back:back + self.ma_window].mean()

    def step(self, p):
        """The one-period map: state at sample k -> state at sample k + 1."""
        z, ys, q_new, samples = self._commands(p)
        for j in range(self.n_steps):
            if self.du_fed:
                z = self.sz @ z + self.gu * ys[self._back(0, j)][0] + self.gdu * ys[self._back(1, j)][1]
            else:
                z = self.sz @ z + self.gu * ys[self._back(0, j)][0]
        return np.concatenate([z, q_new, samples[:self.past]])

    def _commands(self, p) -> tuple:
        """(z, {b: y_{k-b}} for every ``_backs``, the filters' next state, the x1 samples)
        at state p: the filters' states D periods back, advanced through the x1 samples
        they took since."""
        z, q, xs = self._split(np.asarray(p, float))
        samples = np.concatenate([[z[0]], xs])     # x1_k, x1_{k-1}, ..., x1_{k-past}
        backs = self._backs()
        ys = {b: np.zeros(2) for b in backs}
        filtered = {b: self._filtered(samples, b) for b in range(backs[-1], self.depth + 1)}
        q_new = np.empty_like(q)
        for j, (phi, gamma, cd, dd) in enumerate(self.filters):
            qb = q[2 * j:2 * j + 2]                 # the filter's state D periods back
            for b in range(self.depth, backs[-1] - 1, -1):
                if b in ys:
                    ys[b] += cd @ qb + dd * filtered[b]
                qb = phi @ qb + gamma * filtered[b]
                if b == self.depth:
                    q_new[2 * j:2 * j + 2] = qb
        return z, ys, q_new, samples

    def peak_command(self, z0, samples: int) -> float:
        """Peak |u_cmd| (m) over ``samples`` periods from plant state z0 (m, m/s), everything
        else at rest: the stroke the linear loop asks of the actuator."""
        m = self.matrix()
        eye = np.eye(self.size)
        row = np.array([self._commands(eye[:, i])[1][self.lag_periods][0] for i in range(self.size)])   # u of y_{k-a}
        p = np.zeros(self.size)
        p[:2 * self.n] = z0
        peak = 0.0
        for _ in range(samples):
            peak = max(peak, abs(float(row @ p)))
            p = m @ p
        return peak

    def command_blocks(self) -> tuple:
        """(Az, [B_0, B_1, ...]): over one period ``z_{k+1} = Az z_k + sum_b B_b y_{k-b}``,
        z the plant state, y_k = [u_k (m); du_k (m/s)] the command computed at sample k."""
        if "_blocks" not in self.__dict__:
            az = np.eye(2 * self.n)
            blocks = [np.zeros((2 * self.n, 2)) for _ in range(self.depth + 1)]
            for j in range(self.n_steps):              # the same selection as ``step``
                blocks = [self.sz @ b for b in blocks]
                blocks[self._back(0, j)][:, 0] += self.gu
                if self.du_fed:
                    blocks[self._back(1, j)][:, 1] += self.gdu
                az = self.sz @ az
            self.__dict__["_blocks"] = (az, blocks)
        return self.__dict__["_blocks"]

    def plant_transfer(self, z) -> np.ndarray:
        """x1 samples per command [u, du] at complex z: shape z.shape + (2,)."""
        z = np.asarray(z, complex)
        az, blocks = self.command_blocks()
        flat = z.reshape(-1)
        stacked = np.array(blocks)                               # (D + 1, 2n, 2)
        out = np.empty((flat.size, 2), complex)
        for lo in range(0, flat.size, 2048):
            part = flat[lo:lo + 2048]
            powers = np.vander(1.0 / part, len(blocks), increasing=True)      # z^-b
            flat_blocks = stacked.reshape(len(blocks), -1)
            rhs = (powers.real @ flat_blocks + 1j * (powers.imag @ flat_blocks)).reshape(part.size, *stacked.shape[1:])
            out[lo:lo + 2048] = solve_at(part, az, rhs)[:, 0, :]          # both commands' columns in one solve
        return out.reshape(z.shape + (2,))

    def controller_transfer(self, z) -> np.ndarray:
        """Commands [u_k, du_k] per x1 sample at complex z (the filters and the moving
        average, as ``step``): shape z.shape + (2,)."""
        z = np.asarray(z, complex)
        flat = z.reshape(-1)
        out = np.zeros((flat.size, 2), complex)
        for phi, gamma, cd, dd in self.filters:
            q = solve_at(flat, phi, np.broadcast_to(gamma.astype(complex), (flat.size, 2)))
            out += q @ cd.T + dd[None, :]
        if self.ma_window > 1:
            out *= (sum(flat ** (-i) for i in range(self.ma_window)) / self.ma_window)[:, None]
        return out.reshape(z.shape + (2,))

    def loop_transfer(self, z) -> np.ndarray:
        """L(z) = P(z) C(z) (positive feedback: the loop's roots solve 1 - L(z) = 0)."""
        return np.sum(self.plant_transfer(z) * self.controller_transfer(z), axis=-1)

    def frequency_response(self, w) -> np.ndarray:
        """L(e^{j w T}) at w (rad/s), meaningful up to the Nyquist frequency pi/T."""
        return self.loop_transfer(np.exp(1j * np.asarray(w, float) * self.period))

    def roots(self) -> np.ndarray:
        """The loop's roots as equivalent continuous roots s = ln(z)/T (1/s), one per complex
        pair (Im s >= 0) and every real one; z < 0 maps to the Nyquist frequency pi/T;
        z = 0 (dead-beat states of the delay line) is left out."""
        zs = np.linalg.eigvals(self.matrix())
        zs = zs[(np.abs(zs) > 1e-12) & (zs.imag >= -1e-12 * np.maximum(1.0, np.abs(zs)))]
        s = np.log(zs.astype(complex)) / self.period
        s = np.where(np.abs(zs.imag) <= 1e-12 * np.maximum(1.0, np.abs(zs)),
                     np.where(zs.real > 0, s.real + 0j, s.real + 1j * math.pi / self.period), s)
        return s

    def matrix(self) -> np.ndarray:
        eye = np.eye(self.size)
        return np.column_stack([self.step(eye[:, i]) for i in range(self.size)])

    def modes_table(self) -> list:
        """[{z, modulus, frequency_hz, damping_ratio}] of the oscillating eigenvalues (Im z > 0),
        sorted by frequency, and {"stable": bool, "spectral_radius": float}."""
        zs = np.linalg.eigvals(self.matrix())
        out = []
        for zi in zs:
            if zi.imag <= 1e-12 or abs(zi) < 1e-12:
                continue
            s = np.log(zi) / self.period
            out.append({"modulus": float(abs(zi)), "frequency_hz": float(abs(s) / (2 * math.pi)),
                        "damping_ratio": float(-s.real / abs(s)), "real": float(s.real)})
        return sorted(out, key=lambda d: d["frequency_hz"])

    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.matrix()))))

    def free_response(self, z0, samples: int) -> np.ndarray:
        """x1 (m) at the sample instants from plant state z0, everything else at rest."""
        p = np.zeros(self.size)
        p[:2 * self.n] = z0
        out = np.empty(samples)
        for i in range(samples):
            out[i] = p[0]
            p = self.step(p)
        return out


def sampled_loop(system) -> SampledLoop | None:
    """The SampledLoop of a system (None when it has no plant and controller, or the
    schedule is not periodic in the controller's period)."""
    return sampled_loop_and_reason(system)[0]


def sampled_loop_and_reason(system) -> tuple:
    """(SampledLoop, "") of a system, or (None, why the exact sampled model does not apply)."""
    from .linear import loop_model
    model = loop_model(system.scn, system.loaded)
    if model is None:
        return None, "no plant and PIPO controller"
    jittered = [node.name for node in system.nodes if node.jitter]
    if jittered:
        return None, f"jitter on {', '.join(jittered)}"
    roles = find_roles(system.scn, system.loaded)
    plant, ctrl = roles.plant, roles.controller
    period, plant_step = float(system.scn.instances[ctrl].step_size), float(system.scn.instances[plant].step_size)
    why = period_problem(period, plant_step)
    if why:
        return None, why
    latencies, why = _command_latencies(loop_arrivals(system), period)
    if latencies is None:
        return None, why
    try:
        sl = SampledLoop(model.m, model.k, model.c, model.modes, model.zeta_f, period, plant_step,
                         *latencies[:1], model.method, model.ma_window, latencies[1])
    except ValueError as exc:
        return None, str(exc)
    if sl.size > MAX_SAMPLED_STATES:
        return None, (f"it would have {sl.size} states, {sl.past} of them the x1 samples the latency of "
                      f"{latency_text(sl.latency_entries())} keeps, above the {MAX_SAMPLED_STATES} whose eigenvalues "
                      "take a fraction of a second")
    return sl, ""


def command_skew(system) -> str:
    """Where the plant's u and du arrive with different latencies on the schedule, what a
    model with one transport delay for both leaves out (words for its verdict); else ""."""
    arrivals = loop_arrivals(system)
    at = arrivals.at if arrivals is not None else {}
    u, du = at.get("u"), at.get("du")
    if u is None or du is None or u == du:
        return ""
    return (f"the plant's u and du arrive {u * 1e3:.4g} ms and {du * 1e3:.4g} ms after their x1 sample, which "
            "one transport delay for both does not model")


def latency_text(entries: dict) -> str:
    """``SampledLoop.latency_entries`` in words: "10 ms", or "0 ms at u, 60 ms at du"."""
    u = f"{entries['latency_s'] * 1e3:.4g} ms"
    if "latency_du_s" not in entries:
        return u
    du = entries["latency_du_s"]
    return f"{u} at u, " + ("du not fed by the loop" if du is None else f"{du * 1e3:.4g} ms at du")


def _command_latencies(arrivals: Arrivals | None, period: float) -> tuple:
    """((latency of u, of du: None where the same, math.inf where the loop does not feed
    it), "") (s), or (None, why the exact sampled model does not apply): the commands must
    reach the plant's u (and du) from every controller sample, each channel with one
    latency."""
    not_same = "the latency from x1 to the plant's input is not the same at every sample"
    if arrivals is None or "u" not in arrivals.at:
        return None, not_same if arrivals is None else "the loop does not feed the plant's u"
    for name in ("u", "du"):
        if name not in arrivals.at:
            continue
        if arrivals.at[name] is None:
            return None, not_same + (f" (at {name})" if name == "du" else "")
        gap = arrivals.spacing[name]
        if gap is None or abs(gap - period) > 1e-9 * period:
            every = "not at a constant spacing" if gap is None else f"every {gap * 1e3:.4g} ms"
            return None, (f"not every controller sample reaches the plant's {name}: its commands arrive {every}, the "
                          f"controller samples every {period * 1e3:.4g} ms (an instance between them holds them)")
    u = arrivals.at["u"]
    du = arrivals.at.get("du", math.inf)
    return (u, None if du == u else du), ""


MAX_SAMPLED_STATES = 400     # 0.4 s of latency at a 1 ms period: analyze 0.7 s; 554 states took 1.5 s, 1004 3.7 s, 5004 320 s

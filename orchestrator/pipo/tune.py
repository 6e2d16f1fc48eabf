"""``pipo-cosim tune``: PIPO gains and zeta_f for the loop as scheduled, under constraints.

The objective is the least damping ratio of the targeted modes (the closed-loop roots that
belong to a chain mode a filter targets, ``verdict.Verdict.least_targeted_damping``) of
the loop **as the scenario schedules it**: the model that gives its verdict (the exact
sampled model, else the continuous loop with the loop delay, else the continuous loop),
re-evaluated for every candidate with the schedule's own period, latency and delay.

Tuned: every active gain ``g_i`` (bounds 0.001 to 0.99 by default, inside eq. 9), ``zeta_f``
(0.05 to 1) and, with ``omega=True``, every active ``omega_i`` (0.7 to 1.3 times its value).
Constraints (``Constraints``), each on the same loop:

- the verdict stable;
- the upper gain margin at least ``min_gain_margin`` and the lower one at most its inverse
  (``margins.py``; 2 is 6 dB either way);
- the delay margin (transport delay that may still be added) at least ``min_delay_margin`` s;
- ``max_stroke`` (m): the peak actuator command of the linear loop from the scenario's
  initial conditions over its stop time (the sampled model's commands, else the continuous
  loop's); other excitations (events, ground motion) are not in it, and the confirming
  co-simulation reports the co-simulated peak.

Search: the bounded box mapped to the unit cube (gains on a logarithmic scale), a penalty of
10 per unit of relative violation, Nelder-Mead (scipy) from the scenario's values and from
the best points of a coarse grid, then restarted from the best with smaller simplexes
(``RESTARTS``) while that gains. The chain modes in the objective are those the scenario's
filters target, for every candidate. ``Tuning`` holds the original and the tuned designs,
and the loop's targeted damping without control (``adds_no_damping``).
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..cosim import interrupts
from .margins import loop_margins
from .verdict import Model, scheduled_verdict, targeted_chain_modes

PENALTY = 10.0


@dataclass
class Constraints:
    min_gain_margin: float = 2.0
    min_delay_margin: float = 0.020      # s
    max_stroke: float | None = None      # m
    bounds: dict = field(default_factory=dict)   # name -> (lo, hi), overriding the defaults
    omega: bool = False


@dataclass
class Design:
    values: dict                 # g1.., zeta_f, omega1..
    stable: bool
    least_targeted: float | None
    least: float | None
    gain_upper: float
    gain_lower: float
    delay_margin: float          # s
    stroke: float | None         # m
    model: str
    violations: list = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return self.stable and not self.violations

    def score(self) -> float:
        """What the search minimises: minus the least targeted damping, plus the penalty."""
        base = -(self.least_targeted if self.least_targeted is not None else -1.0)
        return base + PENALTY * sum(v for _, v in self.violations) + (0.0 if self.stable else PENALTY)


def default_bounds(model, omega: bool) -> dict:
    out = {}
    for i, (w, g) in enumerate(zip(model.omegas, model.gains), start=1):
        if g != 0.0:
            out[f"g{i}"] = (1e-3, 0.99)
            if omega:
                out[f"omega{i}"] = (0.7 * w, 1.3 * w)
    out["zeta_f"] = (0.05, 1.0)
    return out


def _bound_value(text: str, name: str) -> float:
    """A bound as typed: a number, or a quantity in the unit of what it bounds (a gain and
    zeta_f: none, so '5 %' is 0.05; an omega: rad/s); NaN for anything else."""
    from ..cosim.units import in_unit
    value = in_unit(text, "rad/s" if name.startswith("omega") else "-")
    return math.nan if value is None else value


def parse_bounds(items, model=None, omega: bool = False) -> dict:
    """``NAME=LO:HI`` items (``--bound g1=0.01:0.5``) as {name: (lo, hi)}; every problem in one
    InputError, names checked against the tunable ones of ``model`` when given."""
    from ..cosim.errors import COMMAND_LINE, InputError
    from ..cosim.scenario import closest
    out, problems, given = {}, [], {}
    from components.pipo import N_MODES
    # without the loop, any name the controller has (which of them are tuned needs the loop)
    allowed = list(default_bounds(model, omega)) if model is not None else \
        [f"g{i}" for i in range(1, N_MODES + 1)] + ["zeta_f"] + [f"omega{i}" for i in range(1, N_MODES + 1)]
    for item in items or []:
        name, sep, rng = str(item).partition("=")
        lo, colon, hi = rng.partition(":")
        name = name.strip()
        lo, hi = _bound_value(lo, name), _bound_value(hi, name)
        if not sep or not colon or not (lo < hi):
            problems.append(f"--bound {item!r}: expected NAME=LO:HI with numbers LO < HI (a gain or zeta_f also "
                            "as a percentage, '5 %'; an omega in rad/s)")
        elif name not in allowed and model is None:
            problems.append(f"--bound {item!r}: {name!r} is none of the values tune chooses{closest(name, allowed)} "
                            f"(g1 to g{N_MODES}, zeta_f, omega1 to omega{N_MODES})")
        elif name not in allowed:
            problems.append(f"--bound {item!r}: {name!r} is not tuned here{closest(name, allowed)}; tuned: "
                            f"{', '.join(allowed)}" + ("" if omega else " (omega_i with --tune-omega)"))
        elif name.startswith("g") and lo <= 0.0:
            problems.append(f"--bound {item!r}: a gain's lower bound must be > 0 (searched on a log scale)")
        elif name in ("zeta_f",) or name.startswith("omega"):
            if lo <= 0.0:
                problems.append(f"--bound {item!r}: {name}'s lower bound must be > 0 (the controller refuses "
                                f"{name} <= 0)")
        if name in given:
            problems.append(f"--bound {item!r}: {name} is bounded twice (also by {given[name]!r})")
        given.setdefault(name, item)
        if not any(p.startswith(f"--bound {item!r}:") for p in problems):
            out[name] = (lo, hi)
    if problems:
        raise InputError(problems, COMMAND_LINE)
    return out


def current_values(model, names) -> dict:
    out = {}
    for name in names:
        if name == "zeta_f":
            out[name] = float(model.zeta_f)
        else:
            seq = model.gains if name[0] == "g" else model.omegas
            out[name] = float(seq[int(re.sub(r"\D", "", name)) - 1])
    return out


def with_values(model, values: dict):
    """The LoopModel with the values of ``values`` (g_i, omega_i, zeta_f)."""
    gains, omegas = list(model.gains), list(model.omegas)
    for name, v in values.items():
        if name.startswith("omega"):
            omegas[int(name[5:]) - 1] = float(v)
        elif name.startswith("g"):
            gains[int(name[1:]) - 1] = float(v)
    return dataclasses.replace(model, gains=gains, omegas=omegas, zeta_f=float(values.get("zeta_f", model.zeta_f)))


class Evaluator:
    """Designs of the loop as scheduled: ``model`` (LoopModel with the loop delay), ``sl``
    (the SampledLoop, or None), ``z0`` the plant's initial state, ``samples`` periods for the
    stroke, ``why`` the reason the sampled model does not apply."""

    def __init__(self, model, sl, constraints: Constraints, z0=None, stop_time: float = 10.0, why: str = ""):
        self.model, self.sl, self.c, self.why = model, sl, constraints, why
        # the chain modes the scenario's filters target, kept for every candidate: with
        # --tune-omega a candidate's omega_i moved off a mode would otherwise drop that mode
        # from the objective (mode 1 and 3 of a 4-floor chain left out, 0.15 claimed where
        # they sat at 0.09 and 0.07)
        self.targeted = targeted_chain_modes(model)
        self.z0 = np.zeros(2 * model.n) if z0 is None else np.asarray(z0, float)
        self.stop_time = float(stop_time)
        self.evaluations = 0

    def design(self, values: dict) -> Design:
        interrupts.check()          # a stop heard between designs (a search takes seconds)
        self.evaluations += 1
        m = with_values(self.model, values)
        sl = self.sl.with_controller(m.modes, m.zeta_f) if self.sl is not None else None
        with np.errstate(all="ignore"):
            verdict = dataclasses.replace(scheduled_verdict(m, sl, self.why), targeted=self.targeted)
            mg = None
            if verdict.stable:
                if verdict.model is Model.SAMPLED:
                    mg = loop_margins(m, sl, points=4000)
                else:
                    mg = loop_margins(m, delay=verdict.measure.get("transport_delay_s", 0.0), points=4000)
            stroke = self.stroke(m, sl) if self.c.max_stroke is not None and verdict.stable else None
        d = Design(dict(values), verdict.stable, verdict.least_targeted_damping, verdict.least_damping,
                   mg.gain_upper if mg else math.nan, mg.gain_lower if mg else math.nan,
                   mg.delay if mg else math.nan, stroke, verdict.model.value)
        if mg is not None:
            d.violations = self.violations(d)
            if self.c.omega and targeted_chain_modes(m) != self.targeted:
                # an omega_i moved off its mode: the run's own analysis (the confirmation's) would
                # score other modes than the objective, and the filter no longer targets its mode
                d.violations.append(("a filter off the mode it targets", 1.0))
        return d

    def violations(self, d: Design) -> list:
        c, out = self.c, []
        if c.min_gain_margin > 1.0:
            if d.gain_upper < c.min_gain_margin:
                out.append(("gain margin (upper)", math.log(c.min_gain_margin / d.gain_upper) / math.log(c.min_gain_margin)))
            if d.gain_lower > 1.0 / c.min_gain_margin:
                out.append(("gain margin (lower)", min(1.0, (d.gain_lower - 1.0 / c.min_gain_margin)
                                                       / (1.0 - 1.0 / c.min_gain_margin))))
        if c.min_delay_margin > 0 and d.delay_margin < c.min_delay_margin:
            out.append(("delay margin", (c.min_delay_margin - d.delay_margin) / c.min_delay_margin))
        if c.max_stroke is not None and d.stroke is not None and d.stroke > c.max_stroke:
            out.append(("stroke", d.stroke / c.max_stroke - 1.0))
        return out

    def stroke(self, m, sl) -> float:
        """Peak |u_cmd| (m) of the linear loop from z0 over the stop time."""
        if sl is not None:
            return sl.peak_command(self.z0, int(round(self.stop_time / sl.period)))
        from scipy.linalg import expm
        a = m.state_matrix(True)
        aq, bq, cq, dq = m.controller()
        row = np.zeros(a.shape[0])
        row[0] = dq[0, 0]
        row[2 * m.n:2 * m.n + aq.shape[0]] = cq[0]
        h = 1e-3
        step = expm(a * h)
        p = np.zeros(a.shape[0])
        p[:2 * m.n] = self.z0
        peak = 0.0
        for _ in range(int(round(self.stop_time / h))):
            peak = max(peak, abs(float(row @ p)))
            p = step @ p
        return peak


@dataclass
class Tuning:
    """The scenario's design and the best found; ``interrupted``: the search was stopped
    after ``evaluations`` designs, ``tuned`` is the best of those."""
    original: Design
    tuned: Design
    bounds: dict
    evaluations: int
    interrupted: bool = False
    uncontrolled: float | None = None     # the same loop with every g_i = 0: its least targeted damping

    @property
    def adds_no_damping(self) -> bool:
        """The tuned design's targeted damping is within ``NO_GAIN`` of the loop without
        control (a latency that leaves PIPO control no room: every gain at its floor)."""
        t, u = self.tuned.least_targeted, self.uncontrolled
        return t is not None and u is not None and u > 0 and t < NO_GAIN * u


NO_GAIN = 1.1       # a tuned design short of 1.1 times the uncontrolled loop's damping adds next to none


def uncontrolled_damping(evaluator) -> float | None:
    """The least targeted damping of the evaluator's loop with every g_i = 0 (the plant's
    own, as the same model schedules it), None where the model cannot say."""
    m = with_values(evaluator.model, {f"g{i}": 0.0 for i in range(1, len(evaluator.model.gains) + 1)})
    try:
        sl = evaluator.sl.with_controller(m.modes, m.zeta_f) if evaluator.sl is not None else None
        with np.errstate(all="ignore"):
            verdict = dataclasses.replace(scheduled_verdict(m, sl, evaluator.why), targeted=evaluator.targeted)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError):
        return None
    return verdict.least_targeted_damping if verdict.stable else None


def _to_unit(name, v, lo, hi):
    if name.startswith("g"):
        return (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return (v - lo) / (hi - lo)


def _from_unit(name, x, lo, hi):
    x = min(max(float(x), 0.0), 1.0)
    if name.startswith("g"):
        return math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo)))
    return lo + x * (hi - lo)


def tune(evaluator: Evaluator, grid: int = 4, max_evaluations: int = 400) -> Tuning:
    """Search the box (see the module docstring); the best feasible design found (or the
    least infeasible one, whose violations say what could not be met). ``max_evaluations``
    bounds the first two searches; each restart adds at most a quarter of it. A stop (Ctrl-C)
    during the search returns the best of the designs evaluated so far, ``interrupted``
    (one before any design of the search: KeyboardInterrupt)."""
    from scipy.optimize import minimize
    model, c = evaluator.model, evaluator.c
    bounds = {**default_bounds(model, c.omega), **{k: v for k, v in c.bounds.items()}}
    names = list(bounds)
    original = evaluator.design(current_values(model, names))
    cache = {}

    def values_of(x):
        return {n: _from_unit(n, xi, *bounds[n]) for n, xi in zip(names, x)}

    def score(x):
        key = tuple(round(float(xi), 12) for xi in np.clip(x, 0, 1))
        if key not in cache:
            cache[key] = evaluator.design(values_of(key))
        return cache[key].score()

    start = [min(max(_to_unit(n, original.values[n], *bounds[n]), 0.0), 1.0) for n in names]
    levels = [(k + 0.5) / grid for k in range(grid)]
    points = [start] + [list(p) for p in itertools.product(levels, repeat=len(names))][:grid ** 3]
    def search(x0, step, budget):
        minimize(score, x0, method="Nelder-Mead", bounds=[(0.0, 1.0)] * len(names),
                 options={"maxfev": budget, "xatol": 1e-4, "fatol": 1e-6, "initial_simplex": _simplex(x0, step)})

    try:
        ranked = sorted(points, key=score)
        for x0 in ranked[:2]:
            search(x0, 0.15, max(20, max_evaluations - evaluator.evaluations) // 2)
        for step in RESTARTS:       # a simplex that stalled on a constraint's edge, restarted from the best
            best_key = min(cache, key=lambda k: cache[k].score())
            before = cache[best_key].score()
            search(list(best_key), step, max(20, max_evaluations // 4))
            if min(d.score() for d in cache.values()) >= before - 1e-6:
                break               # nothing gained: the best is where the search ends
    except KeyboardInterrupt:       # a stop: the best of the designs evaluated so far is kept
        if not cache:
            raise
        return Tuning(original, min(cache.values(), key=Design.score), bounds, evaluator.evaluations, interrupted=True)
    best = min(cache.values(), key=Design.score)
    return Tuning(original, best, bounds, evaluator.evaluations, uncontrolled=uncontrolled_damping(evaluator))


# steps of the simplexes restarted from the best design: Nelder-Mead on a penalty stalls where
# the best lies along a constraint's edge (a 3-floor chain at g1 + g2 = 0.5, the gain margin's
# x2: 0.134 where 0.152 was inside the box), and a fresh simplex there moves along it
RESTARTS = (0.08, 0.03)


def _simplex(x0, step: float = 0.15) -> np.ndarray:
    """A starting simplex of steps ``step`` inside the unit cube."""
    x0 = np.asarray(x0, float)
    pts = [x0]
    for i in range(len(x0)):
        p = x0.copy()
        p[i] = p[i] + step if p[i] + step <= 1.0 else p[i] - step
        pts.append(p)
    return np.array(pts)

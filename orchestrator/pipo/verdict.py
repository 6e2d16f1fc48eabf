"""One verdict for the loop as the scenario schedules it, and the model that gave it.

Three models of the same loop, the most faithful that applies giving the verdict:

1. ``SAMPLED``, the exact lifted model of ``sampled.py`` (the FMU's discretisation, the
   plant's exact hold, the arrival latency measured on the schedule): stable iff its
   spectral radius is below 1. It applies with the ideal actuator, no jitter, a controller
   period that is a whole number of plant steps and a constant latency.
2. ``DELAYED``, the continuous loop with the schedule's loop delay as a transport delay tau
   (``delay.py``), plus the controller's moving-average group delay (N - 1) T / 2 (its phase
   is exactly linear, its gain near 1 below the notch): stable iff no root of
   ``1 - L(s) e^{-s tau} = 0`` lies in the right half plane, counted exactly from the
   imaginary-axis crossings (``delay.unstable_roots``); the loop's own roots are followed
   from tau = 0 and checked against every root within reach of them (``delay.roots_at``).
   It applies when the sampled model does not (the servo, jitter, an
   irregular schedule) and tau is not zero.
3. ``CONTINUOUS``, the loop without sampling or delay (eq. 23-24): stable iff every
   eigenvalue of the closed-loop matrix has a negative real part. It gives the verdict only
   when neither of the others applies; it is always reported, labelled as the ideal loop.

Every root is listed, real ones too: a real root s has damping ratio ``-sign(s)`` (1 decays,
-1 grows), so an unstable real root makes the least damping -1 and the verdict unstable.
The loop's own roots (one per eigenvalue of the continuous loop, with Im >= 0) keep the
chain mode their continuous eigenvalue belongs to (``assign``); the other roots are listed
apart and count for the verdict: the sampled model's delay line and sampling, the delayed
model's own roots of the delay that came within reach of the loop's (these count for the
least damping too).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from .sampled import latency_text
from .stability import MARGINAL, chain_natural_frequencies, decays, is_stable, modal_table


class Model(str, Enum):
    SAMPLED = "sampled"
    DELAYED = "delayed"
    CONTINUOUS = "continuous"


def assign(closed, chain_hz) -> list:
    """For each closed-loop mode, the index of the chain mode it belongs to, or None: an
    oscillating mode with a plant share of 20 % or more, within a factor 2 in frequency."""
    out = []
    for md in closed:
        if md.plant_share < 0.2 or md.damped_hz <= 0 or not len(chain_hz):
            out.append(None)
            continue
        dist = [abs(math.log(md.frequency_hz / f)) for f in chain_hz]
        j = int(np.argmin(dist))
        out.append(j if dist[j] < math.log(2.0) else None)
    return out


def targeted_chain_modes(model) -> set:
    """Indices of the chain modes a PIPO filter targets: each filter the chain mode nearest
    its omega_i, where omega_i is within 25 % of it (on a dense chain a filter on mode 4,
    6.12 Hz, is within 25 % of mode 5, 7.61 Hz, too: mode 5 is not targeted by it)."""
    chain_w = np.asarray(chain_natural_frequencies(model.m, model.k), float)
    out = set()
    for w, _ in model.modes:
        if not len(chain_w):
            break
        j = int(np.argmin(np.abs(chain_w - w)))
        if abs(w - chain_w[j]) <= 0.25 * chain_w[j]:
            out.add(j)
    return out


def damping_of(s: complex) -> float:
    """-Re s / |s|; a real root: 1 if it decays, -1 if it grows (0 at s = 0)."""
    mag = abs(s)
    return -s.real / mag if mag > 0 else 0.0


def root_entry(s: complex, chain_mode=None) -> dict:
    """A root (1/s) as the report lists it; ``chain_mode`` 1-based or None."""
    s = complex(s)
    return {"frequency_hz": abs(s) / (2 * math.pi), "damped_hz": max(s.imag, 0.0) / (2 * math.pi),
            "damping_ratio": damping_of(s), "real": s.real, "imag": s.imag, "oscillating": bool(s.imag > 0),
            "chain_mode": chain_mode}


def continuous_roots(model) -> list:
    """[(s, chain mode index or None)] of the continuous closed loop, one per eigenvalue with
    Im >= 0, sorted by frequency (``stability.modal_table``)."""
    closed = modal_table(model.state_matrix(True), model.n_plant_states, model.physical_basis())
    owners = assign(closed, chain_natural_frequencies(model.m, model.k) / (2 * math.pi))
    return [(md.eigenvalue, o) for md, o in zip(closed, owners)]


def match(anchors, roots) -> tuple:
    """(matched, rest): for each anchor (1/s) the nearest root not yet taken, closest pairs
    first; ``rest`` the roots left over."""
    roots = list(roots)
    pairs = sorted((abs(a - r), i, j) for i, a in enumerate(anchors) for j, r in enumerate(roots))
    matched, used_a, used_r = [None] * len(anchors), set(), set()
    for _, i, j in pairs:
        if i not in used_a and j not in used_r:
            matched[i] = roots[j]
            used_a.add(i)
            used_r.add(j)
    return matched, [r for j, r in enumerate(roots) if j not in used_r]


@dataclass
class Verdict:
    """The verdict of one model; times in s, roots in 1/s."""

    model: Model
    reason: str
    stable: bool
    roots: list                       # [(s, chain mode index or None)]: the loop's own
    extra_roots: list = field(default_factory=list)   # sampled: delay line and sampling; delayed: the delay's own
    targeted: set = field(default_factory=set)
    measure: dict = field(default_factory=dict)        # spectral_radius or max_real_part, ...

    @property
    def least_damping(self) -> float | None:
        """Least damping over the loop's own roots and any unstable extra root; the delayed
        model's extra roots all count (the delay's own, genuine roots of the loop near its
        own: ``delay.roots_at``), the sampled model's delay line and sampling only unstable."""
        values = [damping_of(s) for s, _ in self.roots]
        values += [damping_of(s) for s in self.extra_roots if s.real >= 0 and self.model is not Model.DELAYED]
        values += [damping_of(s) for s in self._delays_own]
        return min(values, default=None)

    @property
    def _delays_own(self) -> list:
        """The delayed model's extra roots (the delay's own within reach), none for another."""
        return list(self.extra_roots) if self.model is Model.DELAYED else []

    @property
    def least_targeted_damping(self) -> float | None:
        """Least damping of the roots that belong to a targeted chain mode and of those of no
        chain mode (the filters' own, which the plant shows as well: one just under
        ``assign``'s 20 % plant share rings in x1 as the targeted ones do), else of all. Left
        out: the roots of a chain mode no filter targets (mdof-paper's third), which no
        gain of the controller moves much. The delay's own roots of the delayed model are of
        no chain mode: they crowd round the resonances as the delay grows, 2 pi / tau apart."""
        values = [damping_of(s) for s, o in self.roots if o in self.targeted or o is None]
        values += [damping_of(s) for s in self._delays_own]
        if not values or not self.stable:
            return self.least_damping
        return min(values)

    def to_dict(self) -> dict:
        extra = sorted(self.extra_roots, key=damping_of)
        return {"model": self.model.value, "reason": self.reason, "stable": self.stable,
                "least_damping": self.least_damping, "least_targeted_damping": self.least_targeted_damping,
                "modes": [root_entry(s, o + 1 if o is not None else None) for s, o in self.roots],
                "real_roots": [float(s.real) for s, _ in self.roots if s.imag == 0]
                + [float(s.real) for s in self.extra_roots if s.imag == 0],
                "other_roots": len(extra), "least_damped_other": [root_entry(s) for s in extra[:3]],
                **self.measure}


def _upper(s: complex) -> complex:
    """A followed root on the upper half plane; real when its imaginary part is rounding."""
    s = complex(s)
    return complex(s.real, 0.0) if abs(s.imag) <= 1e-9 * max(1.0, abs(s)) else complex(s.real, abs(s.imag))


def continuous_verdict(model, reason: str) -> Verdict:
    roots = continuous_roots(model)
    eig = np.linalg.eigvals(model.state_matrix(True))
    return Verdict(Model.CONTINUOUS, reason, is_stable(model.state_matrix(True)), roots, targeted=targeted_chain_modes(model),
                   measure={"max_real_part": float(np.max(eig.real))})


def delayed_verdict(model, tau: float, reason: str) -> Verdict:
    """The continuous loop with transport delay tau (s): stable or not by the exact count of
    its roots in the right half plane (``delay.unstable_roots``), at any delay; its roots
    followed from tau = 0 and checked against every root within reach, the delay's own
    that came within reach listed apart (``delay.roots_at``), where that is meaningful.
    Where it is not (a delay of more than a hundred times the fastest root's time scale)
    the verdict has no roots and no damping, and ``roots_not_followed`` says why."""
    from .delay import roots_at, unstable_roots
    count = unstable_roots(model, tau)
    measure = {"unstable_roots": count, "transport_delay_s": tau}
    anchors = continuous_roots(model)
    try:
        followed, others, notes = roots_at(model, [s for s, _ in anchors], tau)
    except ValueError as exc:
        roots, others, measure["roots_not_followed"] = [], [], str(exc)
    else:
        roots = [(_upper(s), o) for s, (_, o) in zip(followed, anchors)]
        others = [_upper(s) for s in others]
        every = [s for s, _ in roots] + others
        measure["max_real_part"] = float(max(s.real for s in every)) if every else None
        if notes["refollowed"]:
            measure["refollowed"] = True
        if notes["ambiguous"]:
            measure["branches_ambiguous"] = True
    every = [s for s, _ in roots] + others
    stable = count == 0 and (not every or decays([s.real for s in every], max(abs(s) for s in every)))
    return Verdict(Model.DELAYED, reason, stable, roots, others, targeted_chain_modes(model), measure)


def sampled_verdict(model, sl, reason: str) -> Verdict:
    """The exact lifted model ``sl`` (``sampled.SampledLoop``); its roots matched to the
    continuous loop's followed to the schedule's loop delay (else taken at tau = 0)."""
    anchors = continuous_roots(model)
    starts = [s for s, _ in anchors]
    if model.loop_delay > 0:
        from .delay import follow_roots
        try:
            starts = list(follow_roots(model, starts, model.loop_delay))
        except ValueError:
            pass
    zs = sl.roots()
    matched, rest = match(starts, zs)
    roots = [(s, o) for s, (_, o) in zip(matched, anchors) if s is not None]
    radius = float(np.max(np.abs(np.linalg.eigvals(sl.matrix())))) if sl.size else 0.0
    return Verdict(Model.SAMPLED, reason, radius < 1.0 - MARGINAL, roots, list(rest), targeted_chain_modes(model),
                   {"spectral_radius": radius, "period_s": sl.period, "plant_step_s": sl.plant_step,
                    **sl.latency_entries()})


def delayed_tau(model) -> tuple:
    """(tau s, ma s, words): the loop delay and the moving average's group delay
    ma = (N - 1) T / 2, and tau their sum."""
    ma = (model.ma_window - 1) * model.period / 2 if model.period and model.ma_window > 1 else 0.0
    words = f"the schedule's loop delay {model.loop_delay * 1e3:.4g} ms"
    if ma:
        words += f" and the moving average's group delay {ma * 1e3:.4g} ms ((N - 1) T / 2, N = {model.ma_window})"
    return model.loop_delay + ma, ma, words


def scheduled_verdict(model, sl=None, why_not_sampled: str = "") -> Verdict:
    """The verdict of the most faithful model that applies (see the module docstring);
    ``sl`` the system's SampledLoop or None, with the reason it does not apply."""
    if sl is not None:
        steps = f"{sl.n_steps} plant step{'s' if sl.n_steps != 1 else ''}"
        return sampled_verdict(model, sl, f"the exact sampled model applies (controller period "
                               f"{sl.period * 1e3:.4g} ms, {steps} of {sl.plant_step * 1e3:.4g} ms, "
                               f"arrival latency {latency_text(sl.latency_entries())})")
    tau, ma, words = delayed_tau(model)
    if tau > 0 and model.modes:
        verdict = delayed_verdict(model, tau, f"the sampled model does not apply ({why_not_sampled}): the "
                                  f"continuous loop with {words} as a transport delay")
        if ma:
            verdict.measure["moving_average_delay_s"] = ma
        return verdict
    return continuous_verdict(model, f"neither the sampled model ({why_not_sampled}) nor a loop delay applies: "
                              "the continuous loop")


MARGIN_KEYS = ("gain_margin_upper", "gain_margin_lower", "delay_margin_s", "phase_margins_deg", "crossovers")


def margin_entries(model, sl, verdict: Verdict, continuous_stable: bool) -> dict:
    """The report's margin keys (``margins.py``), each ``{"scheduled": ..., "continuous": ...,
    "model": ...}``: for the loop as scheduled (the verdict's model) and the ideal continuous
    loop; None where that loop is unstable (no margin) or the margin is infinite (see "note")."""
    from .margins import loop_margins
    if not model.modes:
        return {}
    cont = loop_margins(model).to_dict() if continuous_stable else None
    unfollowed = verdict.measure.get("roots_not_followed")
    if not verdict.stable or unfollowed:       # past its roots' reach, a grid's phase would alias
        sched = None
    elif verdict.model is Model.SAMPLED:
        sched = loop_margins(model, sl).to_dict()
    elif verdict.model is Model.DELAYED:
        sched = loop_margins(model, delay=verdict.measure["transport_delay_s"]).to_dict()
    else:
        sched = cont
    out = {key: {"scheduled": sched and sched[key], "continuous": cont and cont[key], "model": verdict.model.value}
           for key in MARGIN_KEYS}
    out["margins_note"] = ("gain margins: the factor on every g_i that puts a root on the stability boundary, upper "
                           "above 1 and lower below 1 (negative: the gains' sign reversed, eq. 8's negative bound); "
                           "delay margin: the transport delay that may still be added (s); null: none (infinite) "
                           "or the loop is unstable" + ("" if verdict.stable else "; the loop as scheduled is unstable"))
    if unfollowed and verdict.stable:
        out["margins_not_computed"] = f"as scheduled: not computed, the delay is past its roots' reach ({unfollowed})"
        out["margins_note"] += "; " + out["margins_not_computed"]
    return out


def _roots_text(modes) -> str:
    return ", ".join(f"{m['damping_ratio']:.4f} at {m['frequency_hz']:.4g} Hz" if m["oscillating"]
                     else f"real {m['real']:+.4g} 1/s ({'grows' if m['real'] > 0 else 'decays'})" for m in modes)


def format_verdict(rep: dict) -> list:
    """The report's lines on the verdict, the ideal continuous loop and the margins."""
    v, cont = rep["verdict"], rep["continuous"]
    measure = (f"spectral radius {radius_text(v['spectral_radius'])}" if "spectral_radius" in v else
               f"{v['unstable_roots']} root(s) in the right half plane" if "unstable_roots" in v else
               f"largest real part {v['max_real_part']:.4g} 1/s")
    taken = f"; actuator: {rep['actuator']}" if "not modelled" in (rep.get("actuator") or "") else ""
    marginal = "" if v["stable"] else _marginal(v)
    lines = [f"verdict: {'STABLE' if v['stable'] else 'UNSTABLE'} for the loop as scheduled ({v['model']} model: "
             f"{v['reason']}{taken}); {measure}{marginal}"]
    if v.get("roots_not_followed"):
        lines.append(f"  its roots not followed, so no damping ({v['roots_not_followed']}); the root count is "
                     "exact at any delay")
    else:
        least = "-" if v["least_damping"] is None else f"{v['least_damping']:.4f}"
        lines.append(f"  least damping {least} (targeted modes {fmt_or_dash(v['least_targeted_damping'])}); "
                     f"loop modes: {_roots_text(v['modes']) or 'none'}")
    if v["other_roots"]:
        whose = ("of the delay's own within reach of the loop's (they count for the least damping)"
                 if v["model"] == Model.DELAYED.value else "of the delay line and the sampling")
        lines.append(f"  and {v['other_roots']} roots {whose}, least damped: "
                     f"{_roots_text(v['least_damped_other'][:1])}")
    if v.get("branches_ambiguous"):
        lines.append("  the continuation from tau = 0 stayed wrong where branches meet: which chain mode a root "
                     "belongs to is not certain, and a branch forced through a step may end off any root (the "
                     "count of unstable roots is exact)")
    lines.append(f"continuous loop (no sampling, no delay; eq. 23-24): {'STABLE' if cont['stable'] else 'UNSTABLE'}, "
                 f"largest real part of the closed-loop eigenvalues {cont['max_real_part']:.4g} 1/s; "
                 f"actuator: {rep['actuator']}")
    if "gain_margin_upper" in rep:
        lines.append(_margins_line(rep))
    return lines


def _marginal(v: dict) -> str:
    """For an unstable verdict whose root is on the boundary to rounding: says so."""
    r, real = v.get("spectral_radius"), v.get("max_real_part")
    listed = v["modes"] + (v.get("least_damped_other") or [])
    scale = max((abs(complex(m["real"], m["imag"])) for m in listed), default=1.0)     # 1/s
    near = (r is not None and abs(r - 1.0) < MARGINAL) or \
        (r is None and real is not None and abs(real) < MARGINAL * max(1.0, scale))
    return " (on the stability boundary: marginal, a root that neither decays nor grows)" if near else ""


def radius_text(r: float) -> str:
    """A sampled loop's spectral radius, to the digits that say which side of 1 it is on:
    six decimals, or nine and its distance from 1 where six would round it to 1."""
    if not math.isfinite(r) or abs(r - 1.0) >= 5e-7:
        return f"{r:.6f}"
    return f"{r:.9f} (1 {'-' if r < 1.0 else '+'} {abs(1.0 - r):.2g})" if r != 1.0 else "1 exactly"


def fmt_or_dash(v, spec=".4f") -> str:
    return "-" if v is None else format(v, spec)


def _margins_line(rep: dict) -> str:
    stable = {"scheduled": rep["verdict"]["stable"], "continuous": rep["continuous"]["stable"]}

    def pair(key, show):        # None: no margin of an unstable loop, or a margin without limit
        entry = rep[key]
        return " | ".join(show(entry[side]) if entry[side] is not None else
                          "n/a" if side == "scheduled" and rep.get("margins_not_computed") else
                          ("unlimited" if stable[side] else "- (unstable)") for side in ("scheduled", "continuous"))
    gain = lambda v: f"x{v:.4g}"                                  # noqa: E731
    delay = lambda v: f"{v * 1e3:.4g} ms"                          # noqa: E731
    lower = [rep["gain_margin_lower"][side] for side in ("scheduled", "continuous")]
    reversed_note = " (below 0: only with the gains' sign reversed)" if any(v is not None and v < 0 for v in lower) else ""
    return (f"margins (as scheduled | continuous): gains up {pair('gain_margin_upper', gain)}, down to "
            f"{pair('gain_margin_lower', gain)}{reversed_note}; delay {pair('delay_margin_s', delay)} more; "
            + _crossovers_text(rep))


def _crossovers_text(rep: dict) -> str:
    """L's phase at each gain crossover of the loop as scheduled, against the critical point
    +1 at 0 deg of this positive-feedback loop, with the lag that would reach it (what a
    delay adds, the delay margin's angle)."""
    crossings = (rep.get("crossovers") or {}).get("scheduled")
    if crossings is None:                    # no margins of an unstable loop
        return "gain crossovers: -"
    if not crossings:
        return "no gain crossover"
    return ("L's phase at the gain crossovers as scheduled (+1 at 0 deg): "
            + ", ".join(f"{c['phase_deg']:+.1f} deg at {c['hz']:.4g} Hz ({c['margin_deg']:.1f} deg of lag reach +1)"
                        for c in crossings))


def theory_lines(rep: dict) -> list:
    """``run``'s theory lines: the loop as scheduled (its model, its modes, real roots with
    their growth or decay), then the continuous loop's modes (no sampling or delay, with
    the actuator's linear model: a servo's is not the reference's ideal actuator)."""
    v = rep.get("verdict")
    if not v:
        return []
    where = v["model"]
    if "transport_delay_s" in v:
        where += f", transport delay {v['transport_delay_s'] * 1e3:.4g} ms"
        ma = v.get("moving_average_delay_s")
        if ma:
            where += (f" (the loop delay {(v['transport_delay_s'] - ma) * 1e3:.4g} ms + the moving average's "
                      f"{ma * 1e3:.4g} ms)")
    if "latency_s" in v:
        where += f", T = {v['period_s'] * 1e3:.4g} ms, latency {latency_text(v)}"
    if "not modelled" in (rep.get("actuator") or ""):        # the verdict too takes it as ideal
        where += f"; actuator: {rep['actuator']}"
    modes = _roots_text(v["modes"]) or ("roots not followed to this delay" if v.get("roots_not_followed") else "no modes")
    lines = [f"theory         {modes}  (loop as scheduled: {where}; "
             f"{'stable' if v['stable'] else 'UNSTABLE'})"]
    cont = [m for m in rep.get("closed_loop_modes", [])]
    if cont:
        actuator = rep.get("actuator") or "ideal"
        lines.append(f"  continuous   {_roots_text(cont)}  (no sampling or delay; actuator: {actuator})")
    return lines

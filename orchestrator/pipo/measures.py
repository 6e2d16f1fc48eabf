"""The PIPO study's measures for expectations, read from its keys of summary.json.

The master (``cosim.measures``, ``cosim.assess``) looks these up by name in ``MEASURES``;
what they mean is said here. Damping ratios are dimensionless; the theory's come from the
closed-loop eigenvalues (eq. 23-24), the co-simulation's from the logarithmic decrement
and the modal fit (``analysis``).
"""
from __future__ import annotations

import math
from types import SimpleNamespace

from ..cosim.assess import evaluate, expectation_check
from ..cosim.measures import GENERAL, OF_ANALYSIS, Arg, Measure, NotComputable, RunView, Value, registry
from .analysis import dominant_damping
from .theory import assign


def _get(table, *path, why: str | None = None):
    """table[path[0]][path[1]]...; NotComputable (``why``, else the missing key) if absent."""
    v = table
    for p in path:
        v = v.get(p) if isinstance(v, dict) else None
        if v is None:
            raise NotComputable(why or f"the summary has no {'.'.join(path)}")
    return v


def _study(view) -> dict:
    """The summary, if the study summarised this run (a PIPO system)."""
    if "damping_ratio" not in view.summary:
        raise NotComputable("not a PIPO system (no Plant{n}DOF or PIPOController): the study adds no summary")
    return view.summary


def _theory(view) -> dict:
    th = _study(view).get("theory")
    if not th:
        raise NotComputable("no linear analysis for this system (it needs a Plant{n}DOF and a PIPOController)")
    if "error" in th:
        raise NotComputable(th["error"])
    return th


def _summary_key(*path, why: str | None = None):
    return lambda view: _get(_study(view), *path, why=why)


def stable(view):
    s = _study(view)
    return _get(s, "stable", why=s.get("stable_not_judged"))


def damping_ratio(view):
    s = _study(view)
    return _get(s, "damping_ratio", why=(s.get("analysis") or {}).get("method") or "no estimate")


def _fitted(view) -> dict:
    """The run's modal fit (summary.json ``modal_fit``); NotComputable where its window is
    too short to resolve the modes (its ``not_judged``)."""
    fit = _study(view).get("modal_fit") or {}
    if fit.get("not_judged"):
        raise NotComputable(f"modal fit not judged: {fit['not_judged']}")
    return fit


def modal_least_damping(view):
    fit = _fitted(view)
    return _get(_study(view), "modal_fit", "dominant_damping", why="the modal fit found no oscillating mode with 5 % "
                f"of the amplitude ({fit.get('method')})")


def _verdict(th: dict, key: str):
    """A key of the theory's verdict for the loop as scheduled (its ``verdict`` table),
    else of the report's top level (the continuous loop: a report written without the
    verdict); None where neither gives it."""
    verdict = th.get("verdict")
    if isinstance(verdict, dict) and verdict.get(key) is not None:
        return verdict[key]
    return th.get(key)


def theory_stable(view):
    stable = _verdict(_theory(view), "stable")
    if stable is None:
        raise NotComputable("the linear analysis gives no verdict")
    return stable


def theory_least_damping(view):
    """The theory's least damping: its verdict's ``least_damping`` where the report gives
    one, else the least damping among its closed-loop modes."""
    th = _theory(view)
    least = _verdict(th, "least_damping")
    if least is not None:
        return least
    not_followed = (th.get("verdict") or {}).get("roots_not_followed")
    if not_followed:             # the delay-free loop's modes are not the loop's as scheduled
        raise NotComputable(f"the loop as scheduled has no damping: its roots were not followed ({not_followed})")
    modes = [m["damping_ratio"] for m in th.get("closed_loop_modes") or [] if m.get("oscillating")]
    if not modes:
        raise NotComputable("the linear analysis gives no least damping")
    return min(modes)


def delay_margin(view):
    """The continuous loop's delay margin (s): the report's ``delay.margin_s``, else the
    continuous value of its ``delay_margin_s``; a report that says there is none (stable
    for any delay) gives infinity; a continuous loop unstable already without delay has none."""
    th = _theory(view)
    continuous = th.get("continuous")
    if isinstance(continuous, dict) and continuous.get("stable") is False:
        raise NotComputable("the continuous loop is unstable without any delay: it has no delay margin")
    if isinstance(th.get("delay"), dict) and "margin_s" in th["delay"]:
        margin = th["delay"]["margin_s"]
    elif "delay_margin_s" in th:
        margin = th["delay_margin_s"]
        margin = margin.get("continuous") if isinstance(margin, dict) else margin
    else:
        raise NotComputable("the linear analysis gives no delay margin (an unstable loop, or no PIPO filter)")
    return math.inf if margin is None else margin


def _chain_modes(view, n: int) -> list:
    modes = _theory(view).get("chain_modes") or []
    if not 1 <= n <= len(modes):
        raise NotComputable(f"the plant has {len(modes)} mode(s), not {n}")
    return modes


def theory_mode_damping(view, n: int):
    return _get(_chain_modes(view, n)[n - 1], "closed_loop_damping",
                why=f"no closed-loop mode belongs to chain mode {n}")


def mode_damping(view, n: int):
    """The modal fit's least damping among the fitted modes that belong to chain mode n
    (nearest natural frequency within a factor 2, as ``theory.assign``), with 5 % of the
    amplitude or more (``analysis.dominant_damping``)."""
    chain_hz = [m["natural_hz"] for m in _chain_modes(view, n)]
    fitted = _fitted(view).get("modes") or []
    probes = [SimpleNamespace(plant_share=1.0, damped_hz=m["frequency_hz"], frequency_hz=m["frequency_hz"])
              for m in fitted]
    mine = [m for m, owner in zip(fitted, assign(probes, chain_hz)) if owner == n - 1]
    zeta = dominant_damping({"modes": mine})
    if zeta is None:
        raise NotComputable(f"the modal fit found no mode of chain mode {n} ({chain_hz[n - 1]:.4g} Hz) "
                            "with 5 % of the amplitude")
    return zeta


def targeted_modes_damping(view):
    """The modal fit's least damping over the chain modes a PIPO filter targets (theory's
    ``chain_modes[].targeted``): ``mode_damping`` of each the fit found with 5 % of the
    amplitude (a targeted mode the response hardly shows is left out; NotComputable when
    the fit found none), the counterpart of the verdict's ``least_targeted_damping``; with
    no mode targeted, the fit's least damping (``modal_least_damping``)."""
    _fitted(view)       # a window too short: said once, not once per mode
    targeted = [cm["mode"] for cm in _theory(view).get("chain_modes") or [] if cm.get("targeted")]
    if not targeted:
        return modal_least_damping(view)
    found, missing = [], []
    for n in targeted:
        try:
            found.append(mode_damping(view, n))
        except NotComputable as exc:
            missing.append(str(exc))
    if not found:
        raise NotComputable("; ".join(missing))
    return min(found)


STUDY = [
    Measure("damping_ratio", "-", "logarithmic decrement of the analysis signal", damping_ratio),
    Measure("modal_least_damping", "-", "the modal fit's least-damped mode with >= 5 % of the amplitude "
            "(modal_fit.dominant_damping)", modal_least_damping),
    Measure("mode_damping", "-", "the modal fit's least damping among the modes of chain mode N", mode_damping,
            (("N", Arg.MODE),)),
    Measure("modal_targeted_damping", "-", "the modal fit's least damping among the modes of the chain modes a "
            "filter targets (what the verdict's least_targeted_damping predicts)", targeted_modes_damping),
    Measure("peak_abs", f"{OF_ANALYSIS} (m for x1)", "largest |analysis signal| after analysis.start",
            _summary_key("peak_abs"), nonnegative=True),
    # judged on any run that recorded enough (a diverged one: false; ``stable`` says why not, else)
    Measure("stable", "-", "the response decays (a forced one stays bounded)", stable, value=Value.BOOLEAN,
            any_run=True),
    Measure("loop_delay_s", "s", "effective delay round the feedback loop on this schedule",
            _summary_key("loop_delay_s", why="no feedback loop through the analysis signal's instance"),
            nonnegative=True, any_run=True),
    Measure("reference_damping_ratio", "-", "logarithmic decrement of the continuous reference (eq. 23-24)",
            _summary_key("reference", "damping_ratio")),
    Measure("reference_max_abs_error", OF_ANALYSIS, "largest |analysis signal - reference|",
            _summary_key("reference", "max_abs_error"), nonnegative=True),
    # the theory's: of the scenario, whatever the run did
    Measure("theory_stable", "-", "the linear analysis's verdict for the loop as scheduled", theory_stable,
            value=Value.BOOLEAN, any_run=True),
    Measure("theory_least_damping", "-", "the linear analysis's least damping", theory_least_damping, any_run=True),
    Measure("theory_mode_damping", "-", "the linear analysis's closed-loop damping of chain mode N (eq. 23-24)",
            theory_mode_damping, (("N", Arg.MODE),), any_run=True),
    Measure("delay_margin_s", "s", "smallest loop delay at which the continuous loop loses stability", delay_margin,
            nonnegative=True, any_run=True),
]

MEASURES = registry(GENERAL, STUDY)
_names_checked = expectation_check(MEASURES)


def check_expectations(scn, loaded: dict) -> list:
    """Every problem of the scenario's expectations before the run: the names, arguments
    and signals (``assess.check_expectations``), and a chain mode N beyond the plant's
    floors (a chain of n floors has n modes), which the run could only report not
    computable."""
    from .roles import find_roles, plant_dofs
    problems = _names_checked(scn, loaded)
    plant = find_roles(scn, loaded).plant
    floors = plant_dofs(loaded[plant]) if plant is not None else None
    for e in scn.expectations if floors is not None else ():
        for key, call in e.calls():
            m = MEASURES.get(call.name)
            for value, (_, kind) in zip(call.args, m.params if m is not None else ()):
                if kind is Arg.MODE and isinstance(value, (int, float)) and value == int(value) and value > floors:
                    problems.append(f"{e.where}.{key}: {call}: chain mode {int(value)} of a plant of {floors} "
                                    f"floor(s) ({loaded[plant].md.modelName}: modes 1 to {floors})")
    return problems


def assess_run(scn, time, signals, summary, reference, fmu_paths) -> list:
    """The outcomes of the scenario's expectations on a run (``cosim.assess.evaluate``)."""
    return evaluate(scn.expectations, MEASURES, RunView(time, signals, summary, reference, scn, fmu_paths))

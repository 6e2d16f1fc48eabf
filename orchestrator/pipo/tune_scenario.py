"""``pipo-cosim tune`` on a scenario: the search of ``tune.py``, the tuned scenario written
out in full, and the co-simulation that confirms it.

- ``tune_system``: the loop as the system schedules it (``theory.loop_parts``), the plant's
  initial state (m, m/s) and the stop time (s) for the stroke, then ``tune.tune``;
- ``tuned_document``: the scenario (``cosim.scenario.scenario_document``) with the tuned
  controller values and **every** parameter of every instance written out (the scenario's
  value, else the FMU's start value), FMU files by absolute path; expectations
  (``[[expect]]``) are left out, since they describe the untuned loop;
- ``confirm``: co-simulate a scenario file and compare the modal fit's least damping of the
  targeted modes with the theory's; agreement is within ``AGREEMENT`` (relative).
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from ..cosim.errors import InputError
from ..cosim.fmu_access import parameter_value
from ..cosim.measures import NotComputable, RunView
from ..cosim.results import atomic_text
from ..cosim.scenario import scenario_document, to_toml
from .builtin import is_fmu_path
from .measures import targeted_modes_damping
from .roles import find_roles, plant_dofs, unmodelled_actuator
from .theory import loop_parts
from .tune import Evaluator, parse_bounds, tune
from .verdict import scheduled_verdict

AGREEMENT = 0.03        # the modal fit against the theory: what 1 ms sampling moves it by (sdof-paper)


def tune_system(system, constraints, max_evaluations: int = 400, bound_items=()):
    """(Tuning, LoopModel) of a system with a PIPO loop; ``bound_items``: ``NAME=LO:HI``."""
    model, sl, why = loop_parts(system)
    if model is None or not model.modes:
        return None, model
    if sl is None:              # a damping to tune for: the delayed verdict gives none past its roots' reach
        unfollowed = scheduled_verdict(model, None, why).measure.get("roots_not_followed")
        if unfollowed:
            raise InputError(f"tune: the loop as scheduled has no damping to tune for: its roots cannot be "
                             f"followed to its delay ({unfollowed})", system.scn.name)
    constraints.bounds.update(parse_bounds(bound_items, model, constraints.omega))
    plant = find_roles(system.scn, system.loaded).plant
    lf, params = system.loaded[plant], system.scn.instances[plant].parameters
    n = plant_dofs(lf)
    z0 = [float(parameter_value(lf, params, f"x{i}_start") or 0.0) for i in range(1, n + 1)] + \
         [float(parameter_value(lf, params, f"v{i}_start") or 0.0) for i in range(1, n + 1)]
    evaluator = Evaluator(model, sl, constraints, z0, float(system.scn.stop_time), why)
    return tune(evaluator, max_evaluations=max_evaluations), model


def tuned_document(system, tuning, note: str = "") -> dict:
    """The complete tuned scenario as a document for ``to_toml`` (see the module docstring)."""
    scn = system.scn
    doc = scenario_document(scn)
    ctrl = find_roles(scn, system.loaded).controller
    for name, table in doc["instances"].items():
        lf, params = system.loaded[name], scn.instances[name].parameters
        full = {v.name: parameter_value(lf, params, v.name) for v in lf.md.modelVariables
                if v.causality == "parameter" and parameter_value(lf, params, v.name) is not None}
        if name == ctrl:
            full.update({k: float(v) for k, v in tuning.tuned.values.items()})
        table["parameters"] = full
        if is_fmu_path(scn.instances[name].fmu):
            table["fmu"] = str(Path(system.paths[name]).resolve())
    changes = ", ".join(f"{k} {tuning.original.values[k]:.6g} -> {v:.6g}" for k, v in tuning.tuned.values.items())
    stopped = (f" The search was stopped after {tuning.evaluations} designs: this is the best of those."
               if tuning.interrupted else "")
    if not tuning.tuned.feasible:
        stopped += f" Its constraints are NOT met: {', '.join(n for n, _ in tuning.tuned.violations) or 'unstable'}."
    if tuning.adds_no_damping:
        stopped += f" It adds next to no damping: {_num(tuning.uncontrolled)} without control."
    stopped += f" {note}" if note else ""
    doc["description"] = (f"{scn.description or scn.name}\n\nTuned by `pipo-cosim tune` for the loop as scheduled "
                          f"({tuning.tuned.model} model): {changes}; least damping of the targeted modes "
                          f"{_num(tuning.original.least_targeted)} -> {_num(tuning.tuned.least_targeted)}.{stopped} "
                          f"The scenario's expectations, written for the untuned loop, are left out.")
    return doc


def write_tuned(path: Path, system, tuning, note: str = "") -> Path:
    """The tuned scenario written to ``path``; its description says what ``tune`` found of
    it (constraints not met, next to no damping added, ``note``: the confirming run's)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_text(path, to_toml(tuned_document(system, tuning, note)))
    return path


def confirm(path: Path, expected: float | None, simulate=None) -> dict:
    """Co-simulate the scenario file ``path``; {"modal": the modal fit's least damping of
    the targeted modes (``measures.targeted_modes_damping``: a mode no filter targets is
    not what ``tune`` chose, nor what ``expected`` is), "theory": the run's own theory
    (targeted modes), "expected", "agrees", "status", "peak_u"}."""
    from .study import load_scenario, simulate as study_simulate
    result = (simulate or study_simulate)(load_scenario(str(path)), reference=False)
    s = result.summary
    if s["status"] == "interrupted":       # stopped: not a disagreement (the file written stays)
        raise KeyboardInterrupt
    try:
        modal, why = targeted_modes_damping(RunView(result.time, result.signals, s)), None
    except NotComputable as exc:
        modal, why = None, str(exc)
    theory = ((s.get("theory") or {}).get("verdict") or {}).get("least_targeted_damping")
    u = next((np.asarray(v) for k, v in result.signals.items() if k.endswith(".u_cmd")), None)
    agrees = modal is not None and expected is not None and abs(modal - expected) <= AGREEMENT * abs(expected)
    return {"modal": modal, "theory": theory, "expected": expected, "agrees": bool(agrees), "status": s["status"],
            "peak_u": float(np.max(np.abs(u))) if u is not None and len(u) else None, "no_fit": why}


def _gain(v) -> str:
    """A gain margin as analyze says it: x2, unlimited (no gain that far reaches +1), - (none)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return "unlimited" if math.isinf(v) else "x" + _num(v, ".3g")


def _num(v, spec=".4f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _ms(v) -> str:
    """A delay margin: "unlimited" where every delay is tolerated, "-" where there is none."""
    if v is None or math.isnan(v):
        return "-"
    return "unlimited" if math.isinf(v) else f"{v * 1e3:.4g} ms"


def report_lines(tuning, constraints, confirmation=None) -> list:
    """The table ``tune`` prints: the scenario's design beside the tuned one."""
    names = list(tuning.bounds)
    at_bound = {n for n in names if min(abs(tuning.tuned.values[n] - b) for b in tuning.bounds[n])
                <= 1e-6 * max(1.0, abs(tuning.tuned.values[n]))}
    head = f"{'':<10}" + "".join(f"{n:>10}" for n in names) + f"{'damping':>10}{'gain up':>10}{'gain down':>11}" \
        f"{'delay':>11}{'stroke':>11}"
    lines = [f"tuned for the loop as scheduled ({tuning.tuned.model} model); damping: least of the targeted modes",
             head]
    for label, d in (("scenario", tuning.original), ("tuned", tuning.tuned)):
        cells = "".join(f"{_num(d.values[n], '.4g') + ('*' if label == 'tuned' and n in at_bound else ''):>10}"
                        for n in names)
        lines.append(f"{label:<10}{cells}{_num(d.least_targeted):>10}{_gain(d.gain_upper):>10}"
                     f"{_gain(d.gain_lower):>11}{_ms(d.delay_margin):>11}"
                     f"{(_num(d.stroke * 1e3, '.3g') + ' mm') if d.stroke is not None else '-':>11}")
    if at_bound:
        lines.append("* at its bound (--bound NAME=LO:HI widens it)")
    lines.append(f"constraints: gain margin >= {constraints.min_gain_margin:g} up and <= 1/{constraints.min_gain_margin:g} "
                 f"down, delay margin >= {_ms(constraints.min_delay_margin)}"
                 + (f", stroke <= {constraints.max_stroke * 1e3:g} mm (linear loop, initial conditions)"
                    if constraints.max_stroke is not None else "")
                 + f"; {'met' if tuning.tuned.feasible else 'NOT met: ' + ', '.join(n for n, _ in tuning.tuned.violations)}"
                 + f" ({tuning.evaluations} designs evaluated)")
    if tuning.adds_no_damping:
        lines.append(f"NOT met: the tuned design adds next to no damping to the targeted modes ({_num(tuning.tuned.least_targeted)} "
                     f"against {_num(tuning.uncontrolled)} without control, every g_i = 0): under these constraints "
                     "and this schedule PIPO control has no room")
    if confirmation:
        c = confirmation
        verdict = "confirmed" if c["agrees"] else \
            f"NOT confirmed: the co-simulation has no modal fit to compare ({c['no_fit']})" if c.get("no_fit") else \
            f"NOT confirmed (more than {AGREEMENT:.0%} apart)"
        diff = f" ({abs(c['modal'] - c['expected']) / abs(c['expected']):.1%} apart)" if c["modal"] is not None \
            and c["expected"] else ""
        lines.append(f"co-simulation of the tuned scenario ({c['status']}): modal fit {_num(c['modal'])} (targeted modes) against the "
                     f"theory's {_num(c['expected'])}{diff}: {verdict}"
                     + (f"; peak |u_cmd| {c['peak_u'] * 1e3:.3g} mm" if c.get("peak_u") is not None else ""))
        if constraints.max_stroke is not None and (c.get("peak_u") or 0.0) > constraints.max_stroke:
            lines.append(f"note: the co-simulated peak |u_cmd| is above --max-stroke {constraints.max_stroke * 1e3:g} mm "
                         f"(the constraint used the linear loop from the initial conditions only)")
    return lines


def tune_command(system, constraints, write: Path | None = None, co_simulate: bool = True, bound_items=()) -> tuple:
    """(lines to print, path written or None, outcome): the search, the file, the
    confirmation. ``outcome``: "met" (the constraints met and, where it ran,
    the co-simulation agreeing), "not met" (either not), "stopped" (a stop during the search,
    whose best design so far is printed and written, or during the confirming run)."""
    tuning, _ = tune_system(system, constraints, bound_items=bound_items)
    if tuning is None:
        return None, None, None
    confirmation, stopped = None, tuning.interrupted
    path = write_tuned(Path(write), system, tuning) if write else None
    if co_simulate and not stopped:
        try:
            if path is not None:
                confirmation = confirm(path, tuning.tuned.least_targeted)
            else:       # the tuned file only for the confirming run: removed after it
                with tempfile.TemporaryDirectory(prefix="pipo-tune-") as tmp:
                    confirmation = confirm(write_tuned(Path(tmp) / f"{system.scn.name}-tuned.toml", system, tuning),
                                           tuning.tuned.least_targeted)
        except KeyboardInterrupt:
            stopped = True
    lines = report_lines(tuning, constraints, confirmation)
    if stopped:
        lines.append(f"stopped after {tuning.evaluations} designs evaluated: the tuned row is the best of those"
                     if tuning.interrupted else "stopped during the co-simulation of the tuned scenario")
        lines.append("not confirmed by co-simulation")
    foreign = unmodelled_actuator(system.scn, system.loaded)
    if confirmation and not confirmation["agrees"] and foreign:
        lines.append(f"  the theory the design rests on takes {foreign} as an ideal actuator (it has no model of it); "
                     "the co-simulation runs its dynamics: the likely cause of the difference")
    if path is not None and confirmation is not None and not confirmation["agrees"]:    # said in the file too
        c = confirmation
        write_tuned(path, system, tuning, "The co-simulation did NOT confirm it: " + (
            f"it has no modal fit to compare ({c['no_fit']})." if c.get("no_fit") else
            f"modal fit {_num(c['modal'])} against the theory's {_num(c['expected'])}."))
    met = tuning.tuned.feasible and not tuning.adds_no_damping and (confirmation is None or confirmation["agrees"])
    return lines, path, "stopped" if stopped else "met" if met else "not met"

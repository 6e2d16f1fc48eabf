"""Checks of the PIPO study: found before anything runs.

``check_model_parameters``: a parameter value one of this project's FMUs would refuse at
its initialisation, by the FMU's own model code (``components``), every one at once and
named by its key (``instances.NAME.parameters.PARAM``), so an override is named as typed.

``check_sample_periods``: the controller FMU's Tustin discretisation (pre-warped at each
omega_i, ``components.pipo.discretise``) needs ``omega_i T < pi`` for every filter with a
non-zero gain, T its sample period, which is the instance's communication step (with
jitter, the longest interval it is given: T + 2 jitter). The FMU itself can only refuse
at its first step, when it learns T; here the scenario is refused with the others.
"""
from __future__ import annotations

import math
import re
import types
from fractions import Fraction
from pathlib import Path

from components.errors import ParameterError
from components.pipo import N_MODES, TUSTIN

from ..cosim.fmu_access import parameter_value
from ..cosim.system import type_ok

from .roles import CONTROLLER, own_model, value


def _number(v) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def check_sample_periods(scn, loaded: dict) -> list:
    """Problems: a PIPOController whose step is too long for its Tustin filters."""
    problems = []
    for name, inst in scn.instances.items():
        lf = loaded.get(name)
        if lf is None or own_model(lf) != CONTROLLER or inst.step_size is None:
            continue
        params = inst.parameters
        if _number(value(lf, params, "discretization")) != TUSTIN:
            continue
        longest = float(inst.step_size + 2 * inst.jitter)
        for i in range(1, N_MODES + 1):
            w, g = _number(value(lf, params, f"omega{i}")), _number(value(lf, params, f"g{i}"))
            if w is None or g is None or g == 0.0 or not w > 0.0 or w * longest < math.pi:
                continue
            interval = f"T = {longest:g} s" + (" (step + 2 jitter)" if inst.jitter else "")
            problems.append(
                f"instances.{name}.step_size: {interval} is too long for the controller's Tustin discretisation: "
                f"omega{i} = {w:.6g} rad/s needs omega{i} T < pi, so T < {math.pi / w:.6g} s "
                f"(or discretization = 2, exact with a held input)")
    return problems



def check_model_parameters(scn, loaded: dict) -> list:
    """Problems: parameter values (the scenario's, else the FMU's start values) that the
    model of one of this project's FMUs refuses (module docstring)."""
    problems = []
    for name, inst in scn.instances.items():
        lf = loaded.get(name)
        if lf is None or own_model(lf) is None:
            continue
        step = float(inst.step_size) if isinstance(inst.step_size, (int, float, Fraction)) else None   # None: refused
        for refusal in _refusals(lf, inst.parameters, step):
            word = re.match(r"(\w+)", refusal)
            key = f"instances.{name}.parameters"
            if word and word.group(1) in lf.variables:
                key += f".{word.group(1)}"
            problems.append(f"{key}: {refusal}")
    return problems


def _refusals(lf, params: dict, step: float | None = None) -> list:
    """The model's refusals of an FMU's parameters: its spec's ``create`` on their values
    (and, for a model stepped by a plan per step size, the plan for the instance's ``step``,
    s: the servo's sub-steps), an Excitation by ``excitation.validated`` (its file read, its
    signal not made)."""
    from components.fmu.wrappers import spec_for
    try:
        spec = spec_for(lf.md.modelName)
    except (KeyError, ValueError):
        return []
    values = {v.name: parameter_value(lf, params, v.name) for v in spec.variables if v.name in lf.variables}
    values = {k: v for k, v in values.items() if v is not None}        # the outputs have no start value
    # a value of the wrong type: the system's own check names it; the others are checked with
    # the FMU's own in its place, and a refusal that names it is not said (its value was not given)
    stand_ins = [name for name, value in values.items() if not type_ok(lf.variables[name].type, value)]
    values.update({name: parameter_value(lf, {}, name) for name in stand_ins})
    if not all(type_ok(lf.variables[name].type, value) for name, value in values.items()):
        return []
    return [r for r in _model_refusals(lf, spec, values, step)
            if not any(re.search(rf"(?<!\w){re.escape(name)}(?!\w)", r) for name in stand_ins)]


def _model_refusals(lf, spec, values: dict, step: float | None = None) -> list:
    """The model's refusals of a complete set of ``values`` of the right types."""
    from components import excitation
    try:
        if lf.md.modelName == "Excitation":
            given = {k: v for k, v in values.items() if k in excitation.PARAMETERS}
            present = bool(given.get("file")) and Path(given["file"]).is_file()     # a missing one: resolve_files
            excitation.validated(given, read_file=present)
        else:
            model = spec.create(types.SimpleNamespace(experiment_start=0.0, **values))
            if step and hasattr(model, "step_function"):
                model.step_function(step)
    except ParameterError as exc:
        return exc.problems
    except Exception:       # anything else: the FMU's own initialisation reports it, as it always has
        return []
    return []


"""Parameter and event values typed with their unit ("5 mm", "10 ms", "2 %", or a ratio
"1/2"), converted to the unit the FMU gives the variable before anything reads them.

A Real variable's unit is the one its FMU declares, else the one its description states
(``fmu_access.variable_unit``). A value typed in that unit or with an SI prefix of it
converts (``units.converted``: exactly, from the digits typed); "%" converts where the unit
is "-" (none); a unit typed where the FMU states none is refused (not known to convert). A
value that is no quantity is left as it is, for the type check to name
(``system.check_system``: "expected a Real, got 'abc'")."""
from __future__ import annotations

from .fmu_access import variable_unit
from .units import DIMENSIONLESS, converted, prefix_hint, quantity


def resolve_quantities(scn, loaded: dict) -> list:
    """Problems of the typed values of ``scn``'s parameters and events; each that converts
    is replaced, in place, by its float in the variable's unit. ``loaded``: {instance:
    LoadedFmu}; a variable not there is left for the system's checks to name."""
    problems = []
    for name, inst in scn.instances.items():
        lf = loaded.get(name)
        for pname, value in list(inst.parameters.items()):
            got = _in_unit(lf, pname, value, f"instances.{name}.parameters.{pname}", f"{name}.{pname}", problems)
            if got is not None:
                inst.parameters[pname] = got
    for ev in scn.events:
        inst, _, var = ev.target.partition(".")
        got = _in_unit(loaded.get(inst), var, ev.value, f"events[{ev.index}].set.{ev.target}", ev.target, problems)
        if got is not None:
            ev.value = got
    return problems


def _in_unit(lf, var: str, value, where: str, shown: str, problems: list) -> float | None:
    """``value`` in ``var``'s unit where it is a quantity typed for a Real variable; None
    where it is not one (or does not convert: the problem appended)."""
    v = lf.variables.get(var) if lf is not None else None
    if v is None or v.type != "Real" or not isinstance(value, str):
        return None
    try:
        q = quantity(value)
    except ValueError as exc:
        problems.append(f"{where}: {value!r}: {exc}")
        return None
    if q is None:
        return None
    number, typed = q
    unit = variable_unit(lf, v)
    if typed and not unit:        # none stated: a percentage of what is not known either
        problems.append(f"{where}: '{value}' has a unit, but its FMU states none for {shown}: give a plain number")
        return None
    got = converted(number, typed, unit or "-")
    if got is None:
        problems.append(f"{where}: '{value}' does not convert: {shown} has no unit{_hint(typed, unit)}"
                        if unit in DIMENSIONLESS else
                        f"{where}: '{value}' does not convert to {unit}, the unit of {shown}{_hint(typed, unit)}")
    return got


def _hint(typed: str, unit: str) -> str:
    """What the unit takes: a plain number or a percentage, the unit with an SI prefix
    (``units.prefix_hint``), and that a rate in Hz is not an angular frequency."""
    if unit in DIMENSIONLESS:
        return " (give a plain number, or a percentage)"
    if typed.endswith("Hz") and unit == "rad/s":
        return " (a frequency in Hz is not one in rad/s: omega = 2 pi f)"
    return f" ({prefix_hint(unit)})"

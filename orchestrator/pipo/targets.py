"""``"mode:N"`` parameter values: a controller targets the plant's own natural frequencies.

A scenario may write ``omega1 = "mode:1"`` (or ``"mode:2@plant"`` to name the plant
instance when there are several) instead of a number: it is replaced, before the run, by
the N-th undamped natural frequency (rad/s) of that plant's chain, sqrt of the N-th
eigenvalue of ``M^-1 K`` with the actuator held (eq. 10-13), from the scenario's own
plant parameters (or the FMU's defaults); in Hz, divided by 2 pi, for a parameter whose
unit is Hz (``fmu_access.variable_unit``: an Excitation's ``frequency``, so a floor can be
shaken at the plant's resonance). The replaced values are kept in
``scn.resolved_targets`` (always in rad/s) for ``show`` and ``analyze``.
"""
from __future__ import annotations

import math
import re

from ..cosim.fmu_access import variable_unit
from ..cosim.scenario import closest
from ..cosim.system import type_ok
from .roles import plant_instances, plant_numbers
from .stability import chain_natural_frequencies

PATTERN = re.compile(r"mode:\s*(\S*?)\s*(?:@\s*(\S+))?")


STAND_IN = 1.0     # rad/s: a "mode:N" that names no mode, for the checks after its problem is said


def _stand_in(inst, pname: str) -> None:
    """A "mode:N" value that names no mode (its problem said): a frequency in its place for
    the checks that follow, so that they do not say again that it is not a number, nor
    that the FMU's default 0 is no frequency. The scenario does not run: its problem stands."""
    inst.parameters[pname] = STAND_IN


def _untyped(lf, params: dict) -> bool:
    """Whether a plant parameter is not of its variable's type (a unit that did not convert:
    '4 kN' for N/m): the system's check names it, and the modes are not computed from it."""
    return any(name in lf.variables and not type_ok(lf.variables[name].type, v) for name, v in params.items())


def _chain_ok(m, k, c) -> bool:
    """Whether the plant's model takes these masses, stiffnesses and dampers
    (``plant.validate_chain``): a k2 of -5 N/m, refused there, gave mode 1 at 0 rad/s and a
    second problem, the controller's omega1 = 0, that the user never typed."""
    from components.errors import ParameterError
    from components.plant import validate_chain
    try:
        validate_chain(m, k, c, [0.0] * len(m), [0.0] * len(m))
    except ParameterError:
        return False
    return True


def resolve_mode_references(scn, loaded) -> list:
    """Replace every "mode:N[@plant]" parameter value in ``scn``; return the problems."""
    problems = []
    plants = plant_instances(loaded)
    cache = {}
    scn.resolved_targets = getattr(scn, "resolved_targets", {})
    for name, inst in scn.instances.items():
        for pname, value in list(inst.parameters.items()):
            if not isinstance(value, str) or not value.strip().lower().startswith("mode:"):
                continue
            where = f"instances.{name}.parameters.{pname}"
            match = PATTERN.fullmatch(value.strip().lower()) if value.strip() else None
            number = match.group(1) if match else ""
            if not number.isdigit() or int(number) < 1:
                problems.append(f"{where}: {value!r} must be 'mode:N' with N = 1, 2, ... (optionally 'mode:N@PLANT')")
                _stand_in(inst, pname)
                continue
            target = value.strip().split("@", 1)[1].strip() if "@" in value else None
            if target is None:
                if len(plants) != 1:
                    problems.append(f"{where}: {value!r}: " + ("no Plant{n}DOF instance in the scenario" if not plants
                                    else f"{len(plants)} plant instances ({', '.join(plants)}); write 'mode:{number}@PLANT'"))
                    _stand_in(inst, pname)
                    continue
                target = plants[0]
            elif target not in plants:
                problems.append(f"{where}: {value!r}: '{target}' is not a plant instance{closest(target, plants)}")
                _stand_in(inst, pname)
                continue
            if target not in cache and _untyped(loaded[target], scn.instances[target].parameters):
                cache[target] = []           # a plant value of the wrong type: its own problem is said
            if target not in cache:
                try:
                    m, k, c = plant_numbers(loaded[target], scn.instances[target].parameters)
                    if not _chain_ok(m, k, c):
                        cache[target] = []     # the plant's model refuses them: said by its own check
                        _stand_in(inst, pname)
                        continue
                    cache[target] = [float(w) for w in chain_natural_frequencies(m, k)]
                except (ValueError, TypeError, ArithmeticError) as exc:
                    problems.append(f"{where}: {value!r}: the modes of '{target}' cannot be computed ({exc})")
                    cache[target] = []
                    _stand_in(inst, pname)
                    continue
            freqs = cache[target]
            if not freqs:
                _stand_in(inst, pname)
                continue
            if int(number) > len(freqs):
                problems.append(f"{where}: {value!r}: '{target}' has {len(freqs)} mode(s)")
                _stand_in(inst, pname)
                continue
            var = loaded[name].variables.get(pname)
            hertz = var is not None and variable_unit(loaded[name], var) == "Hz"
            inst.parameters[pname] = freqs[int(number) - 1] / (2.0 * math.pi) if hertz else freqs[int(number) - 1]
            scn.resolved_targets[f"{name}.{pname}"] = (value, freqs[int(number) - 1], target)
    return problems

"""The PIPO study's view of a system: which instance plays which role, and their numbers.

Roles are found by FMU model name among this project's FMUs (author ``OWN_AUTHOR``: another
tool's FMU of the same model name is an FMU like any other, ``own_model``): a ``Plant{n}DOF`` plant (masses ``m_i`` kg, springs
``k_i`` N/m, dampers ``c_i`` N s/m), a ``PIPOController`` and the actuator that drives the
plant's ``u`` (``ServoActuator``, ``IdealActuator`` or any FMU meeting the contract below).
A system with neither a plant nor a controller is not a PIPO system: the study adds nothing
to its run.

The actuator contract: an actuator FMU has a Real input ``u_cmd`` (m) and Real outputs
``u`` (m) and ``du`` (m/s); ``du_cmd`` (m/s) is an optional input. Any FMU meeting it can
replace ``IdealActuator`` or ``ServoActuator``; its ``u_cmd`` must be connected. In a loop
(the controller's outputs reaching what drives the plant's ``u``), that driver is the
controller itself or an FMU meeting the contract: the theory has no model of anything else.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from ..cosim.fmu_access import parameter_value

PLANT = re.compile(r"Plant(\d+)DOF")
CONTROLLER = "PIPOController"
SERVO = "ServoActuator"
MODELLED_ACTUATORS = (SERVO, "IdealActuator")       # the actuators the linear analysis has a model of
OWN_MODELS = (CONTROLLER, *MODELLED_ACTUATORS, "Excitation")     # with Plant{n}DOF: this project's model names
OWN_AUTHOR = "pipo-cosim"        # the author of this project's FMUs (``components/fmu/wrappers.py``)
ACTUATOR_INPUTS = ("u_cmd",)
ACTUATOR_OUTPUTS = ("u", "du")


@dataclass(frozen=True)
class Roles:
    plant: str | None          # instance names, None where absent
    controller: str | None
    actuator: str | None       # the instance whose output drives the plant's ``u``

    @property
    def loop(self) -> bool:
        """A plant and a PIPO controller: the loop the theory models."""
        return self.plant is not None and self.controller is not None

    @property
    def any(self) -> bool:
        return self.plant is not None or self.controller is not None


def own_model(loaded) -> str | None:
    """The model name of one of this project's FMUs (author ``OWN_AUTHOR``), None for any
    other: the study's models (the plant's numbers, the filters, the servo's gains) are of
    those, and another tool's FMU that takes one of their names (an actuator model-named
    ``ServoActuator`` with no ``kp``) is not read as if it were one."""
    return loaded.md.modelName if loaded.md.author == OWN_AUTHOR else None


def is_plant(loaded) -> bool:
    return PLANT.fullmatch(own_model(loaded) or "") is not None


def borrowed_names(loaded: dict) -> list:
    """Warnings for instances of another tool's FMU that bears the model name of one of this
    project's (``own_model``): the study does not take it for ours."""
    out = []
    for name, lf in loaded.items():
        model = lf.md.modelName
        if own_model(lf) is None and (PLANT.fullmatch(model) or model in OWN_MODELS):
            by = f"author '{lf.md.author}'" if lf.md.author else "no author"
            out.append(f"instances.{name}: its FMU is model-named {model} but is not this project's ({by}, not "
                       f"'{OWN_AUTHOR}'): the study has no model of it and takes it as any other FMU")
    return out


def plant_instances(loaded: dict) -> list:
    return [name for name, lf in loaded.items() if is_plant(lf)]


def find_roles(scn, loaded: dict) -> Roles:
    """The plant (the first one whose ``u`` is driven, else the first), the first PIPO
    controller and the plant's actuator. A second plant with its ``u`` left free is the
    same chain without control, beside the controlled one (``sdof-ground-sine``)."""
    plants = plant_instances(loaded)
    driven = [p for p in plants if any(c.dst == f"{p}.u" for c in scn.connections)]
    plant = next(iter(driven or plants), None)
    ctrl = next((n for n, lf in loaded.items() if own_model(lf) == CONTROLLER), None)
    actuator = next((c.src_instance for c in scn.connections if plant and c.dst == f"{plant}.u"), None)
    return Roles(plant, ctrl, actuator)


def value(loaded, params: dict, name: str):
    """A parameter of a role's instance (scenario value, else start value; 0.0 if none)."""
    v = parameter_value(loaded, params, name)
    return 0.0 if v is None else v


def plant_dofs(loaded_plant) -> int:
    return int(PLANT.fullmatch(loaded_plant.md.modelName).group(1))


def plant_numbers(loaded_plant, params) -> tuple:
    """(m, k, c) lists of a Plant{n}DOF instance: the scenario's values, else the FMU's."""
    n = plant_dofs(loaded_plant)
    return tuple([float(value(loaded_plant, params, f"{p}{i}")) for i in range(1, n + 1)] for p in "mkc")


def check_actuators(scn, loaded: dict) -> list:
    """Problems of a PIPO system: its actuator (the instance driving the plant's ``u``), or,
    where none drives it, any FMU meeting the actuator contract, whose ``u_cmd`` is not
    connected (a connection from an instance the file's problems left out counts: it is
    made). A system that is not a PIPO one, and a spare actuator beside the one driving the
    plant, are run as given."""
    roles = find_roles(scn, loaded)
    if not roles.any:
        return []
    connected = {c.dst for c in scn.connections + scn.left_out_connections}
    problems = []
    driver = loaded.get(roles.actuator)
    if roles.loop and driver is not None and roles.actuator != roles.controller and not _is_actuator(driver) \
            and _reaches(scn, roles.controller, roles.actuator):
        problems.append(f"instances.{roles.actuator}: '{roles.actuator}' ({driver.md.modelName}) drives "
                        f"'{roles.plant}.u' but does not meet the actuator contract: {'; '.join(_contract_gaps(driver))}")
        return problems
    for name in [roles.actuator] if roles.actuator is not None else list(loaded):
        if name in loaded and _is_actuator(loaded[name]) and f"{name}.u_cmd" not in connected:
            problems.append(f"instances.{name}: actuator input '{name}.u_cmd' is not connected "
                            "(the actuator contract requires it)")
    return problems


def _reaches(scn, src: str, dst: str) -> bool:
    """Whether instance ``src``'s outputs reach instance ``dst`` through the connections."""
    reach, todo = {src}, [src]
    while todo:
        here = todo.pop()
        for c in scn.connections + scn.left_out_connections:
            if c.src_instance == here and c.dst_instance not in reach:
                reach.add(c.dst_instance)
                todo.append(c.dst_instance)
    return dst in reach


def _contract_gaps(lf) -> list:
    """What an FMU lacks of the actuator contract (module docstring), each with the variables
    of that kind it has."""
    gaps = []
    for names, causality, units in ((ACTUATOR_INPUTS, "input", ("m",)), (ACTUATOR_OUTPUTS, "output", ("m", "m/s"))):
        have = sorted(n for n, v in lf.variables.items() if v.causality == causality and v.type == "Real")
        for name, unit in zip(names, units):
            v = lf.variables.get(name)
            if v is None or v.causality != causality or v.type != "Real":
                gaps.append(f"no Real {causality} '{name}' ({unit}; its Real {causality}s: "
                            f"{', '.join(have) if have else 'none'})")
    return gaps


def _is_actuator(lf) -> bool:
    """Whether an FMU meets the actuator contract (module docstring)."""
    variables = lf.variables
    return all(variables.get(n) is not None and variables[n].causality == "input" for n in ACTUATOR_INPUTS) \
        and all(variables.get(n) is not None and variables[n].causality == "output" for n in ACTUATOR_OUTPUTS)


def default_analysis_signal(scn, loaded: dict) -> list:
    """A PIPO system without ``[analysis]`` analyses its plant's ``x1``. No problems."""
    if not scn.analysis_signal:
        plant = find_roles(scn, loaded).plant
        if plant is not None and "x1" in loaded[plant].variables:
            scn.analysis_signal = f"{plant}.x1"
    return []


def loop_delay_of(system) -> float | None:
    """The loop delay (s) around the analysed instance (the plant), on the system's schedule."""
    signal = system.scn.analysis_signal
    return system.loop_delay(signal.split(".", 1)[0]) if signal else None


def unmodelled_actuator(scn, loaded: dict) -> str | None:
    """The model name of the loop's actuator where the linear analysis has no model of it
    (``MODELLED_ACTUATORS``): the theory and its verdict then take it as ideal (u = u_cmd);
    None for a modelled one, for a driver of the plant that is no actuator, or no loop."""
    roles = find_roles(scn, loaded)
    if not roles.loop or roles.actuator not in loaded or not _is_actuator(loaded[roles.actuator]):
        return None         # no actuator between (the controller drives the plant itself): nothing assumed
    driver = loaded[roles.actuator]
    if own_model(driver) in MODELLED_ACTUATORS:
        return None
    name = driver.md.modelName
    return f"{name} of another author" if name in MODELLED_ACTUATORS else name

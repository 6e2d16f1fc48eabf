"""Check a scenario against its FMUs' model descriptions and resolve where FMUs live.

``check_system`` gathers every problem (unknown instance or variable with the closest
names, wrong causality, type mismatch, an input connected twice, an unconnected input the
actuator contract requires, event targets) and raises them together.

The actuator contract: an actuator FMU has a Real input ``u_cmd`` (m) and Real outputs
``u`` (m) and ``du`` (m/s); ``du_cmd`` (m/s) is an optional input. Any FMU meeting it can
replace ``IdealActuator`` or ``ServoActuator``; its ``u_cmd`` must be connected.
"""
from __future__ import annotations

import os
from pathlib import Path

from .errors import InputError
from .scenario import Scenario, closest

ACTUATOR_INPUTS = ("u_cmd",)
ACTUATOR_OUTPUTS = ("u", "du")


def fmu_dir() -> Path:
    """Where built FMUs live: $PIPO_COSIM_FMU_DIR, the checkout's fmus/, or a user cache."""
    env = os.environ.get("PIPO_COSIM_FMU_DIR")
    if env:
        return Path(env)
    from components.build import REPO_FMU_DIR
    if (REPO_FMU_DIR.parent / "pyproject.toml").is_file():
        return REPO_FMU_DIR
    return Path.home() / ".cache" / "pipo-cosim" / "fmus"


def resolve_fmu(spec: str, base_dir: Path, build=True, log=None) -> Path:
    """Path of an instance's FMU: a built FMU by model name (rebuilt if missing or
    stale) or a path to a ``.fmu`` file (relative to the scenario's folder)."""
    from components import build as builder
    if spec.lower().endswith(".fmu") or "/" in spec or os.sep in spec:
        path = Path(spec)
        return path if path.is_absolute() else (base_dir / path)
    known = builder.known_names()
    if spec not in known:
        raise InputError(f"fmu = '{spec}' is neither a built FMU{closest(spec, known)} nor a path to a .fmu file")
    out = fmu_dir()
    if build:
        builder.ensure_built(out, [spec], log=log)
    return out / f"{spec}.fmu"


def _type_ok(var_type: str, value) -> bool:
    if var_type == "Real":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if var_type in ("Integer", "Enumeration"):
        return isinstance(value, int) and not isinstance(value, bool)
    if var_type == "Boolean":
        return isinstance(value, bool)
    return isinstance(value, str)


def derive_order(scn: Scenario) -> list:
    """Gauss-Seidel order: depth-first along the connections from the analysis signal's
    instance (the plant), then any instance not reached, in file order."""
    start = scn.analysis_signal.split(".", 1)[0]
    order: list = []

    def visit(name):
        if name in order or name not in scn.instances:
            return
        order.append(name)
        for c in scn.connections:
            if c.src_instance == name:
                visit(c.dst_instance)
    visit(start)
    for name in scn.instances:
        visit(name)
    return order


def check_system(scn: Scenario, loaded: dict) -> None:
    """Raise one InputError listing every problem of the scenario against its FMUs."""
    problems: list = []

    def lookup(port: str, where: str, causalities, what: str):
        inst, var = port.split(".", 1)
        variables = loaded[inst].variables
        if var not in variables:
            problems.append(f"{where}: '{inst}' ({loaded[inst].md.modelName}) has no variable '{var}'"
                            f"{closest(var, variables)}")
            return None
        v = variables[var]
        if v.causality not in causalities:
            problems.append(f"{where}: '{port}' is {v.causality}, not {what}")
            return None
        return v

    for name, inst in scn.instances.items():
        variables = loaded[name].variables
        for pname, value in inst.parameters.items():
            w = f"instances.{name}.parameters.{pname}"
            if pname not in variables:
                problems.append(f"{w}: '{name}' ({loaded[name].md.modelName}) has no parameter '{pname}'"
                                f"{closest(pname, [n for n, v in variables.items() if v.causality in ('parameter', 'input')])}")
                continue
            v = variables[pname]
            if v.causality not in ("parameter", "input") or v.variability == "constant":
                problems.append(f"{w}: '{pname}' is a {v.variability} {v.causality}; only parameters and inputs can be set")
            elif not _type_ok(v.type, value):
                problems.append(f"{w}: expected a {v.type}, got {value!r}")

    connected: dict = {}
    for i, c in enumerate(scn.connections, start=1):
        i = c.index or i
        w = f"connections[{i}]"
        src = lookup(c.src, f"{w}.from", ("output",), "an output")
        dst = lookup(c.dst, f"{w}.to", ("input",), "an input")
        if c.dst in connected:
            problems.append(f"{w}.to: input '{c.dst}' is already connected by connections[{connected[c.dst]}]")
        connected.setdefault(c.dst, i)
        if src is not None and dst is not None:
            if src.type != dst.type:
                problems.append(f"{w}: '{c.src}' is {src.type} but '{c.dst}' is {dst.type}")
            elif src.type != "Real":
                problems.append(f"{w}: only Real connections are supported, '{c.src}' is {src.type}")
        if c.src_instance == c.dst_instance:
            problems.append(f"{w}: connects instance '{c.src_instance}' to itself")

    for i, ev in enumerate(scn.events, start=1):
        w = f"events[{i}].set.{ev.target}"
        v = lookup(ev.target, w, ("input", "parameter"), "an input or a parameter")
        if v is None:
            continue
        if v.causality == "parameter" and v.variability != "tunable":
            problems.append(f"{w}: parameter is {v.variability}, only tunable parameters can change during a run")
        if ev.target in connected:
            problems.append(f"{w}: input is connected; an event cannot override a connection")
        if not _type_ok(v.type, ev.value):
            problems.append(f"{w}: expected a {v.type}, got {ev.value!r}")

    if scn.analysis_signal:
        lookup(scn.analysis_signal, "analysis.signal", ("output",), "an output")

    for name, lf in loaded.items():
        variables = lf.variables
        is_actuator = all(variables.get(n) is not None and variables[n].causality == "input" for n in ACTUATOR_INPUTS) \
            and all(variables.get(n) is not None and variables[n].causality == "output" for n in ACTUATOR_OUTPUTS)
        if is_actuator and f"{name}.u_cmd" not in connected:
            problems.append(f"instances.{name}: actuator input '{name}.u_cmd' is not connected "
                            "(the actuator contract requires it)")

    if problems:
        raise InputError(problems, str(scn.source) if scn.source else scn.name)

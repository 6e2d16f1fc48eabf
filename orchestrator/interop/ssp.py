"""SSP 1.0 export and import (``SystemStructure.ssd``, the FMUs and a parameter file under
``resources/``); every archive written validates against the SSP 1.0 schemas.

Export writes, per instance, an ``ssd:Component`` with its connectors (every connected
input, every output but String ones), its parameter values inline (an ``ssv:ParameterSet``
named ``initialValues``, ``ssv``) and its step size as ``osp:StepSizeHint`` (annotation
type ``com.opensimulationplatform``, read by libcosim and by Ecos). The system gets a
``ssd:ParameterBinding`` whose ``source`` is ``resources/initialValues.ssv`` (the same
values under hierarchical names, for tools that read parameter files: FMPy), the
connections, an ``osp:FixedStepMaster`` annotation with the base step
(``org.open-simulation-platform``), and a ``ssd:DefaultExperiment`` with the stop time and
libcosim's ``osp:FixedStepAlgorithm`` (its base step: libcosim's C API crashes loading an
SSP without it).

What SSP has no standard form for (connection latencies, events, the algorithm and
Gauss-Seidel order, the analysis table, output interval, offsets, jitter) goes into an
annotation of type ``org.pipo-cosim.scenario``: one ``pc:Scenario`` element (namespace
``urn:pipo-cosim:ssp``) whose text is the scenario's own TOML (``cosim.scenario.to_toml``).
This project reads it back, other tools ignore it (``export_ssp`` returns a warning for
each such item that another tool will drop). Archives written before that element existed
held the TOML directly as the annotation's text (not allowed by the schema); they are still
read. Import reads the structure, the parameter values (inline sets, then ``.ssv`` sources
of components, then of the system, which take precedence as SSP 1.0 says), and the
annotation when present; FMUs are extracted into a cache folder named by the archive's
digest.
"""
from __future__ import annotations

import atexit
import math
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from fractions import Fraction
from pathlib import Path

from ..cosim.errors import InputError
from ..cosim.extracted import digest_of, extracted
from ..cosim.fmu_access import safe_extract
from ..cosim.scenario import KEYS, parse_toml, scenario_document, to_toml
from .ssv import NS, SSV_SOURCE, add_parameter_set, q, read_parameter_set, ssv_file, xs_double

OSP_COMPONENT = "com.opensimulationplatform"
OSP_SYSTEM = "org.open-simulation-platform"
OURS = "org.pipo-cosim.scenario"
FMU_TYPE = "application/x-fmu-sharedlibrary"


def _scenario_toml(scn) -> str:
    """The parts of a scenario SSP cannot hold, as TOML (read back by ``read_ssp``)."""
    doc = scenario_document(scn, fmus=False, parameters=False)
    sim = doc.pop("simulation")
    return to_toml({**sim, **doc})


def _warnings(scn) -> list:
    """One line for each part of the scenario that tools other than this one drop."""
    out = []
    if any(c.delay for c in scn.connections):
        out.append("connection latencies have no SSP form: kept in the pipo-cosim annotation, dropped by other tools")
    if scn.events:
        out.append("events have no SSP form: kept in the pipo-cosim annotation, dropped by other tools")
    if any(i.offset or i.jitter for i in scn.instances.values()):
        out.append("offsets and jitter have no SSP form: kept in the pipo-cosim annotation only")
    if scn.algorithm.value != "jacobi":
        out.append(f"the {scn.algorithm.value} schedule has no SSP form: other tools use their own "
                   "(libcosim and Ecos: fixed-step, all instances step together)")
    if scn.expectations:
        out.append(f"the {len(scn.expectations)} [[expect]] entries have no SSP form and are not in the archive: "
                   "`pipo-cosim test` runs them from the .toml file")
    return out


def base_step(scn) -> Fraction:
    """The largest step (s) that divides every instance's step size."""
    steps = [i.step_size for i in scn.instances.values()]
    base = steps[0]
    for s in steps[1:]:
        base = Fraction(math.gcd(base.numerator * s.denominator, s.numerator * base.denominator),
                        base.denominator * s.denominator)
    return base


def _typed_parameters(system) -> dict:
    """{instance: [(variable, FMI type, value)]} of the scenario's parameter values."""
    return {name: [(p, system.loaded[name].variables[p].type, v) for p, v in inst.parameters.items()]
            for name, inst in system.scn.instances.items()}


def _connectors(comp: ET.Element, variables: dict, inputs: set) -> None:
    """Every connected input and every output that is not a String, sorted by name."""
    ports = {v: "input" for v in inputs}
    ports.update({v.name: "output" for v in variables.values() if v.causality == "output" and v.type != "String"})
    if not ports:
        return
    holder = ET.SubElement(comp, q("ssd:Connectors"))
    for name, kind in sorted(ports.items()):
        var = variables[name]
        el = ET.SubElement(holder, q("ssd:Connector"), {"name": name, "kind": kind})
        if var.type == "Enumeration":        # the schema needs the enumeration's name
            if getattr(var, "declaredType", None) is not None:
                ET.SubElement(el, q("ssc:Enumeration"), {"name": var.declaredType.name})
        else:
            ET.SubElement(el, q(f"ssc:{var.type}"))


def archive_names(paths: dict) -> dict:
    """{instance: its FMU's name in the archive}: the file's own name, one per file; of two
    files of one name from different folders the later gets the first number no file is
    named ("IdealActuator-2.fmu"), so that neither takes the other's place."""
    files = list(dict.fromkeys(Path(p).resolve() for p in paths.values()))
    own = {f.name for f in files}
    named: dict = {}
    for f in files:
        name, k = f.name, 1
        while name in named.values():
            k += 1
            name = f"{f.stem}-{k}{f.suffix}"
            if name in own:                  # another file's own name: not this one's to take
                name = f.name
        named[f] = name
    return {inst: f"resources/{named[Path(p).resolve()]}" for inst, p in paths.items()}


def _component(elements: ET.Element, system, name: str, source: str, params: list, inputs: set) -> tuple:
    """Write one ``ssd:Component``; (``source``, its name in the archive; the FMU's path)."""
    path = Path(system.paths[name])
    comp = ET.SubElement(elements, q("ssd:Component"), {"name": name, "source": source, "type": FMU_TYPE})
    _connectors(comp, system.loaded[name].variables, inputs)
    if params:
        binding = ET.SubElement(ET.SubElement(comp, q("ssd:ParameterBindings")), q("ssd:ParameterBinding"))
        add_parameter_set(ET.SubElement(binding, q("ssd:ParameterValues")), params)
    ann = ET.SubElement(ET.SubElement(comp, q("ssd:Annotations")), q("ssc:Annotation"), {"type": OSP_COMPONENT})
    ET.SubElement(ann, q("osp:StepSizeHint"), {"value": xs_double(system.scn.instances[name].step_size)})
    return source, path


def _system_annotations(sys_el: ET.Element, scn, base: Fraction) -> None:
    anns = ET.SubElement(sys_el, q("ssd:Annotations"))
    info = ET.SubElement(ET.SubElement(anns, q("ssc:Annotation"), {"type": OSP_SYSTEM}), q("osp:SimulationInformation"))
    ET.SubElement(info, q("osp:FixedStepMaster"), {"description": "FixedStepAlgorithm", "stepSize": xs_double(base)})
    ours = ET.SubElement(ET.SubElement(anns, q("ssc:Annotation"), {"type": OURS}), q("pc:Scenario"),
                         {"format": "toml"})
    ours.text = _scenario_toml(scn)


def _default_experiment(root: ET.Element, scn, base: Fraction) -> None:
    exp = ET.SubElement(root, q("ssd:DefaultExperiment"), {"startTime": "0.0", "stopTime": xs_double(scn.stop_time)})
    # libcosim takes its algorithm from here (without it, its C API crashes loading the file)
    alg = ET.SubElement(ET.SubElement(ET.SubElement(exp, q("ssd:Annotations")), q("ssc:Annotation"),
                                      {"type": OSP_COMPONENT}), q("osp:Algorithm"))
    ET.SubElement(alg, q("osp:FixedStepAlgorithm"), {"baseStepSize": xs_double(base), "startTime": "0.0",
                                                     "stopTime": xs_double(scn.stop_time)})


def _write_archive(out_path: Path, files: dict, resources: dict) -> None:
    """The zip archive, written to ``OUT.part`` and renamed into place."""
    out_path.parent.mkdir(parents=True, exist_ok=True)
    part = out_path.with_name(out_path.name + ".part")
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zf:
        for arcname, data in files.items():
            zf.writestr(arcname, data)
        for arcname, path in resources.items():
            zf.write(path, arcname)
    os.replace(part, out_path)


def export_ssp(system, out_path) -> list:
    """Write ``system`` (a planned ``cosim.System``) as an SSP archive; return the warnings
    (one line each) about what other tools will not see."""
    scn = system.scn
    params = _typed_parameters(system)
    inputs = {}
    for c in scn.connections:
        inputs.setdefault(c.dst_instance, set()).add(c.dst.split(".", 1)[1])
    root = ET.Element(q("ssd:SystemStructureDescription"),
                      {"name": scn.name, "version": "1.0", "generationTool": "pipo-cosim"})
    sys_el = ET.SubElement(root, q("ssd:System"),
                           {"name": scn.name, "description": " ".join(scn.description.split())[:500]})
    qualified = [(f"{n}.{p}", t, v) for n, items in params.items() for p, t, v in items]
    if qualified:
        ET.SubElement(ET.SubElement(sys_el, q("ssd:ParameterBindings")), q("ssd:ParameterBinding"),
                      {"source": SSV_SOURCE})
    elements = ET.SubElement(sys_el, q("ssd:Elements"))
    sources = archive_names(system.paths)
    resources = dict(_component(elements, system, n, sources[n], params[n], inputs.get(n, set()))
                     for n in scn.instances)
    if scn.connections:
        connections = ET.SubElement(sys_el, q("ssd:Connections"))
        for c in scn.connections:
            ET.SubElement(connections, q("ssd:Connection"), {
                "startElement": c.src_instance, "startConnector": c.src.split(".", 1)[1],
                "endElement": c.dst_instance, "endConnector": c.dst.split(".", 1)[1]})
    base = base_step(scn)
    _system_annotations(sys_el, scn, base)
    _default_experiment(root, scn, base)
    ET.indent(root)
    files = {"SystemStructure.ssd": ET.tostring(root, encoding="utf-8", xml_declaration=True)}
    if qualified:
        files[SSV_SOURCE] = ssv_file(qualified)
    _write_archive(Path(out_path), files, resources)
    return _warnings(scn)


def _extract(path: Path) -> Path:
    """The SSP archive extracted once for every process (``cosim.extracted``), or into a
    temporary folder removed at exit when the cache cannot be written."""
    try:
        with zipfile.ZipFile(path) as zf:
            folder = extracted(path, "ssp", digest_of(path), "SystemStructure.ssd",
                               lambda dest: safe_extract(zf, dest, str(path)))
            if folder is None:
                folder = Path(tempfile.mkdtemp(prefix="pipo_ssp_"))
                atexit.register(shutil.rmtree, folder, True)
                safe_extract(zf, str(folder), str(path))
    except zipfile.BadZipFile:
        raise InputError(f"{path}: not an SSP archive (not a zip file)") from None
    return folder


def _annotation_toml(system: ET.Element, where: str) -> dict:
    """The scenario TOML of this project's annotation ({} without one): the ``pc:Scenario``
    element's text, or, in archives written before that element existed, the annotation's
    own text."""
    for ann in system.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") != OURS:
            continue
        el = ann.find("pc:Scenario", NS)
        text = el.text if el is not None else ann.text
        if text and text.strip():
            return parse_toml(text, f"{where}: pipo-cosim annotation")
    return {}


def _parameter_file(folder: Path, source: str, problems: list, what: str) -> dict:
    """{name: value} of a referenced ``.ssv`` file ({} and a problem when unreadable)."""
    try:
        return read_parameter_set(ET.parse(folder / source).getroot())
    except (OSError, ET.ParseError) as exc:
        problems.append(f"{what}: parameter file '{source}' cannot be read: {exc}")
        return {}


def _bound_parameters(element: ET.Element, folder: Path, problems: list, what: str) -> dict:
    """The values of an element's ``ssd:ParameterBinding``s, inline sets and ``source``
    files, later bindings overriding earlier ones (SSP 1.0)."""
    params = {}
    for binding in element.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        if binding.get("source"):
            params.update(_parameter_file(folder, binding.get("source"), problems, what))
        for pset in binding.findall("ssd:ParameterValues/ssv:ParameterSet", NS):
            params.update(read_parameter_set(pset))
    return params


def _instances(system: ET.Element, folder: Path, extra: dict, problems: list) -> dict:
    base = None
    fsm = system.find("ssd:Annotations/ssc:Annotation/osp:SimulationInformation/osp:FixedStepMaster", NS)
    if fsm is not None and fsm.get("stepSize"):
        base = float(fsm.get("stepSize"))
    # system-level values name "instance.variable" and take precedence (SSP 1.0)
    on_system = _bound_parameters(system, folder, problems, "system")
    instances = {}
    for comp in system.findall("ssd:Elements/ssd:Component", NS):
        name = comp.get("name")
        source = comp.get("source", "")
        if not (folder / source).is_file():
            problems.append(f"component '{name}': source '{source}' is not in the archive")
        params = _bound_parameters(comp, folder, problems, f"component '{name}'")
        params.update({k.split(".", 1)[1]: v for k, v in on_system.items() if k.split(".", 1)[0] == name})
        hint = comp.find("ssd:Annotations/ssc:Annotation/osp:StepSizeHint", NS)
        step = float(hint.get("value")) if hint is not None else base
        if step is None:
            problems.append(f"component '{name}': no osp:StepSizeHint and no osp:FixedStepMaster step size")
        inst = {"fmu": str(folder / source), "step_size": step, "parameters": params}
        inst.update(extra.get("instances", {}).get(name, {}))
        instances[name] = inst
    return instances


def read_ssp(path) -> dict:
    """A scenario document (as ``scenario.read_document`` gives) from an SSP archive or a
    ``SystemStructure.ssd`` file; every problem reported at once."""
    path = Path(path)
    folder = _extract(path) if path.suffix.lower() == ".ssp" else path.parent
    ssd = folder / "SystemStructure.ssd" if path.suffix.lower() == ".ssp" else path
    where = str(path)
    try:
        root = ET.parse(ssd).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"cannot read SystemStructure.ssd: {exc}", where) from None
    problems = []
    system = root.find("ssd:System", NS)
    if system is None:
        raise InputError("no ssd:System element", where)
    extra = _annotation_toml(system, where)
    instances = _instances(system, folder, extra, problems)
    connections = extra.get("connections")
    if connections is None:
        connections = [{"from": f"{c.get('startElement')}.{c.get('startConnector')}",
                        "to": f"{c.get('endElement')}.{c.get('endConnector')}"}
                       for c in system.findall("ssd:Connections/ssd:Connection", NS)]
    exp = root.find("ssd:DefaultExperiment", NS)
    stop = extra.get("stop_time", float(exp.get("stopTime")) if exp is not None and exp.get("stopTime") else None)
    if stop is None:
        problems.append("no stop time (ssd:DefaultExperiment stopTime)")
    if problems:
        raise InputError(problems, where)
    sim = {"stop_time": stop}
    for key in sorted(KEYS["simulation"] - {"stop_time"}):      # every [simulation] key the annotation holds
        if key in extra:
            sim[key] = extra[key]
    doc = {"description": extra.get("description", system.get("description", "")), "simulation": sim,
           "instances": instances, "connections": connections}
    for key in ("events", "analysis"):
        if extra.get(key):
            doc[key] = extra[key]
    return doc



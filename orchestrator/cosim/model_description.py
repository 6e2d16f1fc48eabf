"""An FMI 2.0 ``modelDescription.xml`` read into plain objects (``read``).

The objects carry the attribute names of the standard's XML (section 2.2 of FMI 2.0), the
names FMPy's reader gives them too, so code written against either reads the same:
``ModelDescription`` (``fmiVersion``, ``modelName``, ``guid``, ``coSimulation``,
``defaultExperiment``, ``unitDefinitions``, ``typeDefinitions``, ``modelVariables``,
``outputs``, ``derivatives``, ``initialUnknowns``), ``ScalarVariable`` and ``Unknown``.
As there, attribute values stay the XML's strings (``start``, ``min``, ``max``, the
default experiment's times) except the value references and indices (int) and the
capability flags (bool); a variable's ``causality`` defaults to "local", its
``variability`` to "continuous" and its ``initial`` to the standard's table (section
2.2.7), and ``declaredType``, ``derivative`` and the model structure's indices are
resolved to the objects they name.

It reads with the standard library's parser (no validation against the schema: the
checks that matter to a run are made here and by ``fmu_access.open_fmu``); a description
it cannot read raises ``ModelDescriptionError`` with one line saying what is wrong.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET


class ModelDescriptionError(ValueError):
    """A modelDescription.xml that cannot be read (the message says where)."""


class _Plain:
    """Attributes given by keyword; shown by the ones that are set."""

    _fields: tuple = ()

    def __init__(self, **values):
        for name in self._fields:
            setattr(self, name, values.pop(name, None))
        if values:
            raise TypeError(f"{type(self).__name__} has no attribute {next(iter(values))!r}")

    def __repr__(self) -> str:
        shown = ", ".join(f"{n}={getattr(self, n)!r}" for n in self._fields[:3] if getattr(self, n) is not None)
        return f"{type(self).__name__}({shown})"


class DefaultExperiment(_Plain):
    _fields = ("startTime", "stopTime", "tolerance", "stepSize")


class BaseUnit(_Plain):
    _fields = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


class DisplayUnit(_Plain):
    _fields = ("name", "factor", "offset")


class Unit(_Plain):
    _fields = ("name", "baseUnit", "displayUnits")


class Item(_Plain):
    _fields = ("name", "value", "description")


class SimpleType(_Plain):
    _fields = ("name", "type", "description", "quantity", "unit", "displayUnit", "relativeQuantity", "min", "max",
               "nominal", "unbounded", "items")


class ScalarVariable(_Plain):
    _fields = ("name", "valueReference", "type", "description", "causality", "variability", "initial",
               "canHandleMultipleSetPerTimeInstant", "declaredType", "start", "unit", "displayUnit",
               "relativeQuantity", "derivative", "reinit", "nominal", "unbounded", "quantity", "min", "max")


class Unknown(_Plain):
    _fields = ("variable", "dependencies", "dependenciesKind")


class Category(_Plain):
    _fields = ("name", "description")


# FMI 2.0, section 4.3.1 (co-simulation) and 3.3.1 (model exchange): the capability flags
# (bool, default false) and the one integer, of each kind of interface
_FLAGS = ("needsExecutionTool", "canHandleVariableCommunicationStepSize", "canInterpolateInputs",
          "canRunAsynchronuously", "canBeInstantiatedOnlyOncePerProcess", "canNotUseMemoryManagementFunctions",
          "canGetAndSetFMUstate", "canSerializeFMUstate", "providesDirectionalDerivative",
          "completedIntegratorStepNotNeeded")
_INTEGERS = ("maxOutputDerivativeOrder",)


class Interface(_Plain):
    """A ``<CoSimulation>`` or ``<ModelExchange>`` element: ``modelIdentifier``, the
    capability flags (bool) and ``maxOutputDerivativeOrder`` (int)."""

    _fields = ("modelIdentifier",) + _FLAGS + _INTEGERS


class ModelDescription(_Plain):
    _fields = ("fmiVersion", "modelName", "guid", "description", "author", "version", "copyright", "license",
               "generationTool", "generationDateAndTime", "variableNamingConvention", "numberOfEventIndicators",
               "numberOfContinuousStates", "defaultExperiment", "coSimulation", "modelExchange", "logCategories",
               "unitDefinitions", "typeDefinitions", "modelVariables", "outputs", "derivatives", "initialUnknowns")


_HEADER = ("fmiVersion", "modelName", "guid", "description", "author", "version", "copyright", "license",
           "generationTool", "generationDateAndTime", "variableNamingConvention")
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
_TRUE = ("true", "1")

# FMI 2.0, section 2.2.7, table of "initial": the default per variability and causality
# (None: the combination has no initial attribute; missing: not allowed)
_INITIAL = {
    "constant": {"output": "exact", "local": "exact"},
    "fixed": {"parameter": "exact", "calculatedParameter": "calculated", "local": "calculated"},
    "tunable": {"parameter": "exact", "calculatedParameter": "calculated", "local": "calculated"},
    "discrete": {"input": "exact", "output": "calculated", "local": "calculated"},
    "continuous": {"input": "exact", "output": "calculated", "local": "calculated", "independent": None},
}


def read(raw: bytes) -> ModelDescription:
    """The model description in ``raw`` (the bytes of modelDescription.xml)."""
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise ModelDescriptionError(str(exc)) from None
    return from_element(root)


def from_element(root) -> ModelDescription:
    """The model description of the parsed document whose root element is ``root``."""
    if root.tag != "fmiModelDescription":
        raise ModelDescriptionError(f"the root element is <{root.tag}>, not <fmiModelDescription>")
    md = ModelDescription(**{a: root.get(a) for a in _HEADER})
    if not (md.fmiVersion or "").startswith("2."):
        raise ModelDescriptionError(f"FMI version {md.fmiVersion!r} is not 2.0")
    if md.guid is None:
        raise ModelDescriptionError("<fmiModelDescription> has no guid")
    md.numberOfEventIndicators = _int(root, "numberOfEventIndicators", 0)
    md.numberOfContinuousStates = len(root.findall("ModelStructure/Derivatives/Unknown"))
    md.logCategories = [Category(name=c.get("name"), description=c.get("description"))
                        for c in root.findall("LogCategories/Category")]
    experiment = root.find("DefaultExperiment")
    md.defaultExperiment = None if experiment is None else DefaultExperiment(
        **{a: experiment.get(a) for a in DefaultExperiment._fields})
    md.coSimulation = _interface(root.find("CoSimulation"))
    md.modelExchange = _interface(root.find("ModelExchange"))
    md.unitDefinitions = [_unit(u) for u in root.findall("UnitDefinitions/Unit")]
    md.typeDefinitions = [_simple_type(t) for t in root.findall("TypeDefinitions/SimpleType")]
    types = {t.name: t for t in md.typeDefinitions}
    md.modelVariables = [_variable(e, types) for e in _variables(root)]
    _resolve_derivatives(md.modelVariables)
    md.outputs, md.derivatives, md.initialUnknowns = (
        _unknowns(root, part, md.modelVariables) for part in ("Outputs", "Derivatives", "InitialUnknowns"))
    return md


def _int(element, name: str, default):
    text = element.get(name)
    if text is None:
        return default
    try:
        return int(text)
    except ValueError:
        raise ModelDescriptionError(f"<{element.tag}> {name}={text!r} is not an integer") from None


def _interface(element):
    if element is None:
        return None
    if not element.get("modelIdentifier"):
        raise ModelDescriptionError(f"<{element.tag}> has no modelIdentifier")
    out = Interface(modelIdentifier=element.get("modelIdentifier"))
    for flag in _FLAGS:
        setattr(out, flag, element.get(flag) in _TRUE)
    for name in _INTEGERS:
        setattr(out, name, _int(element, name, 0))
    return out


def _unit(element) -> Unit:
    base = element.find("BaseUnit")
    return Unit(name=element.get("name"),
                baseUnit=None if base is None else BaseUnit(**{a: base.get(a) for a in BaseUnit._fields}),
                displayUnits=[DisplayUnit(name=d.get("name"), factor=d.get("factor"), offset=d.get("offset"))
                              for d in element.findall("DisplayUnit")])


def _simple_type(element) -> SimpleType:
    if len(element) == 0 or element[0].tag not in _TYPES:
        raise ModelDescriptionError(f"SimpleType {element.get('name')!r} has no type element")
    first = element[0]
    kind = first.tag
    values = {a: first.get(a) for a in ("quantity", "unit", "displayUnit", "min", "max", "nominal")}
    return SimpleType(name=element.get("name"), type=kind, description=element.get("description"),
                      relativeQuantity=first.get("relativeQuantity") in _TRUE,
                      unbounded=first.get("unbounded") in _TRUE,
                      items=[Item(name=i.get("name"), value=i.get("value"), description=i.get("description"))
                             for i in first.findall("Item")], **values)


def _variables(root):
    holder = root.find("ModelVariables")
    return [] if holder is None else [e for e in holder if e.tag == "ScalarVariable"]


def _variable(element, types: dict) -> ScalarVariable:
    name = element.get("name")
    if not name:
        raise ModelDescriptionError("a <ScalarVariable> has no name")
    value = next((child for child in element if child.tag in _TYPES), None)
    if value is None:
        raise ModelDescriptionError(f"variable {name!r} has no type element (Real, Integer, Boolean, String, "
                                    "Enumeration)")
    v = ScalarVariable(name=name, valueReference=_int(element, "valueReference", None), type=value.tag,
                       description=element.get("description"), causality=element.get("causality", "local"),
                       variability=element.get("variability", "continuous"), initial=element.get("initial"),
                       canHandleMultipleSetPerTimeInstant=element.get("canHandleMultipleSetPerTimeInstant"),
                       start=value.get("start"))
    if v.valueReference is None:
        raise ModelDescriptionError(f"variable {name!r} has no valueReference")
    if v.type == "Real":
        v.unit, v.displayUnit, v.derivative = value.get("unit"), value.get("displayUnit"), value.get("derivative")
        v.relativeQuantity = value.get("relativeQuantity") in _TRUE
        v.reinit = value.get("reinit") in _TRUE
        v.nominal, v.unbounded = value.get("nominal"), value.get("unbounded") in _TRUE
    if v.type in ("Real", "Integer", "Enumeration"):
        v.quantity, v.min, v.max = value.get("quantity"), value.get("min"), value.get("max")
    declared = value.get("declaredType")
    if declared is not None and declared not in types:
        raise ModelDescriptionError(f"variable {name!r} has declaredType={declared!r}, which is not defined")
    v.declaredType = types.get(declared) if declared is not None else None
    if v.initial is None:
        allowed = _INITIAL.get(v.variability, {})
        if v.causality not in allowed:
            raise ModelDescriptionError(f"variable {name!r} has causality={v.causality!r} with "
                                        f"variability={v.variability!r}, which FMI 2.0 does not allow")
        v.initial = allowed[v.causality]
    return v


def _index(text: str, variables: list, what: str):
    """The variable a 1-based index of the model structure names."""
    try:
        k = int(text)
    except (TypeError, ValueError):
        raise ModelDescriptionError(f"{what} {text!r} is not a variable index") from None
    if not 1 <= k <= len(variables):
        raise ModelDescriptionError(f"{what} {k} is not the index of a variable (there are {len(variables)})")
    return variables[k - 1]


def _resolve_derivatives(variables: list) -> None:
    for v in variables:
        if v.derivative is not None:
            v.derivative = _index(v.derivative, variables, f"variable {v.name!r}: derivative")


def _unknowns(root, part: str, variables: list) -> list:
    out = []
    for u in root.findall(f"ModelStructure/{part}/Unknown"):
        unknown = Unknown(variable=_index(u.get("index"), variables, f"ModelStructure/{part}: index"))
        deps, kinds = u.get("dependencies"), u.get("dependenciesKind")
        if deps is not None:
            unknown.dependencies = [_index(d, variables, f"ModelStructure/{part}: dependency") for d in deps.split()]
        if kinds is not None:
            unknown.dependenciesKind = kinds.split()
        out.append(unknown)
    return out

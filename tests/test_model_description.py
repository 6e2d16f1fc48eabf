"""The master's own FMI 2.0 model-description reader and C binding (``cosim.model_description``,
``cosim.fmi2``): the same facts as FMPy's reader on every FMU the project has and on a
description that uses every part of the schema the reader covers, a clear line for each
kind of broken description, and a library without the functions a run calls refused."""
from __future__ import annotations

import _ctypes
import os
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from orchestrator.cosim import fmi2, model_description
from orchestrator.cosim.errors import FmuCallError
from orchestrator.cosim.fmu_access import FmuInstance, open_fmu

from new_python import last_line

DATA = Path(__file__).parent / "data"

RICH = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Rich" guid="{1234}" description="every part"
    author="a" version="3" generationTool="hand" generationDateAndTime="2026-12-14T00:00:00Z"
    variableNamingConvention="structured" numberOfEventIndicators="2">
  <CoSimulation modelIdentifier="Rich" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="1" maxOutputDerivativeOrder="2" needsExecutionTool="false"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/><DisplayUnit name="mm" factor="1000"/></Unit>
    <Unit name="s"/>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Length"><Real quantity="Length" unit="m" min="-1" max="1" relativeQuantity="true"/></SimpleType>
    <SimpleType name="Mode"><Enumeration><Item name="off" value="1"/><Item name="on" value="2"/></Enumeration></SimpleType>
  </TypeDefinitions>
  <LogCategories><Category name="logAll" description="everything"/></LogCategories>
  <DefaultExperiment startTime="0" stopTime="2.5" tolerance="1e-6" stepSize="0.001"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x" valueReference="0" causality="output" description="position (m)">
      <Real declaredType="Length" start="0.1"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="v" valueReference="1" causality="output">
      <Real unit="m/s" derivative="1" nominal="2"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="u" valueReference="2" causality="input"><Real start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="k" valueReference="3" causality="parameter" variability="tunable">
      <Real start="10" min="0"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="n" valueReference="4" causality="parameter" variability="fixed">
      <Integer start="3" max="9"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="on" valueReference="5" causality="input" variability="discrete">
      <Boolean start="true"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="label" valueReference="6" causality="parameter" variability="fixed">
      <String start="hello"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="mode" valueReference="7" causality="parameter" variability="fixed">
      <Enumeration declaredType="Mode" start="2"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="time" valueReference="8" causality="independent"><Real/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="c" valueReference="9" variability="constant"><Real start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies="" /><Unknown index="2" dependencies="3 4" dependenciesKind="fixed tunable"/></Outputs>
    <Derivatives><Unknown index="2"/></Derivatives>
    <InitialUnknowns><Unknown index="1" dependencies="4"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""

VARIABLE_FIELDS = ("name", "valueReference", "type", "description", "causality", "variability", "initial", "start",
                   "unit", "displayUnit", "nominal", "quantity", "min", "max")


def _name(obj):
    return None if obj is None else obj.name


def _same(ours, theirs) -> None:
    """Every fact the project reads from a description, ours against FMPy's."""
    for field in ("fmiVersion", "modelName", "guid", "description", "generationTool", "generationDateAndTime",
                  "variableNamingConvention", "numberOfEventIndicators", "numberOfContinuousStates"):
        assert getattr(ours, field) == getattr(theirs, field), field
    for field in ("modelIdentifier", "needsExecutionTool", "canHandleVariableCommunicationStepSize",
                  "canInterpolateInputs", "canGetAndSetFMUstate", "canSerializeFMUstate", "maxOutputDerivativeOrder",
                  "canBeInstantiatedOnlyOncePerProcess", "canNotUseMemoryManagementFunctions"):
        assert getattr(ours.coSimulation, field) == getattr(theirs.coSimulation, field), field
    if theirs.defaultExperiment is None:
        assert ours.defaultExperiment is None
    else:
        for field in ("startTime", "stopTime", "tolerance", "stepSize"):
            assert getattr(ours.defaultExperiment, field) == getattr(theirs.defaultExperiment, field), field
    assert len(ours.modelVariables) == len(theirs.modelVariables)
    for a, b in zip(ours.modelVariables, theirs.modelVariables):
        for field in VARIABLE_FIELDS:
            assert getattr(a, field) == getattr(b, field), (a.name, field)
        assert _name(a.declaredType) == _name(b.declaredType), a.name
        assert _name(a.derivative) == _name(b.derivative), a.name
        if b.declaredType is not None:
            for field in ("type", "quantity", "unit", "min", "max"):
                assert getattr(a.declaredType, field) == getattr(b.declaredType, field), (a.name, field)
    for part in ("outputs", "derivatives", "initialUnknowns"):
        mine, fmpys = getattr(ours, part), getattr(theirs, part)
        assert [u.variable.name for u in mine] == [u.variable.name for u in fmpys], part
        assert [None if u.dependencies is None else [d.name for d in u.dependencies] for u in mine] == \
            [None if u.dependencies is None else [d.name for d in u.dependencies] for u in fmpys], part
        assert [u.dependenciesKind for u in mine] == [u.dependenciesKind for u in fmpys], part
    assert [(u.name, [d.name for d in u.displayUnits]) for u in ours.unitDefinitions] == \
        [(u.name, [d.name for d in u.displayUnits]) for u in theirs.unitDefinitions]
    assert [(t.name, t.type, [i.name for i in t.items]) for t in ours.typeDefinitions] == \
        [(t.name, t.type, [i.name for i in t.items]) for t in theirs.typeDefinitions]


def test_the_project_fmus_read_as_fmpy_reads_them(fmu_paths):
    for path in fmu_paths.values():
        with zipfile.ZipFile(path) as zf:
            ours = model_description.read(zf.read("modelDescription.xml"))
        _same(ours, read_model_description(str(path), validate=False))


def test_the_test_fmus_and_a_description_of_every_part_read_as_fmpy_reads_them(tmp_path):
    rich = tmp_path / "modelDescription.xml"
    rich.write_text(RICH)
    for xml in sorted(DATA.glob("*/modelDescription.xml")) + [rich]:
        _same(model_description.read(xml.read_bytes()), read_model_description(str(xml), validate=False))
    md = model_description.read(RICH.encode())      # and the facts themselves, from the text above
    x, v, u, k, n, on, label, mode, time, c = md.modelVariables
    assert (x.declaredType.unit, x.start, x.initial, v.derivative is x, v.nominal) == ("m", "0.1", "calculated", True, "2")
    assert (u.initial, k.initial, n.type, n.max, on.type, on.initial) == ("exact", "exact", "Integer", "9", "Boolean", "exact")
    assert (label.start, mode.declaredType.items[1].name, time.initial, c.causality, c.initial) == \
        ("hello", "on", None, "local", "exact")
    assert md.outputs[0].dependencies == [] and md.outputs[1].dependencies == [u, k]
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.maxOutputDerivativeOrder == 2
    assert (md.numberOfEventIndicators, md.numberOfContinuousStates, md.defaultExperiment.stopTime) == (2, 1, "2.5")


@pytest.mark.parametrize("edit, expected", [
    (lambda t: t.replace('fmiVersion="2.0"', 'fmiVersion="3.0"'), "FMI version '3.0' is not 2.0"),
    (lambda t: t.replace(' guid="{1234}"', ""), "has no guid"),
    (lambda t: t.replace('modelIdentifier="Rich" ', ""), "<CoSimulation> has no modelIdentifier"),
    (lambda t: t.replace('declaredType="Length"', 'declaredType="Width"'), "'x' has declaredType='Width'"),
    (lambda t: t.replace('name="c" valueReference="9"', 'name="c" valueReference="9" causality="input"'),
     "'c' has causality='input' with variability='constant'"),
    (lambda t: t.replace('dependencies="3 4"', 'dependencies="3 40"'), "dependency 40 is not the index of a variable"),
    (lambda t: t.replace('<Unknown index="2"/>', '<Unknown index="two"/>'), "index 'two' is not a variable index"),
    (lambda t: t.replace('valueReference="4"', 'valueReference="four"'), "valueReference='four' is not an integer"),
    (lambda t: t.replace('<Boolean start="true"/>', ""), "'on' has no type element"),
    (lambda t: t.replace("</ModelVariables>", ""), "mismatched tag"),
])
def test_a_broken_description_is_one_line_naming_what_is_wrong(edit, expected):
    with pytest.raises(model_description.ModelDescriptionError) as err:
        model_description.read(edit(RICH).encode())
    assert expected in str(err.value) and "\n" not in str(err.value)


@pytest.mark.skipif(sys.platform != "linux", reason="the archive below is laid out for linux64")
def test_a_library_without_the_functions_of_a_run_is_refused_naming_them(fmu_paths, tmp_path):
    """An FMU whose binary lacks fmi2DoStep and the rest: fmi2Instantiate fails with one
    message naming what is missing, and the library is unloaded at once."""
    empty = tmp_path / "Rich.so"
    empty.write_bytes(Path(_ctypes.__file__).read_bytes())      # a shared library, not an FMU's
    fmu = tmp_path / "Rich.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", RICH)
        zf.write(empty, "binaries/linux64/Rich.so")
    loaded = open_fmu(fmu)
    inst = FmuInstance("rich", loaded)
    try:
        with pytest.raises(FmuCallError) as err:
            inst.instantiate()
        assert "does not export fmi2Instantiate, fmi2FreeInstance" in str(err.value) and "fmi2DoStep" in str(err.value)
        assert inst.dead and not _mapped(fmi2.library_path(loaded.unzip_dir, "Rich"))
    finally:
        inst.close()
        loaded.close()


def test_the_platform_folder_and_suffix_are_fmi_2s():
    """FMI 2.0, section 2.1.7: binaries/linux64/*.so, win64/*.dll, darwin64/*.dylib."""
    expected = {"linux": ("linux64", ".so"), "win32": ("win64", ".dll"), "darwin": ("darwin64", ".dylib")}
    if sys.platform in expected:
        assert (fmi2.PLATFORM, fmi2.SUFFIX) == expected[sys.platform]
    assert fmi2.library_path("/x", "M") == str(Path("/x", "binaries", fmi2.PLATFORM, "M" + fmi2.SUFFIX))


def _mapped(path: str) -> bool:
    """Whether the shared library at ``path`` is loaded into this process."""
    with open("/proc/self/maps") as fh:
        return any(line.rstrip().endswith(os.path.realpath(path)) for line in fh)


@pytest.mark.skipif(sys.platform != "linux", reason="the C FMU is laid out for linux64")
def test_an_instantiation_that_returns_null_unloads_the_library(tmp_path):
    """fmi2Instantiate returning NULL (the C FMU refuses a GUID that is not its own, as FMI
    2.0 section 2.1.5 asks): FmuCallError "NULL", the instance dead, its library unloaded
    and closing it afterwards calls nothing."""
    from c_fmu import build_c_fmu
    good = build_c_fmu("mixer", "Mixer", tmp_path)
    wrong = tmp_path / "wrong-guid.fmu"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(wrong, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'guid="{6f1d', b'guid="{0000')
            zout.writestr(item, data)
    loaded = open_fmu(wrong)
    inst = FmuInstance("m", loaded)
    try:
        with pytest.raises(FmuCallError, match="fmi2Instantiate returned NULL|fmi2Instantiate.*NULL"):
            inst.instantiate()
        assert inst.dead and not _mapped(fmi2.library_path(loaded.unzip_dir, "Mixer"))
        inst.close()
        assert inst.state == "freed"
    finally:
        loaded.close()
    ok = FmuInstance("m", open_fmu(good))        # and the right GUID instantiates from the same binding
    try:
        ok.instantiate()
        assert ok.state == "instantiated" and _mapped(fmi2.library_path(ok.loaded.unzip_dir, "Mixer"))
    finally:
        ok.close()
    assert not _mapped(fmi2.library_path(ok.loaded.unzip_dir, "Mixer"))


def test_the_master_imports_no_fmpy_attrs_or_lxml(fmu_paths):
    """Opening, instantiating and stepping an FMU, and the master's modules themselves,
    load none of them (0.06 s of a command's start)."""
    code = ("import sys\n"
            "from orchestrator.cosim import fmu_access, run, system, compiled_loop, scenario, results\n"
            f"loaded = fmu_access.open_fmu({str(fmu_paths['IdealActuator'])!r})\n"
            "inst = fmu_access.FmuInstance('a', loaded)\n"
            "inst.instantiate(); inst.initialize({}, 0.0, 1.0); inst.bind(['u_cmd'], ['u']); inst.do_step(0.0, 0.1)\n"
            "inst.close(); loaded.close()\n"
            "print(sorted(m for m in ('fmpy', 'attrs', 'attr', 'lxml') if m in sys.modules))\n")
    assert last_line(code, timeout=120) == "[]"

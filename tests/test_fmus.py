"""The built FMUs: validation, standalone simulation, several in one process, failures."""
from __future__ import annotations

import ast
import math
import os
import shutil
import sys

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from components import build
from orchestrator.cosim.errors import FmuCallError
from orchestrator.cosim.fmu_access import FmuInstance, open_fmu
from test_models import WN, ZETA, sdof_free

NAMES = build.fmu_names((1, 2, 3))


@pytest.mark.parametrize("name", NAMES)
def test_fmu_validates_and_simulates_alone(fmu_paths, name):
    assert validate_fmu(str(fmu_paths[name])) == []
    result = simulate_fmu(str(fmu_paths[name]))          # its default experiment
    assert len(result) > 10 and result["time"][-1] > 0


def test_fmu_code_imports_only_the_standard_library():
    allowed = set(sys.stdlib_module_names) | {"pythonfmu", "_sha256", "_sha2"}   # SHA-256 before and from 3.12
    for rel in build.BUNDLED:
        tree = ast.parse((build.HERE / rel).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                mods = [node.module]
            else:
                continue
            for mod in mods:
                assert mod.split(".")[0] in allowed, f"{rel} imports {mod}"


def run_instance(loaded, name, params, h, n, inputs=None, outputs=("x1",)):
    inst = FmuInstance(name, loaded)
    try:
        inst.instantiate()
        inst.initialize(params, 0.0, n * h)
        inst.bind(list(inputs or []), list(outputs))
        rows = []
        for k in range(n):
            inst.do_step(k * h, h)
            rows.append(list(inst.get_outputs()))
        return np.array(rows)
    finally:
        inst.close()


@pytest.mark.parametrize("h", [1e-4, 1e-3, 1e-2])
def test_plant_fmu_free_vibration_matches_analytical(fmu_paths, h):
    loaded = open_fmu(fmu_paths["Plant1DOF"])
    try:
        n = int(round(1.0 / h))
        x = run_instance(loaded, "plant", {"x1_start": 0.005, "v1_start": 1.0}, h, n)[:, 0]
    finally:
        loaded.close()
    t = h * np.arange(1, n + 1)
    expected = sdof_free(t, 0.005, 1.0, WN, ZETA)          # default m1, k1, c1 are the paper's SDOF
    assert np.max(np.abs(x - expected)) / np.max(np.abs(expected)) < 1e-6


def test_all_fmus_together_and_two_plants_with_different_parameters(fmu_paths):
    loaded = {n: open_fmu(p) for n, p in fmu_paths.items()}
    instances = []
    try:
        for n in NAMES:
            inst = FmuInstance(f"{n}-a", loaded[n])
            inst.instantiate()
            inst.initialize({}, 0.0, 1.0)
            instances.append(inst)
        stiff = FmuInstance("plant-stiff", loaded["Plant1DOF"])
        soft = FmuInstance("plant-soft", loaded["Plant1DOF"])
        for inst, k in ((stiff, 900.0), (soft, 100.0)):
            inst.instantiate()
            inst.initialize({"k1": k, "c1": 0.0, "v1_start": 1.0}, 0.0, 1.0)
            inst.bind([], ["x1"])
            instances.append(inst)
        h = 1e-3
        xs = {"stiff": [], "soft": []}
        for k in range(500):
            for key, inst in (("stiff", stiff), ("soft", soft)):
                inst.do_step(k * h, h)
                xs[key].append(inst.get_outputs()[0])
        t = h * np.arange(1, 501)
        assert np.allclose(xs["stiff"], np.sin(30.0 * t) / 30.0, atol=1e-9)
        assert np.allclose(xs["soft"], np.sin(10.0 * t) / 10.0, atol=1e-9)
    finally:
        for inst in instances:
            inst.close()
        for lf in loaded.values():
            lf.close()


def test_invalid_parameters_are_refused_at_initialisation(fmu_paths):
    loaded = open_fmu(fmu_paths["Plant2DOF"])
    inst = FmuInstance("plant", loaded)
    try:
        inst.instantiate()
        with pytest.raises(FmuCallError) as err:
            inst.initialize({"m2": 0.0, "k1": -1.0}, 0.0, 1.0)
        assert err.value.function == "fmi2ExitInitializationMode"
        assert "m2 = 0.0 kg must be > 0" in str(err.value) and "k1 = -1.0" in str(err.value)
        with pytest.raises(FmuCallError):       # no further call reaches a failed instance
            inst.do_step(0.0, 1e-3)
    finally:
        inst.close()
        loaded.close()


def test_exception_in_do_step_is_logged_and_fails_the_step(fmu_paths):
    """omega1 above the Nyquist frequency of the step makes Tustin pre-warping impossible:
    the model raises inside doStep; the FMU logs it and fails the step, the host lives."""
    loaded = open_fmu(fmu_paths["PIPOController"])
    inst = FmuInstance("controller", loaded)
    try:
        inst.instantiate()
        inst.initialize({"omega1": 5000.0}, 0.0, 1.0)
        inst.bind(["x"], ["u_cmd"])
        with pytest.raises(FmuCallError) as err:
            inst.do_step(0.0, 1e-3)
        assert err.value.function == "fmi2DoStep" and err.value.status == "Discard"
        assert "Nyquist" in str(err.value) and "controller" in str(err.value)
        with pytest.raises(FmuCallError):
            inst.do_step(1e-3, 1e-3)
    finally:
        inst.close()
        loaded.close()


def test_repeated_instantiation_in_one_process(fmu_paths):
    """pythonfmu's loader over-releases the entry module's dict; the build compensates."""
    loaded = open_fmu(fmu_paths["IdealActuator"])
    try:
        for k in range(8):
            out = run_instance(loaded, f"act{k}", {}, 1e-3, 3, inputs=[], outputs=("u",))
            assert out.shape == (3, 1)
    finally:
        loaded.close()


def test_the_helper_package_travels_as_one_archive_of_source_and_bytecode(fmu_paths):
    """resources/ holds the package as one zip (each module's .py and its unchecked-hash
    .pyc, PEP 552) and no loose copy; the entry script puts it on sys.path."""
    import zipfile
    with zipfile.ZipFile(fmu_paths["Plant1DOF"]) as zf:
        names = zf.namelist()
        archive = [n for n in names if n.startswith("resources/pipo_model_") and n.endswith(".zip")]
        assert len(archive) == 1 and not any(n.startswith(archive[0][:-4] + "/") for n in names)
        package = archive[0][len("resources/"):-4]
        with zipfile.ZipFile(__import__("io").BytesIO(zf.read(archive[0]))) as inner:
            members = set(inner.namelist())
    sources = {n for n in members if n.endswith(".py")}
    assert {f"{package}/{rel}" for rel in build.BUNDLED} == sources
    for rel in sources:
        assert rel[:-3] + ".pyc" in members
        # flags word (bytes 4-8) = 1: hash-based, not checked against the source
    with zipfile.ZipFile(fmu_paths["Plant1DOF"]) as zf, \
            zipfile.ZipFile(__import__("io").BytesIO(zf.read(archive[0]))) as inner:
        pyc = inner.read(f"{package}/plant.pyc")
    import importlib.util
    assert pyc[:4] == importlib.util.MAGIC_NUMBER and int.from_bytes(pyc[4:8], "little") == 1


def test_bytecode_of_another_interpreter_falls_back_to_the_source(fmu_paths, tmp_path):
    """An FMU whose bundled .pyc files carry another magic number (an interpreter of
    another version): zipimport takes the sources beside them, and the FMU runs."""
    import io
    import zipfile
    src = fmu_paths["IdealActuator"]
    out = tmp_path / "IdealActuator.fmu"
    with zipfile.ZipFile(src) as zf, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as new:
        for info in zf.infolist():
            data = zf.read(info.filename)
            if info.filename.startswith("resources/pipo_model_") and info.filename.endswith(".zip"):
                package = info.filename[len("resources/"):-4]
                buf = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(data)) as inner, zipfile.ZipFile(buf, "w") as rewritten:
                    for member in inner.infolist():
                        body = inner.read(member.filename)
                        if member.filename.endswith(".pyc"):
                            body = b"\x00\x00\r\n" + body[4:]        # no interpreter's magic number
                        rewritten.writestr(member.filename, body)
                data = buf.getvalue()
            new.writestr(info.filename, data)
    saved = {m: sys.modules.pop(m) for m in list(sys.modules) if m.startswith(package)}
    loaded = open_fmu(out)
    try:
        assert run_instance(loaded, "act", {}, 1e-3, 3, inputs=[], outputs=("u",)).shape == (3, 1)
        assert sys.modules[f"{package}.ideal"].__file__.endswith(".py")       # from the source
    finally:
        loaded.close()
        for m in [m for m in sys.modules if m.startswith(package)]:
            del sys.modules[m]
        sys.modules.update(saved)


def test_an_fmu_instantiates_after_the_first_archive_is_gone(fmu_paths, tmp_path, monkeypatch):
    """The same FMU opened again in a new folder after the first was closed (removed: each
    a temporary folder of this process's own, the cache off) and
    the package's modules dropped (as an in-process build does): pythonfmu runs the entry
    file in the first instance's module, whose __file__ names the removed folder. The entry
    script takes its own folder from sys.path, imports the package again from its own
    archive, registers its own library's release (``native_exit``), and leaves sys.path with
    no archive that is gone and this one once."""
    monkeypatch.setenv("PIPO_COSIM_FMU_CACHE", "off")
    first = open_fmu(fmu_paths["Plant1DOF"])
    try:
        run_instance(first, "plant", {}, 1e-3, 2)
    finally:
        first.close()
    package = next(m for m in sys.modules if m.startswith("pipo_model_") and "." not in m)
    native_exit = sys.modules[f"{package}.fmu.native_exit"]
    saved = {m: sys.modules.pop(m) for m in list(sys.modules) if m.startswith(package)}
    second = open_fmu(fmu_paths["Plant1DOF"])
    assert second.unzip_dir != first.unzip_dir and not os.path.exists(first.unzip_dir)
    try:
        for k in range(2):        # twice in the same folder: its archive is on sys.path once
            assert run_instance(second, f"plant{k}", {}, 1e-3, 3).shape == (3, 1)
        archive = os.path.join(second.unzip_dir, "resources", f"{package}.zip")
        archives = [p for p in sys.path if isinstance(p, str) and p.endswith(".zip")]
        assert archives.count(archive) == 1 and all(os.path.exists(p) for p in archives)
        reloaded = sys.modules[f"{package}.fmu.native_exit"]
        assert reloaded is not native_exit and reloaded.__file__.startswith(archive)
        binary = os.path.join(second.unzip_dir, "binaries", "linux64", "Plant1DOF.so")
        assert binary in reloaded._OFFSETS                     # guard_library was given this folder
    finally:
        second.close()
        for m in [m for m in sys.modules if m.startswith(package)]:
            del sys.modules[m]
        sys.modules.update(saved)


def test_mixed_up_helper_code_is_detected(tmp_path):
    """Two FMUs whose helper packages share a name but differ: the second refuses to run."""
    src = tmp_path / "src"
    shutil.copytree(build.HERE, src, ignore=shutil.ignore_patterns("__pycache__"))
    (src / "ideal.py").write_text((src / "ideal.py").read_text() + "\n# another version\n")
    a = build.build_fmus(tmp_path / "a", names=["Plant1DOF"], package="pipo_model_clash")[0]
    b = build.build_fmus(tmp_path / "b", names=["IdealActuator"], package="pipo_model_clash", source_dir=src)[0]
    la, lb = open_fmu(a), open_fmu(b)
    try:
        run_instance(la, "plant", {}, 1e-3, 2)
        inst = FmuInstance("actuator", lb)
        try:
            inst.instantiate()
            with pytest.raises(FmuCallError) as err:
                inst.initialize({}, 0.0, 1.0)
            assert "bundled helper code mismatch" in str(err.value)
        finally:
            inst.close()
    finally:
        la.close()
        lb.close()
        for mod in [m for m in sys.modules if m.startswith("pipo_model_clash")]:
            del sys.modules[mod]


def test_build_cli_and_staleness(tmp_path):
    from orchestrator.cli import main
    assert set(build.stale_fmus(tmp_path, ["Plant4DOF"])) == {"Plant4DOF"}
    assert main(["build", "--out", str(tmp_path), "--dofs", "4"]) == 0
    assert (tmp_path / "Plant4DOF.fmu").is_file() and (tmp_path / "ServoActuator.fmu").is_file()
    assert validate_fmu(str(tmp_path / "Plant4DOF.fmu")) == []
    assert build.stale_fmus(tmp_path, ["Plant4DOF", "IdealActuator"]) == []
    with pytest.raises(build.BuildError):
        build.fmu_names((11,))
    # a model description an older build completed (no build format in generationTool): rebuilt
    fmu = tmp_path / "IdealActuator.fmu"
    _rewrite_model_description(fmu, lambda xml: xml.replace(b'generationTool="pipo-cosim build '
                                                            + str(build.BUILD_FORMAT).encode() + b' on ', b'generationTool="'))
    assert build.stale_fmus(tmp_path, ["Plant4DOF", "IdealActuator"]) == ["IdealActuator"]


def _rewrite_model_description(fmu, change) -> None:
    import zipfile
    with zipfile.ZipFile(fmu) as zf:
        entries = [(i.filename, zf.read(i.filename)) for i in zf.infolist()]
    with zipfile.ZipFile(fmu, "w") as zf:
        for name, data in entries:
            zf.writestr(name, change(data) if name == "modelDescription.xml" else data)


# SI base units of the symbols our descriptions use (the SI brochure, 9th ed., table 4: N = kg m s^-2,
# Hz = s^-1), as FMI 2.0 BaseUnit exponents
SI = {"kg": {"kg": 1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s^2": {"m": 1, "s": -2}, "s": {"s": 1},
      "N": {"kg": 1, "m": 1, "s": -2}, "N/m": {"kg": 1, "s": -2}, "N s/m": {"kg": 1, "s": -1},
      "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "Hz": {"s": -1}, "1/s": {"s": -1}, "1/s^2": {"s": -2}}


@pytest.mark.parametrize("name", NAMES)
def test_fmus_declare_the_units_their_descriptions_give(fmu_paths, name):
    """Every Real variable whose description states a unit ("(N s/m)") declares it, and the
    model defines it in SI base units; a dimensionless one ("(-)") declares none."""
    from fmpy import read_model_description
    md = read_model_description(str(fmu_paths[name]))
    defined = {u.name: {k: getattr(u.baseUnit, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                        if getattr(u.baseUnit, k)} for u in md.unitDefinitions}
    assert set(defined) <= set(SI) and all(defined[u] == SI[u] for u in defined), defined
    declared = 0
    for v in md.modelVariables:
        at = {u: v.description.find(f"({u})") for u in SI if f"({u})" in v.description}
        stated = min(at, key=at.get) if at and v.type == "Real" else None         # the first unit it states
        assert v.unit == stated, (v.name, v.unit, v.description)
        declared += v.unit is not None
        if v.unit is not None:
            assert v.unit in defined, v.name
        if "(-)" in v.description:
            assert v.unit is None, v.name
    assert declared >= 2 and set(defined) == {v.unit for v in md.modelVariables if v.unit}


def test_fmu_descriptions_carry_units_and_experiment(fmu_paths):
    loaded = open_fmu(fmu_paths["Plant3DOF"])
    try:
        md = loaded.md
        assert "eq. 10-13" in md.description and md.defaultExperiment.stopTime
        for v in md.modelVariables:
            assert "(" in v.description and ")" in v.description, v.name
        assert math.isclose(float(loaded.variables["k2"].start), 100.0)
    finally:
        loaded.close()


def test_the_bundle_digest_is_hashlibs_sha256():
    """The FMUs' bundle check hashes with the interpreter's own SHA-256 (no OpenSSL to load):
    the digest is hashlib's, so FMUs built before and after agree."""
    import hashlib
    import importlib.util

    from components.fmu import digest as module
    from components.fmu.digest import digest
    if importlib.util.find_spec("_sha256") or importlib.util.find_spec("_sha2"):
        assert module.sha256.__module__ in ("_sha256", "_sha2")         # not hashlib's (OpenSSL)
    items = [("pkg/b.py", b"x" * 100_000), ("pkg/a.py", b"\0\1 plant"), ("z.py", b"")]
    h = hashlib.sha256()
    for rel, data in sorted(items):
        h.update(rel.encode())
        h.update(data)
    assert digest(items) == h.hexdigest()


def _units(path, names) -> dict:
    """{name: fmu_access.variable_unit} of the FMU at ``path``."""
    from orchestrator.cosim.fmu_access import variable_unit
    loaded = open_fmu(path)
    try:
        return {v: variable_unit(loaded, loaded.variables[v]) for v in names}
    finally:
        loaded.close()


def test_every_physical_variable_of_the_built_fmus_has_its_unit_read(fmu_paths):
    """fmu_access.variable_unit reads the unit a pythonfmu FMU states in its descriptions:
    the first parenthesised unit, wherever it stands ("(m), sampled at ..."), and never a
    reference such as "(eq. 5)" or a remark such as "(ZOH input)"."""
    expected = {"PIPOController": {"omega1": "rad/s", "zeta_f": "-", "discretization": "", "ma_window": "samples",
                                   "ramp_time": "s", "u_limit": "m", "x": "m", "u_cmd": "m", "du_cmd": "m/s",
                                   "g1": "-"},     # "(-): stable for 0 < g < 1 (eq. 9)": the unit, not the reference
                "Plant1DOF": {"k1": "N/m", "c1": "N s/m", "u": "m", "du": "m/s", "xg": "m", "vg": "m/s", "d1": "N",
                              "a1": "m/s^2"}}
    for name, units in expected.items():
        assert _units(fmu_paths[name], units) == units


def test_the_servos_gains_read_their_units(fmu_paths):
    """ServoActuator states kp in (1/s) and ki in (1/s^2): "1" over a unit is one."""
    assert _units(fmu_paths["ServoActuator"], ["kp", "ki"]) == {"kp": "1/s", "ki": "1/s^2"}


def test_a_string_parameter_has_no_unit_from_its_description(fmu_paths):
    """Excitation's file, "CSV file of time (s), value rows", was shown as file = "" s."""
    assert _units(fmu_paths["Excitation"], ["file", "t_decay"]) == {"file": "", "t_decay": "s"}

"""Build the FMUs: ``pipo-cosim build`` and ``build_fmus()`` from Python.

Each FMU bundles the model modules as a helper package named after a digest of their
sources (``pipo_model_<digest>``) and an entry script with a unique module name, so FMUs of
different versions never share helper code inside one interpreter. The modelDescription is
completed after pythonfmu writes it (``InitialUnknowns`` for the calculated outputs), so
``fmpy validate`` reports no problem.

The package travels as one archive, ``resources/pipo_model_<digest>.zip``, which the entry
script puts first on ``sys.path``: each module as its source and as bytecode compiled at build
time (unchecked-hash .pyc, PEP 552), which an interpreter of the same version imports
without compiling and any other takes the source of (zipimport skips a .pyc of another
magic number). An FMU is then 18 files to extract, not 29, and its modules are not compiled
in every fresh extraction folder: the package imports in 11 ms in place of 35 ms.
"""
from __future__ import annotations

import re
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

HERE = Path(__file__).resolve().parent
REPO_FMU_DIR = HERE.parent / "fmus"
BUNDLED = ["__init__.py", "errors.py", "linalg.py", "plant.py", "pipo.py", "servo.py", "ideal.py",
           "spectral.py", "excitation.py", "fmu/__init__.py", "fmu/digest.py", "fmu/native_exit.py",
           "fmu/wrappers.py"]
DEFAULT_DOFS = (1, 2, 3)
MAX_DOFS = 10
FIXED_NAMES = ("PIPOController", "ServoActuator", "IdealActuator", "Excitation")

SCRIPT = '''"""{name} FMU entry point, written by pipo-cosim's build (components/build.py)."""
import ctypes as _ctypes
import os as _os
import sys as _sys

# pythonfmu 0.7's loader (findClass) runs this file once per fmi2Instantiate and then calls
# Py_DECREF on the borrowed dict of this module; without this reference the module's
# globals are freed after the first instance and the next instantiation fails or crashes.
_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))

# The resources folder of the FMU being instantiated: pythonfmu puts it first on sys.path
# before it runs this file; from the second instantiation in a process on, it runs the file
# in the module of the first, whose __file__ is that FMU's (maybe removed since), with
# locals of its own (so no comprehension here: its scope would see the first run's names).
_first = _sys.path[0] if _sys.path else None
_resources = _first if isinstance(_first, str) and _os.path.isfile(_os.path.join(_first, "{module}.py")) \
    else _os.path.dirname(_os.path.abspath(__file__))

# pythonfmu puts a resources folder on sys.path at every fmi2Instantiate and never takes it
# off: this FMU's is kept once (its first place), and those of FMU folders since removed go
for _i in range(len(_sys.path) - 1, -1, -1):
    _p = _sys.path[_i]
    if isinstance(_p, str) and ((_p == _resources and _resources in _sys.path[:_i])
                                or (_os.path.basename(_p) == "resources" and not _os.path.isdir(_p))):
        del _sys.path[_i]

# the helper package, source and bytecode, in one archive there (build.py), put first on
# sys.path once: found before the archive of an FMU already removed (whose zip importer
# fails an import of a name it listed, where a missing folder passes it on), which goes
_archive = _os.path.join(_resources, "{package}.zip")
for _p in list(_sys.path):
    if isinstance(_p, str) and _p.endswith(".zip") and (_p == _archive or not _os.path.exists(_p)):
        _sys.path.remove(_p)
_sys.path.insert(0, _archive)

from {package}.fmu import native_exit as _native_exit, wrappers as _wrappers  # noqa: E402

# Registers the library's own state release to run before its C++ static destructors at
# exit (pythonfmu's exit-time use-after-free; see native_exit), in any host process.
_native_exit.guard_library(_os.path.join(_resources, "{module}.py"), "{name}")

{name} = _wrappers.make_slave_class("{name}", _wrappers.spec_for("{name}"), "{digest}", __name__)
'''


class BuildError(RuntimeError):
    """An FMU could not be built."""


def fmu_names(dofs=DEFAULT_DOFS) -> list:
    """Model names of the FMUs built for the given plant sizes."""
    bad = [n for n in dofs if not (isinstance(n, int) and 1 <= n <= MAX_DOFS)]
    if bad:
        raise BuildError(f"--dofs: {bad} out of range; a plant has 1 to {MAX_DOFS} degrees of freedom")
    return [f"Plant{n}DOF" for n in sorted(set(dofs))] + list(FIXED_NAMES)


def stage_package(dest: Path, package: str | None = None, source_dir: Path = HERE):
    """Copy the bundled modules into ``dest/<package>``; return (package dir, digest)."""
    from .fmu.digest import package_digest
    tmp = dest / "_staging"
    for rel in BUNDLED:
        target = tmp / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source_dir / rel, target)
    digest = package_digest(str(tmp))
    name = package or f"pipo_model_{digest[:12]}"
    final = dest / name
    tmp.rename(final)
    return final, digest


_DIGESTS: dict = {}      # (path, size, mtime) of every bundled source -> its digest, in this process


def source_digest() -> str:
    """Digest of the current model sources (what a freshly built FMU would carry). Kept
    while no bundled source changes size or modification time, so a system of several FMUs
    stages and hashes the sources once, not once per FMU."""
    key = tuple((rel, st.st_size, st.st_mtime_ns) for rel, st in ((rel, (HERE / rel).stat()) for rel in BUNDLED))
    if key not in _DIGESTS:       # what ``stage_package`` would find in its copy of the files
        from .fmu.digest import digest
        _DIGESTS[key] = digest((rel, (HERE / rel).read_bytes()) for rel in BUNDLED)
    return _DIGESTS[key]


def fmu_version(path: Path) -> str | None:
    """The source digest prefix an FMU was built from (its modelDescription version), with
    ``+build<N>`` when an older build (``BUILD_FORMAT``) completed its model description."""
    try:
        with zipfile.ZipFile(path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return None
    tool = root.get("generationTool") or ""
    made = re.match(r"pipo-cosim build (\d+)", tool)
    if made is None or int(made.group(1)) != BUILD_FORMAT:
        return f"{root.get('version')}+build{made.group(1) if made else 0}"
    return root.get("version")


def stale_fmus(out_dir: Path = REPO_FMU_DIR, names=None) -> list:
    """Names of FMUs in ``out_dir`` that are missing, built from other sources, or whose
    model description an older build completed (``BUILD_FORMAT``)."""
    names = list(names or fmu_names())
    current = source_digest()[:12]
    return [n for n in names if fmu_version(Path(out_dir) / f"{n}.fmu") != current]


def package_archive(pkg_dir: Path) -> bytes:
    """The zip archive of the package folder ``pkg_dir`` (entries ``NAME/...``, stored): each
    .py file and its unchecked-hash bytecode as ``module.pyc`` beside it (where zipimport
    looks), compiled by this interpreter."""
    import io
    import py_compile
    buf = io.BytesIO()
    with tempfile.TemporaryDirectory(prefix="pipo_pyc_") as tmp, zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for path in sorted(pkg_dir.rglob("*.py")):
            rel = f"{pkg_dir.name}/{path.relative_to(pkg_dir).as_posix()}"
            zf.writestr(rel, path.read_bytes())
            cfile = Path(tmp) / "module.pyc"
            py_compile.compile(str(path), cfile=str(cfile), dfile=rel, doraise=True,
                               invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
            zf.writestr(rel[:-3] + ".pyc", cfile.read_bytes())
    return buf.getvalue()


# What the completion below adds, numbered: an FMU whose model description an older build
# completed is rebuilt (``stale_fmus``). 2: units declared (``declare_units``).
BUILD_FORMAT = 2

# The SI base units (FMI 2.0 BaseUnit exponents, section 2.2.2) of each symbol a variable's
# description gives its unit in ("(N s/m)"); "1" in "1/s".
BASE_UNITS = {"1": {}, "m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "N": {"kg": 1, "m": 1, "s": -2},
              "rad": {"rad": 1}, "Hz": {"s": -1}}
_UNIT_IN_DESCRIPTION = re.compile(r"\(((?:1|[A-Za-z]+(?:\^-?\d+)?)(?:[ /][A-Za-z]+(?:\^-?\d+)?)*)\)")


def base_unit(unit: str) -> dict | None:
    """FMI 2.0 BaseUnit exponents of a unit written as our descriptions write it: symbols
    of ``BASE_UNITS`` with an optional ``^n``, a space between factors, one "/" before the
    denominator ("N s/m" -> kg 1, s -1; "m/s^2" -> m 1, s -2); None for any other text."""
    numerator, _, denominator = unit.partition("/")
    if "/" in denominator:
        return None
    out: dict = {}
    for sign, part in ((1, numerator), (-1, denominator)):
        for factor in part.split(" ") if part else ():
            symbol, _, power = factor.partition("^")
            if symbol not in BASE_UNITS:
                return None
            for base, exponent in BASE_UNITS[symbol].items():
                out[base] = out.get(base, 0) + sign * exponent * (int(power) if power else 1)
    return {k: v for k, v in out.items() if v}


def description_unit(description: str) -> str | None:
    """The unit a variable's description gives first in parentheses ("mass of floor 1 (kg)"),
    when ``base_unit`` reads it; None for none, for "(-)" and for text that is no unit."""
    for match in _UNIT_IN_DESCRIPTION.finditer(description or ""):
        if base_unit(match.group(1)) is not None and match.group(1) != "1":
            return match.group(1)
    return None


def declare_units(root: ET.Element) -> None:
    """Give every Real variable of model description ``root`` the ``unit`` its description
    states, and the model a ``UnitDefinitions`` of those units in SI base units (after
    CoSimulation, where the FMI 2.0 schema puts it): other FMI tools show and check them."""
    used = []
    for var in root.find("ModelVariables"):
        real, unit = var.find("Real"), description_unit(var.get("description"))
        if real is not None and unit is not None:
            real.set("unit", unit)
            if unit not in used:
                used.append(unit)
    if not used:
        return
    definitions = ET.Element("UnitDefinitions")
    for unit in used:
        ET.SubElement(ET.SubElement(definitions, "Unit", name=unit), "BaseUnit",
                      {k: str(v) for k, v in base_unit(unit).items()})
    after = [i for i, child in enumerate(root) if child.tag in ("ModelExchange", "CoSimulation")]
    root.insert(after[-1] + 1 if after else 0, definitions)


def _complete_model_description(fmu: Path, package: str, archive: bytes, starts: dict | None = None) -> None:
    """Complete a built FMU's model description and put its helper package's folder in
    ``resources/`` as the one ``archive``: ModelStructure/InitialUnknowns (every calculated
    output); every output without direct feedthrough (``dependencies=""``: an output changes
    only in a doStep, never when an input is set); a Real start value pythonfmu wrote with 16
    digits, where that is not the value (``starts``, name -> float), in full (``repr``: a
    host that sets every start value then runs the same numbers as one that sets none)."""
    with zipfile.ZipFile(fmu) as zf:
        entries = [(info, zf.read(info.filename)) for info in zf.infolist()
                   if not info.filename.startswith(f"resources/{package}/")]
    out = [(zipfile.ZipInfo(f"resources/{package}.zip", date_time=entries[0][0].date_time), archive)]
    for info, data in entries:
        if info.filename == "modelDescription.xml":
            root = ET.fromstring(data)
            variables = root.find("ModelVariables")
            structure = root.find("ModelStructure")
            unknowns = ET.SubElement(structure, "InitialUnknowns")
            for index, var in enumerate(variables, start=1):
                if var.get("causality") == "output" and var.get("initial") in (None, "calculated", "approx"):
                    ET.SubElement(unknowns, "Unknown", index=str(index))
                real = var.find("Real")
                exact = (starts or {}).get(var.get("name"))
                if real is not None and real.get("start") is not None and exact is not None \
                        and float(real.get("start")) != float(exact):
                    real.set("start", repr(float(exact)))
            for unknown in structure.find("Outputs") if structure.find("Outputs") is not None else ():
                unknown.set("dependencies", "")
            declare_units(root)
            root.set("generationTool", f"pipo-cosim build {BUILD_FORMAT} on {root.get('generationTool')}")
            ET.indent(root)
            data = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")
        out.append((info, data))
    tmp = fmu.with_suffix(".fmu.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, data in sorted(out, key=lambda e: e[0].filename):
            zf.writestr(info.filename, data)
    tmp.replace(fmu)


def build_fmus(out_dir=REPO_FMU_DIR, dofs=DEFAULT_DOFS, names=None, package: str | None = None,
               source_dir: Path = HERE, log=None) -> list:
    """Build FMUs into ``out_dir``; return their paths.

    ``names`` picks FMUs by model name (default: every FMU for ``dofs``). ``package`` and
    ``source_dir`` exist for tests that build deliberately clashing helper versions.
    """
    from pythonfmu import FmuBuilder

    names = list(names) if names else fmu_names(dofs)
    for name in names:
        if not (re.fullmatch(r"Plant([1-9]|10)DOF", name) or name in FIXED_NAMES):
            raise BuildError(f"unknown FMU {name!r}; known: Plant1DOF..Plant{MAX_DOFS}DOF, " + ", ".join(FIXED_NAMES))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    built = []
    with tempfile.TemporaryDirectory(prefix="pipo_build_") as tmp:
        stage = Path(tmp)
        pkg_dir, digest = stage_package(stage, package, source_dir)
        archive = package_archive(pkg_dir)
        saved_path = list(sys.path)
        try:
            for name in names:
                script = stage / f"pipo_{name.lower()}_{digest[:10]}.py"
                script.write_text(SCRIPT.format(name=name, package=pkg_dir.name, digest=digest, module=script.stem))
                target = out_dir / f"{name}.fmu"
                part = out_dir / f"{name}.fmu.build"
                try:
                    FmuBuilder.build_FMU(script, dest=part.with_suffix(".fmu"), project_files=[pkg_dir])
                except Exception as exc:  # pythonfmu raises bare exceptions
                    raise BuildError(f"building {name} failed: {exc}") from exc
                produced = part.with_suffix(".fmu")
                spec = sys.modules[f"{pkg_dir.name}.fmu.wrappers"].spec_for(name)
                starts = {v.name: v.start for v in spec.variables if v.kind == "Real"}
                _complete_model_description(produced, pkg_dir.name, archive, starts)
                produced.replace(target)
                built.append(target)
                if log:
                    log(f"built {target}")
        finally:
            sys.path[:] = saved_path
            scripts = tuple(f"pipo_{name.lower()}_" for name in names)
            for mod in [m for m in sys.modules if m.startswith((pkg_dir.name,) + scripts)]:
                del sys.modules[mod]
    return built


def ensure_built(out_dir=REPO_FMU_DIR, names=None, log=None) -> list:
    """Rebuild the FMUs in ``out_dir`` that are missing or older than their sources."""
    todo = stale_fmus(out_dir, names)
    if todo:
        build_fmus(out_dir, names=todo, log=log)
    return todo


def known_names() -> list:
    """Every FMU name ``build_fmus`` can make."""
    return [f"Plant{n}DOF" for n in range(1, MAX_DOFS + 1)] + list(FIXED_NAMES)

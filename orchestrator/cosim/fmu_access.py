"""The one place that talks to FMUs.

``open_fmu`` checks an FMU file and extracts it safely, once for every process, into the
cache folder (``extracted``; into a temporary folder of this process's own when the cache
is off or cannot be written); ``FmuInstance`` instantiates it (through the C API as
``fmi2`` declares it), checks the status of every call, and turns a failure into an
``FmuCallError`` naming the instance, the FMI function, the simulation time and the FMU's
own last logged message. After an Error or Fatal status an instance receives no further
call except ``fmi2FreeInstance``. Everything instantiated is freed by ``close``, and a
temporary folder removed (use ``with``). One FMU file opened twice in a process is one
extraction and one loaded library (two copies of a file at two paths are two), as in
other hosts.

The hot path (``set_inputs``, ``do_step``, ``get_outputs``) calls the FMU's C functions
directly with preallocated ctypes arrays; Integer, Enumeration and Boolean ports have their
own small path beside it, used only by instances that exchange such ports. An instance keeps
its FMI state (``state``: instantiated, initialising, initialised, terminated, failed, freed)
and refuses a call its state does not allow; outside step mode the hot path's function
pointers are replaced by a refusal, so the check costs the per-step calls nothing. An
``fmi2Discard`` from ``fmi2DoStep`` with ``fmi2GetBooleanStatus(fmi2Terminated)`` true is the
FMU's request to end the simulation (``EndRequested``), not a failure.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections import deque
from pathlib import Path, PurePosixPath

from . import extracted, fmi2, model_description
from .errors import EndRequested, FmuCallError, InputError

STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


_PENDING_INTERRUPT = [False]   # Ctrl-C / SIGTERM that arrived inside an FMU's Python code


def install_pythonfmu_guard() -> None:
    """Keep Python exceptions of pythonfmu FMUs from reaching pythonfmu's C++ side.

    An exception that escapes a pythonfmu callback is turned into fmi2Fatal by code that
    corrupts the interpreter's memory: the host then crashes later, in the garbage
    collector (seen about every other run). All pythonfmu FMUs in a process share one
    interpreter and the ``pythonfmu`` module this process imported first, so:

    - a hook on ``Fmi2Slave.__init_subclass__`` wraps the callbacks every slave class
      defines (ours or another tool's; a class defined before the hook, as pythonfmu's
      builder defines the one it builds, is wrapped when it is installed): an exception is logged at error level with its
      traceback and ``do_step`` returns False (fmi2Discard); the orchestrator then stops the
      run with that message and makes no further call to the instance except freeing it;
    - the getters and setters are wrapped the same way: the base class's, and those a
      slave class defines itself (this project's FMUs answer fmi2GetReal/fmi2SetReal from
      their own tables);
    - a KeyboardInterrupt (Ctrl-C, or SIGTERM, which the CLI turns into one) raised while an
      FMU's Python code runs is held and raised again in the host once the FMI call has
      returned (``FmuInstance``), so an interrupt never crosses the C++ side either.

    It changes a class for the whole process, so it is installed by an explicit call (the
    API and the command line make it before any FMU is opened), never on import. Idempotent.
    """
    try:
        import functools
        import traceback
        from pythonfmu import fmi2slave
        from pythonfmu.enums import Fmi2Status
    except ImportError:       # no pythonfmu here: no pythonfmu FMU can run either
        return
    base = fmi2slave.Fmi2Slave
    if getattr(base, "_pipo_guarded", False):
        return

    def log_error(self, name, exc):
        try:
            self.log(f"{type(self).__name__}.{name} raised {type(exc).__name__}: {exc}\n{traceback.format_exc()}",
                     Fmi2Status.error)
        except BaseException:
            pass

    def guard(name, fn):
        @functools.wraps(fn)
        def guarded(self, *args, **kwargs):
            try:
                return fn(self, *args, **kwargs)
            except KeyboardInterrupt:
                _PENDING_INTERRUPT[0] = True
                return True if name == "do_step" else None
            except BaseException as exc:   # never let it reach pythonfmu's C++ side
                log_error(self, name, exc)
                return False if name == "do_step" else None
        guarded._pipo_guard = True
        return guarded

    def guard_access(name, fn):
        @functools.wraps(fn)
        def guarded(self, vrs, *args):
            try:
                try:
                    return fn(self, vrs, *args)
                except KeyboardInterrupt:   # getters and setters are idempotent: finish the call
                    _PENDING_INTERRUPT[0] = True
                    return fn(self, vrs, *args)
            except BaseException as exc:
                log_error(self, name, exc)
                return [0] * len(vrs) if name.startswith("get") else None
        guarded._pipo_guard = True
        return guarded

    access = ("get_real", "get_integer", "get_boolean", "get_string",
              "set_real", "set_integer", "set_boolean", "set_string")
    for name in access:
        if hasattr(base, name):
            setattr(base, name, guard_access(name, getattr(base, name)))
    names = ("do_step", "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "terminate")
    previous = base.__dict__.get("__init_subclass__")

    def guard_class(cls):
        for name in names + access:
            fn = cls.__dict__.get(name)
            if fn is not None and not getattr(fn, "_pipo_guard", False):
                setattr(cls, name, (guard_access if name in access else guard)(name, fn))

    def __init_subclass__(cls, **kwargs):
        if previous is not None:
            previous.__func__(cls, **kwargs)
        else:
            super(base, cls).__init_subclass__(**kwargs)
        guard_class(cls)

    base.__init_subclass__ = classmethod(__init_subclass__)
    base._pipo_guarded = True
    found = list(base.__subclasses__())      # classes made before: by pythonfmu's builder, which imports
    while found:                             # the script it builds, a module an FMU shares with it
        cls = found.pop()
        guard_class(cls)
        found += cls.__subclasses__()


def clear_pending_interrupt() -> None:
    """Forget an interrupt held from an FMU's Python code (``install_pythonfmu_guard``) that
    no later call of its run raised (one during fmi2Terminate): a run starts without it."""
    _PENDING_INTERRUPT[0] = False


def _raise_pending_interrupt() -> None:
    if _PENDING_INTERRUPT[0]:
        _PENDING_INTERRUPT[0] = False
        raise KeyboardInterrupt



class _PythonFmuLibraries:
    """Release pythonfmu's interpreter state before a library is unloaded or the process exits.

    pythonfmu's export library (every pythonfmu FMU's binary) holds its interpreter state in a
    namespace-scope ``std::shared_ptr`` and also resets that pointer from an ELF destructor
    (its exported ``finalizePythonInterpreter``). At ``exit()`` the C++ static destructor,
    registered with ``__cxa_atexit``, frees the pointer's control block first; ``_dl_fini``
    then runs the ELF destructor, which writes into the freed block, and a later ``free()``
    aborts ("corrupted double-linked list", exit status 134). ``dlclose`` runs the two in the
    safe order, but the first pythonfmu library of a process is never unloaded (its unique
    libstdc++ symbols pin it), so it meets the exit path.

    The safe order, kept here: after the last ``fmi2FreeInstance`` of a library and before
    ``dlclose``, call ``finalizePythonInterpreter()`` while the pointer is still alive; at
    exit (a Python ``atexit`` handler, which runs before C's exit handlers) do the same for
    every library still holding instances. In a Python host the state is a thread that has
    already ended, so releasing it early costs nothing; a later instantiation makes a new one.
    """

    def __init__(self):
        self.live: dict = {}          # library path -> [open instances, ctypes function]
        atexit.register(self.release_all)

    def opened(self, path: str, dll) -> None:
        entry = self.live.get(path)
        if entry is None:
            release = getattr(dll, "finalizePythonInterpreter", None)
            if release is None:       # not pythonfmu's export library
                return
            release.restype, release.argtypes = None, []
            entry = self.live[path] = [0, release]
        entry[0] += 1

    def closing(self, path: str) -> None:
        """Called after fmi2FreeInstance, before dlclose."""
        entry = self.live.get(path)
        if entry is None:
            return
        entry[0] -= 1
        if entry[0] <= 0:
            del self.live[path]
            entry[1]()

    def release_all(self) -> None:
        for _, release in self.live.values():
            release()
        self.live.clear()


_PYTHONFMU_LIBRARIES = _PythonFmuLibraries()


def start_value(var):
    """A model variable's start value as a Python value (None when it has none)."""
    if var.start is None:
        return None
    if var.type == "Boolean":
        return str(var.start).lower() in ("true", "1")
    if var.type in ("Integer", "Enumeration"):
        return int(var.start)
    if var.type == "Real":
        return float(var.start)
    return var.start


_UNIT_SYMBOL = r"(?:k?g|[mkµu]?m|[mµun]?s|N|rad|deg|Hz|W|J|Pa|samples?)(?:\^-?\d)?"
# "(m)", "(N s/m)", "(1/s^2)", "(-)"
_UNIT_IN_TEXT = re.compile(rf"\((-|(?:1(?=/)|{_UNIT_SYMBOL})(?:[ */]{_UNIT_SYMBOL})*)\)")


def variable_unit(loaded, var) -> str:
    """A variable's unit: its declared ``unit`` (or its type's), else the first unit its
    description gives in parentheses, as "(m/s)" (how pythonfmu FMUs, which cannot declare
    units, state them, and this project's for a dimensionless "(-)"): SI symbols (and rad, deg, Hz, samples; "1" before a "/"; "-" for
    none) joined by spaces, "*" or "/", so that "(eq. 5)" is not one; "" when neither says,
    and for a String or Boolean variable whose description gives one (Excitation's ``file``,
    "CSV file of time (s), value rows", is no time)."""
    unit = getattr(var, "unit", None) or getattr(getattr(var, "declaredType", None), "unit", None)
    if unit:
        return str(unit)
    if getattr(var, "type", "Real") not in ("Real", "Integer"):     # a String's "(s)" is of what it names
        return ""
    match = _UNIT_IN_TEXT.search(var.description or "")
    return match.group(1).strip() if match else ""


def is_pythonfmu(unzip_dir) -> bool:
    """Whether an extracted FMU is a pythonfmu one (its ``resources/slavemodule.txt``)."""
    return os.path.isfile(os.path.join(unzip_dir, "resources", "slavemodule.txt"))


def resource_uri(unzip_dir) -> str:
    """fmi2Instantiate's ``fmuResourceLocation`` for an extracted FMU: the URI of its
    ``resources`` folder, percent-encoded (RFC 3986, as FMI 2.0 asks), except for a
    pythonfmu FMU, whose library takes what follows ``file://`` for the path as it is and
    crashes the host on a folder it does not find (a path with a non-ASCII letter, a '#' or
    a '%', encoded): it gets the path unencoded, which it reads right."""
    folder = os.path.join(os.path.abspath(unzip_dir), "resources")
    return "file://" + folder if is_pythonfmu(unzip_dir) else Path(folder).as_uri()


def parameter_value(loaded, params: dict, name: str):
    """A variable's value in a run: the scenario's (``params``), else the FMU's start value."""
    return params[name] if name in params else start_value(loaded.variables[name])


class LoadedFmu:
    """An FMU file, checked and extracted: ``path``, ``md`` (``model_description.ModelDescription``),
    ``variables`` (name -> ScalarVariable) and ``unzip_dir``, a folder of the cache's
    (``shared``: there for every process, ``extracted``) or of this process's own. ``close``
    removes a folder of its own."""

    def __init__(self, path: Path, md, unzip_dir: str, shared: bool = False):
        self.path, self.md, self.unzip_dir, self.shared = path, md, unzip_dir, shared
        self.variables = {v.name: v for v in md.modelVariables}
        self.model_identifier = md.coSimulation.modelIdentifier

    def close(self) -> None:
        if not self.shared:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)


def safe_extract(zf: zipfile.ZipFile, dest: str, where: str) -> None:
    root = os.path.realpath(dest)
    for info in zf.infolist():
        name = info.filename
        pure = PurePosixPath(name.replace("\\", "/"))
        target = os.path.realpath(os.path.join(root, *pure.parts))
        if pure.is_absolute() or ".." in pure.parts or (len(name) > 1 and name[1] == ":") or \
                os.path.commonpath([root, target]) != root:
            raise InputError(f"archive entry {name!r} would be written outside the extraction folder; refused", where)
    zf.extractall(root)


def _no_binary(path, names: set, binary: str, identifier: str) -> str:
    """Why an FMU has no binary to load here: none for this platform, or one there under
    another name than its modelIdentifier."""
    folder = f"binaries/{fmi2.PLATFORM}/"
    here = sorted(n[len(folder):] for n in names if n.startswith(folder) and n.endswith(fmi2.SUFFIX))
    if here:
        return (f"{str(path)!r}: {folder} holds {', '.join(here)}, not {identifier}{fmi2.SUFFIX} (the "
                f"modelIdentifier its modelDescription.xml names)")
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
    return f"{str(path)!r} has no binary for this platform ({binary}); it has: {', '.join(platforms) or 'none'}"


def _missing_hint(path: Path) -> str:
    """Where a missing FMU was looked for (a relative path: in full) and the closest .fmu file
    of that folder."""
    import difflib
    folder = path.parent
    said = f" (looked for {path.absolute()})" if not path.is_absolute() else ""
    try:
        here = sorted(p.name for p in folder.iterdir() if p.suffix.lower() == ".fmu") if folder.is_dir() else []
    except OSError:
        here = []
    near = difflib.get_close_matches(path.name, here, n=1, cutoff=0.6)
    return said + (f"; did you mean '{folder / near[0]}'?" if near else "")


def open_fmu(path, where: str | None = None) -> LoadedFmu:
    """Check and extract an FMU; raise InputError naming what is wrong with it."""
    path = Path(path)
    where = where or str(path)
    if not path.is_file():
        raise InputError(f"FMU file {str(path)!r} does not exist{_missing_hint(path)}", where)
    if not zipfile.is_zipfile(path):
        raise InputError(f"{str(path)!r} is not an FMU (not a zip archive)", where)
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "modelDescription.xml" not in names:
                raise InputError(f"{str(path)!r} has no modelDescription.xml", where)
            md = _description(path, zf.read("modelDescription.xml"), where)
            binary = f"binaries/{fmi2.PLATFORM}/{md.coSimulation.modelIdentifier}{fmi2.SUFFIX}"
            if binary not in names:
                raise InputError(_no_binary(path, names, binary, md.coSimulation.modelIdentifier), where)
            folder, shared = _extract(zf, path, binary, where)
    except zipfile.BadZipFile as exc:
        raise InputError(f"{str(path)!r} is a damaged zip archive ({exc})", where) from None
    return LoadedFmu(path, md, folder, shared)


def shared_extraction() -> bool:
    """Whether FMUs go to the cache folder: ``PIPO_COSIM_FMU_CACHE`` is not off (read at
    each opening)."""
    return os.environ.get("PIPO_COSIM_FMU_CACHE", "on").strip().lower() not in ("off", "0", "no", "false")


def _extract(zf: zipfile.ZipFile, path: Path, binary: str, where: str) -> tuple:
    """(folder, shared): the FMU extracted into the cache's folder (``extracted``: kept for
    every process) unless ``PIPO_COSIM_FMU_CACHE`` is off or the cache cannot be written,
    else into a temporary folder of this process's own (removed by ``close``)."""
    if shared_extraction():
        folder = extracted.extracted(path, "extracted-fmus", extracted.zip_key(path, zf), binary,
                                     lambda dest: safe_extract(zf, dest, where))
        if folder is not None:
            return str(folder), True
    unzip_dir = tempfile.mkdtemp(prefix="pipo_fmu_")
    try:
        safe_extract(zf, unzip_dir, where)
    except BaseException:
        shutil.rmtree(unzip_dir, ignore_errors=True)
        raise
    return unzip_dir, False


def _description(path: Path, raw: bytes, where: str):
    """The model description of the FMU at ``path`` (``raw``: its XML), FMI 2.0
    co-simulation, or the InputError saying why not."""
    try:   # version and kind first: their own messages
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise InputError(f"{str(path)!r} has a broken modelDescription.xml: {exc}", where) from None
    version = root.get("fmiVersion", "")
    if not version.startswith("2."):
        raise InputError(f"{str(path)!r} is FMI {version or '(no fmiVersion)'}; pipo-cosim runs FMI 2.0 "
                         "co-simulation FMUs", where)
    if root.find("CoSimulation") is None:
        raise InputError(f"{str(path)!r} does not support co-simulation (model exchange only)", where)
    try:
        return model_description.from_element(root)
    except model_description.ModelDescriptionError as exc:
        raise InputError(f"{str(path)!r} has a broken modelDescription.xml: {exc}", where) from None


class KeptFmu(LoadedFmu):
    """A ``LoadedFmu`` of ``FmuCache``: ``close`` keeps it extracted, ``remove`` removes it."""

    def close(self) -> None:
        pass

    def remove(self) -> None:
        LoadedFmu.close(self)


class FmuCache:
    """FMU files opened once per process and kept: ``open`` returns the same ``KeptFmu``
    for a file unchanged since (its resolved path, size and modification time), so a
    sweep's points, run one after another in a worker, open each FMU once and instantiate
    it from the same folder, as other hosts do; each hit touches a cache folder
    (``extracted.touch``), so that it counts as in use. A file that changed is opened
    again; a temporary folder of this process's own (the cache off) is removed then, and
    all of them at exit, a sweep worker's too (or by ``clear``)."""

    def __init__(self):
        self._kept: dict = {}           # resolved path -> (size, mtime, KeptFmu)
        self._at_exit = False

    def _remove_at_exit(self) -> None:
        """At the interpreter's exit, and at a forked multiprocessing worker's (which ends
        by ``os._exit`` after multiprocessing's finalizers, without the atexit handlers)."""
        if not self._at_exit:
            self._at_exit = True
            atexit.register(self.clear)
            from multiprocessing import util
            util.Finalize(self, self.clear, exitpriority=0)

    def open(self, path, where: str | None = None) -> LoadedFmu:
        self._remove_at_exit()
        try:
            resolved = str(Path(path).resolve())
            st = os.stat(resolved)
        except OSError:
            return open_fmu(path, where)            # the one clear line about the file
        stamp = (st.st_size, st.st_mtime_ns)
        entry = self._kept.get(resolved)
        if entry is not None and entry[:2] == stamp and os.path.isdir(entry[2].unzip_dir):
            if entry[2].shared:
                extracted.touch(Path(entry[2].unzip_dir))
            return entry[2]
        loaded = open_fmu(path, where)
        if entry is not None:
            entry[2].remove()
        kept = KeptFmu(loaded.path, loaded.md, loaded.unzip_dir, loaded.shared)
        self._kept[resolved] = stamp + (kept,)
        return kept

    def clear(self) -> None:
        for *_, kept in self._kept.values():
            kept.remove()
        self._kept.clear()


KEPT_FMUS = FmuCache()


# The life of an instance, as FMI 2.0's co-simulation state machine (section 4.2.4) allows
# calls: set-up, then initialisation mode, then step mode; a step the FMU ended with
# fmi2Discard and fmi2Terminated = true leaves it TERMINATED (fmi2Terminate, then free); an
# Error or Fatal status (or an fmi2Discard without the request to end) leaves it FAILED,
# where nothing but fmi2FreeInstance may be called.
CREATED, INSTANTIATED, INITIALISING, INITIALISED = "created", "instantiated", "initialising", "initialised"
TERMINATED, FAILED, FREED = "terminated", "failed", "freed"
_ALLOWED = {
    "fmi2SetupExperiment": {INSTANTIATED},
    "fmi2EnterInitializationMode": {INSTANTIATED},
    "fmi2ExitInitializationMode": {INITIALISING},
    "set": {INSTANTIATED, INITIALISING, INITIALISED},
    "get": {INITIALISING, INITIALISED},
    "step": {INITIALISED},
}
_TERMINATED_KIND = 3                 # fmi2StatusKind fmi2Terminated
_EXTRA_TYPES = {"Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}   # FMI functions


class FmuInstance:
    """One FMU instance. Every FMI call checks its status and the instance's ``state``
    (``_ALLOWED``); see the module docstring."""

    def __init__(self, name: str, loaded: LoadedFmu):
        self.name = name
        self.loaded = loaded
        self.messages: deque = deque(maxlen=50)
        self.n_logged = 0
        self.error_logged = False          # the FMU has logged at Error or Fatal level
        self.state = CREATED
        self.time: float | None = None
        self._fmu = None
        self._python_fmu = False
        self._callbacks = None
        self._c, self._cp, self._in_n, self._out_n = None, None, 0, 0
        self._t, self._h, self._true = ctypes.c_double(), ctypes.c_double(), ctypes.c_int(1)
        self._refuse_hot_path()

    @property
    def dead(self) -> bool:
        """No call but fmi2FreeInstance may be made (failed, or freed)."""
        return self.state in (FAILED, FREED)

    def _enter(self, state: str) -> None:
        self.state = state
        if state == INITIALISED:
            self._do_step, self._set_real, self._get_real = self._lib_do_step, self._lib_set_real, self._lib_get_real
        else:
            self._refuse_hot_path()

    def _refuse_hot_path(self) -> None:
        def refused(*_):
            return -1                     # _check turns it into the refusal naming the state
        self._do_step = self._set_real = self._get_real = refused

    def _refusal(self, function: str) -> FmuCallError:
        return FmuCallError(self.name, function, f"refused (the instance is {self.state})", self.time, self.messages)

    # -- lifecycle ---------------------------------------------------------------------
    def instantiate(self) -> None:
        if self.state != CREATED:
            raise self._refusal("fmi2Instantiate")
        loaded = self.loaded
        try:
            self._fmu = fmi2.open_library(fmi2.library_path(loaded.unzip_dir, loaded.model_identifier))
        except (OSError, LookupError) as exc:
            self.state = FREED
            raise FmuCallError(self.name, "fmi2Instantiate", f"not loaded: {exc}", None, self.messages) from None

        def logger(env, instance, status, category, message):
            text = message.decode("utf-8", "replace") if message else ""
            self.messages.append(f"[{STATUS.get(status, status)}] {text}")
            self.n_logged += 1
            if status >= 3:
                self.error_logged = True

        self._callbacks = fmi2.callbacks(logger)
        resources = resource_uri(loaded.unzip_dir)
        self._c = self._fmu.function("fmi2Instantiate")(        # kept at once: close() frees it
            self.name.encode("utf-8"), fmi2.fmi2CoSimulation, loaded.md.guid.encode("utf-8"),
            resources.encode("utf-8"), ctypes.byref(self._callbacks), 0, 1)
        if not self._c:
            self.state = FREED
            self._fmu.unload()
            self._fmu = None
            raise FmuCallError(self.name, "fmi2Instantiate", "NULL", None, self.messages)
        self.state = INSTANTIATED
        self._bind_hot_path()
        if self._python_fmu:
            _PYTHONFMU_LIBRARIES.opened(self._fmu.path, self._fmu.dll)

    def _bind_hot_path(self) -> None:
        """Function pointers for the per-step calls without per-call argument conversion
        (no ``argtypes``: every argument is a prebuilt ctypes object). For a pythonfmu FMU
        the call keeps the interpreter lock: such an FMU takes it on entry anyway, so
        releasing it first (what a plain CDLL call does) only costs a hand-over per call.
        They are used from fmi2ExitInitializationMode on (``_enter``)."""
        python_fmu = is_pythonfmu(self.loaded.unzip_dir)
        self._python_fmu = python_fmu
        loader = ctypes.PyDLL if python_fmu else ctypes.CDLL
        lib = self._lib = loader(self._fmu.path, handle=self._fmu.handle)
        self._lib_do_step, self._lib_set_real, self._lib_get_real = lib.fmi2DoStep, lib.fmi2SetReal, lib.fmi2GetReal
        for fn in (self._lib_do_step, self._lib_set_real, self._lib_get_real):
            fn.restype = ctypes.c_int
        self._cp = ctypes.c_void_p(self._c)

    def _check(self, function: str, status: int) -> None:
        """Raise for a status above Warning (-1: the call was refused in this state). An
        fmi2Discard from fmi2DoStep with fmi2Terminated true, from an FMU that logged no
        error, is its request to end the simulation: ``EndRequested``."""
        if status < 0:
            raise self._refusal(function)
        if status > 1:
            if status == 2 and function == "fmi2DoStep" and self._requests_end():
                self._enter(TERMINATED)
                raise EndRequested(self.name, self.time)
            self._enter(FAILED)
            raise FmuCallError(self.name, function, STATUS.get(status, str(status)), self.time, self.messages)

    def _requests_end(self) -> bool:
        """After fmi2Discard from fmi2DoStep: fmi2GetBooleanStatus(fmi2Terminated). An FMU
        that logged an error (pythonfmu answers true after any failed step) has failed."""
        if self.error_logged:
            return False
        value = ctypes.c_int(0)
        fn = getattr(self._lib, "fmi2GetBooleanStatus", None)
        if fn is None:
            return False
        fn.restype = ctypes.c_int
        status = fn(self._cp, ctypes.c_int(_TERMINATED_KIND), ctypes.byref(value))
        _raise_pending_interrupt()
        return status <= 1 and bool(value.value)

    def _call(self, function: str, *args, kind: str | None = None):
        """Call an FMI function allowed in this state (``kind``: its entry in ``_ALLOWED``,
        default the function itself); a non-OK status, or an error the FMU logged during
        the call (how pythonfmu FMUs report refused parameters), makes it fail."""
        if self.state not in _ALLOWED[kind or function]:
            raise self._refusal(function)
        before = self.n_logged
        status = self._fmu.function(function)(self._c, *args)
        _raise_pending_interrupt()
        self._check(function, status)
        new = min(self.n_logged - before, len(self.messages))
        logged = list(self.messages)[-new:] if new else []
        if any(m.startswith(("[Error]", "[Fatal]")) for m in logged):
            self._enter(FAILED)
            raise FmuCallError(self.name, function, "OK but logged an error", self.time, self.messages)

    def initialize(self, parameters: dict, start_time: float, stop_time: float) -> None:
        """Set parameters and start values, then run initialisation mode."""
        self._call("fmi2SetupExperiment", 0, ctypes.c_double(0.0), ctypes.c_double(start_time), 1,
                   ctypes.c_double(stop_time))
        for name, value in parameters.items():
            self.set_value(name, value)
        self._call("fmi2EnterInitializationMode")
        self.state = INITIALISING
        self._call("fmi2ExitInitializationMode")
        self._enter(INITIALISED)

    def set_value(self, name: str, value) -> None:
        """Set one variable by name (parameters, events); converts to its FMI type."""
        var = self.loaded.variables[name]
        vr = (ctypes.c_uint * 1)(var.valueReference)
        if var.type == "Real":
            self._call("fmi2SetReal", vr, 1, (ctypes.c_double * 1)(float(value)), kind="set")
        elif var.type in ("Integer", "Enumeration"):
            self._call("fmi2SetInteger", vr, 1, (ctypes.c_int * 1)(int(value)), kind="set")
        elif var.type == "Boolean":
            self._call("fmi2SetBoolean", vr, 1, (ctypes.c_int * 1)(1 if value else 0), kind="set")
        else:
            self._call("fmi2SetString", vr, 1, (ctypes.c_char_p * 1)(str(value).encode()), kind="set")

    # -- hot path: Real inputs and outputs through preallocated arrays ------------------
    def bind(self, inputs, outputs) -> None:
        """Fix the inputs and outputs exchanged every step (lists of names): Real ones
        first, then Integer and Enumeration, then Boolean ones (``port_order``). Real-only
        ports use the Real calls below; other ports add their own small path (``_bind_extra``)."""
        var = self.loaded.variables
        reals_in = [n for n in inputs if var[n].type == "Real"]
        reals_out = [n for n in outputs if var[n].type == "Real"]
        if port_order(self.loaded, inputs) != list(inputs) or port_order(self.loaded, outputs) != list(outputs):
            raise ValueError(f"{self.name}: ports must come Real first, then Integer, then Boolean")
        self._in_n = len(reals_in)
        self._in_vr = (ctypes.c_uint * max(1, len(reals_in)))(*[var[n].valueReference for n in reals_in])
        self._in_val = (ctypes.c_double * max(1, len(reals_in)))()
        self._out_n = len(reals_out)
        self._out_vr = (ctypes.c_uint * max(1, len(reals_out)))(*[var[n].valueReference for n in reals_out])
        self._out_val = (ctypes.c_double * max(1, len(reals_out)))()
        self._in_size, self._out_size = ctypes.c_size_t(self._in_n), ctypes.c_size_t(self._out_n)
        if len(reals_in) < len(inputs) or len(reals_out) < len(outputs):
            self._bind_extra(inputs[len(reals_in):], outputs[len(reals_out):])

    def set_inputs(self, values) -> None:
        if self._in_n:
            buf = self._in_val
            buf[:self._in_n] = values
            status = self._set_real(self._cp, self._in_vr, self._in_size, buf)
            if _PENDING_INTERRUPT[0]:
                _raise_pending_interrupt()
            if status:
                self._check("fmi2SetReal", status)

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        self._t.value = t
        self._h.value = h
        status = self._do_step(self._cp, self._t, self._h, self._true)
        if _PENDING_INTERRUPT[0]:
            _raise_pending_interrupt()
        if status:
            self._check("fmi2DoStep", status)

    def get_outputs(self) -> list:
        if not self._out_n:
            return []
        status = self._get_real(self._cp, self._out_vr, self._out_size, self._out_val)
        if _PENDING_INTERRUPT[0]:
            _raise_pending_interrupt()
        if status:
            self._check("fmi2GetReal", status)
        return self._out_val[: self._out_n]

    # -- Integer, Enumeration and Boolean ports: their own path, only where they exist ----
    def _bind_extra(self, inputs, outputs) -> None:
        """Groups of non-Real ports, one per FMI function (fmi2Set/GetInteger for Integer
        and Enumeration, fmi2Set/GetBoolean), each with prebuilt arrays; ``set_inputs`` and
        ``get_outputs`` of this instance become the mixed versions (Reals first)."""
        self._in_extra = self._groups(inputs, "Set")
        self._out_extra = self._groups(outputs, "Get")
        self.set_inputs, self.get_outputs = self._set_inputs_mixed, self._get_outputs_mixed

    def _groups(self, names, verb: str) -> list:
        """[(ctypes function, FMI name, vr array, size, buffer, count)] per FMI type, in order."""
        var, groups = self.loaded.variables, []
        for fmi_type in ("Integer", "Boolean"):
            picked = [n for n in names if _EXTRA_TYPES[var[n].type] == fmi_type]
            if picked:
                fn = getattr(self._lib, f"fmi2{verb}{fmi_type}")
                fn.restype = ctypes.c_int
                groups.append((fn, f"fmi2{verb}{fmi_type}", (ctypes.c_uint * len(picked))(
                    *[var[n].valueReference for n in picked]), ctypes.c_size_t(len(picked)),
                    (ctypes.c_int * len(picked))(), len(picked)))
        return groups

    def _set_inputs_mixed(self, values) -> None:
        if self.state != INITIALISED:
            raise self._refusal("fmi2SetInteger")
        FmuInstance.set_inputs(self, values[:self._in_n])
        a = self._in_n
        for fn, function, vr, size, buf, count in self._in_extra:
            buf[:] = [int(v) for v in values[a:a + count]]
            a += count
            status = fn(self._cp, vr, size, buf)
            _raise_pending_interrupt()
            if status:
                self._check(function, status)

    def _get_outputs_mixed(self) -> list:
        if self.state != INITIALISED:
            raise self._refusal("fmi2GetInteger")
        out = FmuInstance.get_outputs(self)
        for fn, function, vr, size, buf, count in self._out_extra:
            status = fn(self._cp, vr, size, buf)
            _raise_pending_interrupt()
            if status:
                self._check(function, status)
            out += buf[:count]
        return out

    def close(self) -> None:
        """Terminate (when initialised, or when the FMU asked to end) and free the
        instance; never raises."""
        lib, self._fmu = self._fmu, None
        if lib is None:
            return
        try:
            if self.state in (INITIALISED, TERMINATED):
                lib.function("fmi2Terminate")(self._c)
        except Exception:
            pass
        self._enter(FREED)
        try:
            if self._c:
                lib.function("fmi2FreeInstance")(self._c)
        except Exception:
            pass
        if self._python_fmu:
            _PYTHONFMU_LIBRARIES.closing(lib.path)
        try:
            lib.unload()
        except Exception:
            pass


_PORT_GROUP = {"Real": 0, "Integer": 1, "Enumeration": 1, "Boolean": 2}


def port_order(loaded: LoadedFmu, names) -> list:
    """Port names as ``bind`` takes them: Real first, then Integer and Enumeration, then
    Boolean, each group in the given order. String ports are never exchanged."""
    var = loaded.variables
    return sorted(names, key=lambda n: _PORT_GROUP[var[n].type])

"""The FMI 2.0 co-simulation C API as ctypes declares it, for ``fmu_access`` (the one
module that calls it): the standard's types (``fmi2TypesPlatform.h``), the callback
functions structure and the prototypes of the functions the master calls outside its hot
path (``fmi2FunctionTypes.h``), and the loading and unloading of an FMU's shared library.

``open_library`` loads ``binaries/<platform>/<modelIdentifier>.so`` with its folder as
the working directory during the load (as other hosts do, for libraries that resolve
files relative to it) and checks that the functions a co-simulation needs are there;
``callbacks`` builds the structure handed to ``fmi2Instantiate``, with the C library's
``calloc`` and ``free`` themselves as the memory functions.
"""
from __future__ import annotations

import ctypes
import os
import sys
from ctypes import CFUNCTYPE, POINTER, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p

fmi2Component = c_void_p
fmi2ComponentEnvironment = c_void_p
fmi2ValueReference = c_uint
fmi2Real = c_double
fmi2Integer = c_int
fmi2Boolean = c_int
fmi2String = c_char_p
fmi2Status = c_int
fmi2CoSimulation = 1                          # fmi2Type

fmi2CallbackLoggerTYPE = CFUNCTYPE(None, fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String)
fmi2CallbackAllocateMemoryTYPE = CFUNCTYPE(c_void_p, c_size_t, c_size_t)
fmi2CallbackFreeMemoryTYPE = CFUNCTYPE(None, c_void_p)
fmi2StepFinishedTYPE = CFUNCTYPE(None, fmi2ComponentEnvironment, fmi2Status)


class fmi2CallbackFunctions(ctypes.Structure):
    _fields_ = [("logger", fmi2CallbackLoggerTYPE), ("allocateMemory", fmi2CallbackAllocateMemoryTYPE),
                ("freeMemory", fmi2CallbackFreeMemoryTYPE), ("stepFinished", fmi2StepFinishedTYPE),
                ("componentEnvironment", fmi2ComponentEnvironment)]


_VR, _N = POINTER(fmi2ValueReference), c_size_t
PROTOTYPES = {       # name: (result, argument types); fmi2Instantiate returns the component (NULL: failed)
    "fmi2Instantiate": (fmi2Component, [fmi2String, c_int, fmi2String, fmi2String,
                                        POINTER(fmi2CallbackFunctions), fmi2Boolean, fmi2Boolean]),
    "fmi2FreeInstance": (None, [fmi2Component]),
    "fmi2SetupExperiment": (fmi2Status, [fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real]),
    "fmi2EnterInitializationMode": (fmi2Status, [fmi2Component]),
    "fmi2ExitInitializationMode": (fmi2Status, [fmi2Component]),
    "fmi2Terminate": (fmi2Status, [fmi2Component]),
    "fmi2SetReal": (fmi2Status, [fmi2Component, _VR, _N, POINTER(fmi2Real)]),
    "fmi2SetInteger": (fmi2Status, [fmi2Component, _VR, _N, POINTER(fmi2Integer)]),
    "fmi2SetBoolean": (fmi2Status, [fmi2Component, _VR, _N, POINTER(fmi2Boolean)]),
    "fmi2SetString": (fmi2Status, [fmi2Component, _VR, _N, POINTER(fmi2String)]),
    "fmi2GetReal": (fmi2Status, [fmi2Component, _VR, _N, POINTER(fmi2Real)]),
    "fmi2GetInteger": (fmi2Status, [fmi2Component, _VR, _N, POINTER(fmi2Integer)]),
    "fmi2GetBoolean": (fmi2Status, [fmi2Component, _VR, _N, POINTER(fmi2Boolean)]),
    "fmi2GetString": (fmi2Status, [fmi2Component, _VR, _N, POINTER(fmi2String)]),
    "fmi2DoStep": (fmi2Status, [fmi2Component, fmi2Real, fmi2Real, fmi2Boolean]),
}
# what every co-simulation FMU exports and a run calls (FMI 2.0, sections 2.1 and 4.2)
REQUIRED = ("fmi2Instantiate", "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
            "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2SetReal", "fmi2GetReal", "fmi2DoStep")

# FMI 2.0, section 2.1.7: binaries/<platform><bits>/<modelIdentifier><suffix>
_BITS = "64" if ctypes.sizeof(c_void_p) == 8 else "32"
PLATFORM = {"linux": "linux", "win32": "win", "darwin": "darwin"}.get(sys.platform, sys.platform) + _BITS
SUFFIX = {"linux": ".so", "win": ".dll", "darwin": ".dylib"}.get(PLATFORM[:-2], ".so")


def library_path(unzip_dir: str, model_identifier: str) -> str:
    return os.path.join(os.path.abspath(unzip_dir), "binaries", PLATFORM, model_identifier + SUFFIX)


class Library:
    """A loaded FMU library: ``dll`` (its functions, those of ``PROTOTYPES`` declared),
    ``path`` and ``handle``; ``unload`` closes it (after its last instance is freed)."""

    def __init__(self, path: str, dll):
        self.path, self.dll, self.handle = path, dll, dll._handle

    def function(self, name: str):
        """The declared function ``name`` of the library (AttributeError when it has none)."""
        return getattr(self.dll, name)

    def unload(self) -> None:
        _dlclose(self.handle)


def open_library(path: str) -> Library:
    """Load and declare the library at ``path``; OSError when it cannot be loaded,
    LookupError naming the required functions it lacks."""
    here = os.getcwd()
    os.chdir(os.path.dirname(path))
    try:
        dll = ctypes.CDLL(path)
    finally:
        os.chdir(here)
    missing = [name for name in REQUIRED if not hasattr(dll, name)]
    if missing:
        _dlclose(dll._handle)
        raise LookupError(f"{os.path.basename(path)} does not export {', '.join(missing)}")
    for name, (result, arguments) in PROTOTYPES.items():
        fn = getattr(dll, name, None)
        if fn is not None:
            fn.restype, fn.argtypes = result, arguments
    return Library(path, dll)


def _libc():
    """The C library's functions, and the one that unloads a library."""
    if sys.platform == "win32":
        libc, unload = ctypes.cdll.msvcrt, ctypes.windll.kernel32.FreeLibrary
    else:
        libc = ctypes.CDLL(None)          # the process's own symbols: the C library's among them
        unload = libc.dlclose
    unload.argtypes, unload.restype = [c_void_p], c_int
    return libc, unload


_LIBC, _dlclose = _libc()
_CALLOC = ctypes.cast(_LIBC.calloc, fmi2CallbackAllocateMemoryTYPE)
_FREE = ctypes.cast(_LIBC.free, fmi2CallbackFreeMemoryTYPE)


def callbacks(logger) -> fmi2CallbackFunctions:
    """The callback functions for ``fmi2Instantiate``: ``logger(env, instance, status,
    category, message)`` (keep the structure alive as long as the instance)."""
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = _CALLOC
    cb.freeMemory = _FREE
    return cb

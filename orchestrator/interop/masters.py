"""Other FMI masters running this project's FMUs: Ecos (its ``ecos`` C++ program), libcosim
(through ``libcosimpy``) and FMPy's SSP master, for cross-checks against the orchestrator
(``crosscheck``). Each ``run_*`` returns {"instance.variable": Series}.

- ``host_environment``: what a C/C++ host needs for pythonfmu FMUs on Linux: the process
  must already hold libpython's symbols, so ``LD_PRELOAD`` names this interpreter's
  ``libpython3.X.so`` (the FMU code imports only the standard library, so no PYTHONPATH).
- ``run_ecos``: ``ecos simulate --path X.ssp --stepSize H --stopTime T --parameterSet
  initialValues`` in a work folder; every column of the CSV it writes (``ecos_csv``: Real
  values printed with six decimals, a resolution of 5e-7 in each column's unit).
- ``run_libcosim_ssp``: libcosim's SSP loader (step sizes from ``osp:StepSizeHint``:
  decimation); ``run_libcosim_api``: the same system assembled call by call at one step
  size (libcosim's C API has no per-instance step size outside SSP and OSP files).
  libcosim counts time in integer nanoseconds.
- ``run_fmpy_ssp``: ``fmpy.ssp.simulation.simulate_ssp`` on the archive with the
  archive's own parameter file (``resources/initialValues.ssv``; FMPy does not read
  parameter sets written inline). FMPy's master has one step size h and is a Jacobi loop:
  every instance steps, then every connection is copied. It records the connectors after
  each step but labels the row with the step's *start* time; the row produced by step k
  (k = 0, 1, ...) holds the values at (k + 1) h, which is the time given here. Its
  connected inputs are 0 at the first step, whatever the producers' initial outputs.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import stat
import subprocess
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cosim.errors import InputError, SimulationError
from ..cosim.extracted import cache_root
from .ecos_csv import read_ecos_csv
from .master_names import DEFAULT_MASTER, MASTERS  # noqa: F401  (their one home)


@dataclass
class Series:
    """One signal as another master gave it: sample ``time`` (s), ``values``, the FMI
    ``type`` and the master's printing ``resolution`` (half a unit in the last digit it
    wrote; 0 for full precision)."""

    time: np.ndarray
    values: np.ndarray
    type: str = "Real"
    resolution: float = 0.0


def libpython_path() -> Path | None:
    """This interpreter's shared libpython (None for a static build)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and (Path(libdir) / name).is_file() and ".so" in name:
            return Path(libdir) / name
    return None


def host_environment(base=None) -> dict:
    """Environment for a C/C++ host loading pythonfmu FMUs: LD_PRELOAD of libpython."""
    env = dict(os.environ if base is None else base)
    lib = libpython_path()
    if lib is None:
        raise InputError("this Python has no shared libpython (built without --enable-shared): a C/C++ "
                         "host cannot load pythonfmu FMUs with it")
    env["LD_PRELOAD"] = f"{lib} {env['LD_PRELOAD']}" if env.get("LD_PRELOAD") else str(lib)
    return env


def ecos_binary() -> Path:
    """The ``ecos`` program inside the ecospy package, made executable (the wheel ships it
    without the execute bit); copied with its libraries to a cache folder if the package
    folder is read-only."""
    try:
        import ecospy
    except ImportError:
        raise InputError("Ecos is not installed: pip install ecospy (and apt-get install libtbb12)") from None
    folder = Path(ecospy.__file__).parent / "binaries"
    exe = folder / "ecos"
    if not exe.is_file():
        raise InputError(f"no ecos program in {folder}")
    if os.access(exe, os.X_OK):
        return exe
    try:
        for name in ("ecos", "proxyfmu"):
            p = folder / name
            if p.is_file():
                p.chmod(p.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        return exe
    except OSError:
        cache = cache_root() / "ecos"
        if cache.exists():
            shutil.rmtree(cache)
        shutil.copytree(folder, cache)
        for name in ("ecos", "proxyfmu"):
            p = cache / name
            if p.is_file():
                p.chmod(p.stat().st_mode | stat.S_IXUSR)
        return cache / "ecos"


def run_ecos(ssp: Path, step: float, stop: float, workdir: Path, timeout: float = 600) -> dict:
    """Run an SSP with the ``ecos`` program at base step ``step`` (s); every column it
    writes (see ``ecos_csv``)."""
    ssp, workdir = Path(ssp).resolve(), Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    n = stop / step
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        # ecos stops with SIGFPE when the stop time is not a whole number of steps
        raise InputError(f"ecos: stop time {stop} s is not a whole number of steps of {step} s")
    cmd = [str(ecos_binary()), "simulate", "--path", str(ssp), "--stepSize", repr(step), "--stopTime", repr(stop),
           "--parameterSet", "initialValues", "--noParallel", "--logLevel", "warn"]
    # ecos unpacks the archive into $TMPDIR/ecos_ssp_<uuid> and leaves it there: give it a
    # folder of its own, removed afterwards
    with tempfile.TemporaryDirectory(prefix="ecos-tmp-", dir=workdir) as tmp:
        env = dict(host_environment(), TMPDIR=tmp)
        proc = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True, timeout=timeout)
    (workdir / "ecos.log").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    csv_path = workdir / f"{ssp.stem}.csv"
    if proc.returncode != 0 or not csv_path.is_file():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [f"exit status {proc.returncode}"]
        raise SimulationError(f"ecos failed (exit status {proc.returncode}): {tail[0]} (log: {workdir / 'ecos.log'})")
    columns = read_ecos_csv(csv_path)
    # the printed time has few digits; the row's time is its iteration count of base steps
    time = columns.pop("iterations").values.astype(float) * step
    printed = columns.pop("time")
    if np.any(np.abs(printed.values - time) > printed.resolution + 1e-12 * np.abs(time)):
        raise SimulationError(f"ecos: the times in {csv_path} are not whole numbers of steps of {step} s")
    return {name: Series(time, c.values, c.type, c.resolution) for name, c in columns.items()}


def _libcosim():
    try:
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave
    except ImportError:
        raise InputError("libcosim is not installed: pip install libcosimpy") from None
    log_output_level(CosimLogLevel.WARNING)
    return CosimExecution, CosimLocalSlave, CosimObserver, CosimVariableType


NS = 1_000_000_000


def _observe(execution, observer_cls, vtype, signals, stop: float, step: float) -> dict:
    """Record ``signals`` with a time-series observer and run to ``stop`` (s); at most one
    sample per base ``step`` (s) is read back (the buffer for them is allocated whole)."""
    infos = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs, variables = {}, {}
    for sig in signals:
        inst, var = sig.split(".", 1)
        if inst not in variables:
            variables[inst] = {v.name.decode(): v.reference for v in execution.slave_variables(infos[inst])}
        refs[sig] = (infos[inst], variables[inst][var])
    samples = int(round(stop / step)) + 2
    # a buffer for every sample: libcosim's default time-series observer keeps the last 10 000
    obs = observer_cls.create_time_series(buffer_size=samples)
    execution.add_observer(obs)
    for idx, ref in refs.values():
        obs.start_time_series(idx, ref, vtype.REAL)
    if not execution.simulate_until(int(round(stop * NS))):
        raise SimulationError("libcosim: the simulation failed")
    out = {}
    for sig, (idx, ref) in refs.items():
        times, _, values = obs.time_series_real_samples(idx, ref, 0, samples)
        # an instance is sampled at its own steps
        out[sig] = Series(np.array(times, float) / NS, np.array(values, float))
    return out


def run_libcosim_ssp(ssp: Path, stop: float, signals, step: float) -> dict:
    """Run an SSP with libcosim's SSP loader to ``stop`` (s); the Real ``signals``
    ("instance.variable"), each at its instance's steps (``step``: the base step, s)."""
    execution_cls, _, observer_cls, vtype = _libcosim()
    execution = execution_cls.from_ssp_file(str(Path(ssp).resolve()))
    return _observe(execution, observer_cls, vtype, signals, stop, step)


def run_libcosim_api(system, step: float, stop: float, signals) -> dict:
    """The system assembled through libcosimpy's API (slaves, initial values, connections)
    at one step size for all instances."""
    execution_cls, slave_cls, observer_cls, vtype = _libcosim()
    step_ns = int(round(step * NS))
    if abs(step_ns - step * NS) > 1e-6 * step * NS:
        raise InputError(f"libcosim: step {step} s is not a whole number of nanoseconds")
    execution = execution_cls.from_step_size(step_ns)
    index = {}
    slaves = []
    for name in system.scn.instances:
        slave = slave_cls(fmu_path=str(Path(system.paths[name]).resolve()), instance_name=name)
        slaves.append(slave)                      # keep alive while the execution runs
        index[name] = execution.add_local_slave(slave)
    for name, inst in system.scn.instances.items():
        variables = system.loaded[name].variables
        for pname, value in inst.parameters.items():
            var = variables[pname]
            setter = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
                      "Boolean": execution.boolean_initial_value}.get(var.type, execution.string_initial_value)
            if not setter(index[name], var.valueReference, value):
                raise SimulationError(f"libcosim: cannot set {name}.{pname} = {value!r}")
    for c in system.scn.connections:
        (si, sv), (di, dv) = c.src.split(".", 1), c.dst.split(".", 1)
        if execution.connect_real_variables(index[si], system.loaded[si].variables[sv].valueReference,
                                            index[di], system.loaded[di].variables[dv].valueReference) != 0:
            raise SimulationError(f"libcosim: cannot connect {c.src} -> {c.dst}")
    out = _observe(execution, observer_cls, vtype, signals, stop, step)
    del slaves
    return out


@contextlib.contextmanager
def temporary_files_in(folder: Path):
    """Point ``tempfile`` at ``folder`` while the block runs (FMPy unpacks the archive and
    each FMU with ``tempfile.mkdtemp`` and leaves them behind when a run fails)."""
    folder.mkdir(parents=True, exist_ok=True)
    saved = tempfile.tempdir
    tempfile.tempdir = str(folder)
    try:
        yield
    finally:
        tempfile.tempdir = saved


def run_fmpy_ssp(ssp: Path, step: float, stop: float, workdir: Path) -> dict:
    """Run an SSP in FMPy's SSP master at one step ``step`` (s) with the archive's own
    parameter file; every connector it records (see the module docstring for its row labels).
    Its temporary files go to ``workdir``."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd, read_ssv
    ssp = str(Path(ssp).resolve())
    try:
        with temporary_files_in(Path(workdir) / "fmpy-tmp"):
            ssd = read_ssd(ssp, validate=True)
            sources = [b.source for b in ssd.system.parameterBindings if b.source]
            pset = read_ssv(ssp, resource=sources[0], validate=True) if sources else None
            rows = simulate_ssp(ssp, start_time=0.0, stop_time=stop, step_size=step, parameter_set=pset)
    except Exception as exc:          # FMPy raises bare exceptions
        raise SimulationError(f"fmpy-ssp failed: {type(exc).__name__}: {str(exc).splitlines()[0]}") from exc
    time = np.arange(1, len(rows) + 1) * step        # row k holds the values after step k
    names = [n for n in rows.dtype.names if n != "time"]
    kinds = {np.float64: "Real", np.int32: "Integer", np.bool_: "Boolean"}
    return {n: Series(time, np.asarray(rows[n], float), kinds.get(rows.dtype[n].type, "Real")) for n in names}

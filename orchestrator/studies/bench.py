"""``pipo-cosim bench``: what one co-simulation costs, beside other masters and the floor.

Cases (same FMUs, same step sizes; all in this process, interleaved, ``reps`` times each):

- ``orchestrator``: ``simulate`` without the reference, the theory or the fits (the
  master alone: ``cosim.run.run`` on a system opened with ``build=False``; the FMUs are built
  before the first case);
- ``floor``: the FMU calls of the schedule (set inputs, doStep, get outputs on every step,
  with the same bound variables) in a tight loop, with preallocated ctypes buffers and no
  master logic at all: what any master making every call pays;
- ``floor-same-calls``: the floor's loop making only the sets and gets the orchestrator
  makes (traced from a run: it sets inputs only when they changed and fetches outputs only
  when they are read, see ``algorithm``): the orchestrator's own floor;
- ``libcosim``: libcosimpy running the exported SSP (decimation from the step-size hints);
- ``ecos``: ecospy running the exported SSP in this process (its step-size hints;
  see the README on how Ecos 0.7.2 steps decimated instances);
- ``libcosim-1core``, ``ecos-1core``: the same with the process pinned to one core (both
  step instances from worker threads, which contend for the interpreter lock);
- ``reference``: the monolithic continuous closed loop (scipy DOP853), for scale.

Each measurement reports the median and the min-max of the wall time, simulated seconds per
wall second, microseconds per macro step (the smallest step) and per doStep. Scaling runs
cover floors 1, 3, 10, PIPO modes 1-4 and controller/plant step ratios 1, 10, 100.
"""
from __future__ import annotations

import json
import math
import os
import platform
import statistics
import tempfile
import time
from itertools import repeat
from pathlib import Path

import numpy as np

from components.build import ensure_built

from ..cosim import compiled_loop, native
from ..cosim.compiled_loop import calls_of
from ..cosim.run import initial_exchange, run as cosim_run, start_instances
from ..pipo.builtin import fmu_dir
from . import bench_targets, call_layer, end_to_end, fmu_cost
from .common import load_scenario, open_system as System
from ..pipo.reference import simulate_reference


class _NoCyclicGc:
    """The cyclic garbage collector paused, as in the orchestrator's loop (``api.simulate``)."""

    def __enter__(self):
        import gc
        self.was = gc.isenabled()
        gc.disable()

    def __exit__(self, *exc):
        import gc
        if self.was:
            gc.enable()


def _floor(scn, flags=None) -> float:
    """Wall time (s) of the bare FMU calls of the scenario's schedule: open the FMUs,
    instantiate and initialise them, then set inputs, doStep and get outputs in a tight loop
    (Jacobi order, every instance's outputs bound as in a run), and free them. With
    ``flags`` (``call_flags``), only the sets and gets the orchestrator made."""
    t_setup = time.perf_counter()
    with System(scn, build=False) as system:
        return _floor_loop(system, t_setup, flags)


def _floor_loop(system, t_setup, flags=None) -> float:
    nodes = system.nodes
    tps = system.tb.ticks_per_second
    stop = system.stop
    insts = _instances(system)
    try:
        # where each input comes from: (node, output position)
        sources = []
        for i, node in enumerate(nodes):
            src = [None] * len(node.inputs)
            for ln in system.links:
                if ln.dst == i:
                    src[ln.dst_pos] = (ln.src, ln.src_pos)
            sources.append(src)
        outs = [list(inst.get_outputs()) for inst in insts]
        base = min(n.step for n in nodes)
        sets, gets = flags if flags is not None else ([repeat(1)] * len(nodes), [repeat(1)] * len(nodes))
        plan = [(i, node.step, list(sources[i]), iter(sets[i]), iter(gets[i])) for i, node in enumerate(nodes)]
        with _NoCyclicGc():
            for tick in range(0, stop, base):
                for i, step, src, do_set, do_get in plan:
                    if tick % step:
                        continue
                    inst = insts[i]
                    if next(do_set):
                        inst.set_inputs([outs[a][b] for a, b in src])
                    inst.do_step(tick / tps, step / tps)
                    if next(do_get):
                        outs[i] = inst.get_outputs()
    finally:
        for inst in insts:
            inst.close()
    return time.perf_counter() - t_setup


def _floor_compiled(scn, tape) -> float:
    """Wall time (s) of ``_floor``'s set-up and then the traced calls (``replay_tape``) made
    from compiled code with nothing else (``_native.replay_calls``): the same-calls floor of
    the compiled loop."""
    t_setup = time.perf_counter()
    with System(scn, build=False) as system:
        insts = _instances(system)
        try:
            spec = [len(insts)]
            for inst in insts:
                spec += calls_of(inst) + [inst._in_n, inst._out_n]
                spec += list(inst._in_vr)[:inst._in_n] + list(inst._out_vr)[:inst._out_n]
            native._native.replay_calls(np.array(spec, dtype=np.int64), *tape)
        finally:
            for inst in insts:
                inst.close()
    return time.perf_counter() - t_setup


def replay_tape(trace) -> tuple:
    """The traced per-step calls as ``_native.replay_calls`` takes them: (kind, instance,
    index into the values) triples and the values (each set's inputs, each step's t and h)."""
    kinds = {"set_inputs": 0, "do_step": 1, "get_outputs": 2}
    ops, values = [], []
    for i, name, args in trace:
        if name not in kinds:
            raise ValueError(f"replay_tape: a traced {name} call cannot be replayed")
        ops += [kinds[name], i, len(values)]
        values += args[0] if name == "set_inputs" else list(args)
    return np.array(ops, dtype=np.int64), np.array(values, dtype=np.float64)


def call_flags(trace, n_nodes: int) -> tuple:
    """From a traced run: per instance and step, whether its inputs were set before the
    step and its outputs fetched after it (two lists of bytearrays)."""
    sets = [bytearray() for _ in range(n_nodes)]
    gets = [bytearray() for _ in range(n_nodes)]
    pending = [0] * n_nodes
    for i, name, _ in trace:
        if name == "set_inputs":
            pending[i] = 1
        elif name == "do_step":
            sets[i].append(pending[i])
            gets[i].append(0)
            pending[i] = 0
        elif name == "get_outputs" and gets[i]:
            gets[i][-1] = 1
    return sets, gets


class _Tracing:
    """An FMU instance that also writes down every per-step call made to it."""

    def __init__(self, i, inst, trace):
        self.i, self.inst, self.trace = i, inst, trace

    def set_inputs(self, values):
        self.trace.append((self.i, "set_inputs", (list(values),)))
        self.inst.set_inputs(values)

    def do_step(self, t, h):
        self.trace.append((self.i, "do_step", (t, h)))
        self.inst.do_step(t, h)

    def get_outputs(self):
        self.trace.append((self.i, "get_outputs", ()))
        return self.inst.get_outputs()

    def set_value(self, name, value):
        self.trace.append((self.i, "set_value", (name, value)))
        self.inst.set_value(name, value)


def _instances(system) -> list:
    """The system's FMU instances, started as a run starts them, in node order."""
    return list(start_instances(system).values())


def orchestrator_calls(scn) -> list:
    """The per-step FMU calls the orchestrator makes on ``scn``, in order:
    ``[(instance index, method, args)]`` (a traced run)."""
    from ..cosim.algorithm import Stepper
    trace: list = []
    with System(scn, build=False) as system:
        started = start_instances(system)
        insts = list(started.values())
        try:
            initial = initial_exchange(system, started)      # as a run starts (before the trace)
            for i, (node, inst) in enumerate(zip(system.nodes, insts)):
                node.slave = _Tracing(i, inst, trace)
                node.initial_outputs = initial[i]
            Stepper(system.nodes, system.links, system.stop, system.tb.ticks_per_second, system.gauss_seidel,
                    system.order, system.record, system.record_ticks, sink=lambda tick, values: None).run()
        finally:
            for inst in insts:
                inst.close()
    return trace


class _FmuClock:
    """Time spent inside the pythonfmu FMUs' own Python code (``do_step``, ``get_real``,
    ``set_real``), while in a ``with`` block: timing wrappers on the slave classes already
    loaded in this process (run the case once before), removed on exit. A wrapped call
    costs about 1 us more, so compare these runs with each other, not with the timed cases."""

    KINDS = ("do_step", "get_real", "set_real")

    def __init__(self):
        self.seconds = dict.fromkeys(self.KINDS, 0.0)
        self._saved = []

    def __enter__(self):
        try:
            from pythonfmu.fmi2slave import Fmi2Slave
        except ImportError:
            return self
        classes, todo = [], [Fmi2Slave]
        while todo:
            cls = todo.pop()
            classes.append(cls)
            todo.extend(cls.__subclasses__())
        for cls in classes:
            for kind in self.KINDS:
                fn = cls.__dict__.get(kind)
                if fn is not None:
                    self._saved.append((cls, kind, fn))
                    setattr(cls, kind, self._timed(fn, kind))
            own = cls.__dict__.get("wrap_own_step")     # this project's slaves: a model's own doStep, timed too
            if own is not None:
                self._saved.append((cls, "wrap_own_step", own))
                timed = self._timed
                cls.wrap_own_step = staticmethod(lambda step: timed(step, "do_step"))
        return self

    def _timed(self, fn, kind):
        seconds, clock = self.seconds, time.perf_counter

        def timed(*args):
            t0 = clock()
            try:
                return fn(*args)
            finally:
                seconds[kind] += clock() - t0
        return timed

    def __exit__(self, *exc):
        for cls, kind, fn in reversed(self._saved):
            setattr(cls, kind, fn)
        self._saved.clear()


def time_split(scn, flags, ssp: Path | None, base_step: float, stop: float, log=print) -> dict:
    """Where the time of one run goes (a profile, us per macro step): inside the FMUs' own
    Python code, and the rest (for the orchestrator: master plus FMI call layer, ctypes and
    pythonfmu's C++; for its call floor: the call layer alone; for Ecos on one core: Ecos's
    master and call layer)."""
    runners = {"orchestrator": lambda: _orchestrator(scn), "floor-same-calls": lambda: _floor(scn, flags)}
    if ssp is not None and _available("ecospy"):
        runners["ecos-1core"] = lambda: _one_core(_ecos, ssp, base_step, stop)
    macro = round(stop / base_step)
    out = {}
    for key, fn in runners.items():
        with _FmuClock() as clock:
            wall = fn()
        inside = sum(clock.seconds.values())
        out[key] = {"wall_us": wall / macro * 1e6, "fmu_python_us": inside / macro * 1e6,
                    "rest_us": (wall - inside) / macro * 1e6,
                    **{f"{k}_us": v / macro * 1e6 for k, v in clock.seconds.items()}}
    if log:
        log("    where the time goes (us per macro step): " + "; ".join(
            f"{k} {v['wall_us']:.1f} = FMU Python {v['fmu_python_us']:.1f} + rest {v['rest_us']:.1f}"
            for k, v in out.items()))
    return out


def _libcosim(ssp: Path, stop: float) -> float:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ssp))
    t0 = time.perf_counter()
    execution.simulate_until(int(round(stop * 1e9)))
    wall = time.perf_counter() - t0
    del execution
    return wall


def _ecos(ssp: Path, base_step: float, stop: float) -> float:
    from ecospy import EcosSimulation
    with EcosSimulation(step_size=base_step, ssp_path=str(ssp)) as sim:
        sim.init(parameter_set="initialValues")
        t0 = time.perf_counter()
        sim.step_until(stop)
        wall = time.perf_counter() - t0
        sim.terminate()
    return wall


def _one_core(fn, *args) -> float:
    """``fn`` with this process pinned to one core. Both masters step their instances from
    worker threads; with pythonfmu FMUs every call takes the interpreter lock, so on two
    cores the threads mostly wait for each other."""
    if not hasattr(os, "sched_setaffinity"):
        return fn(*args)
    cores = os.sched_getaffinity(0)

    def pin_all(mask):   # every thread: a master's pool may already exist from an earlier run
        for tid in os.listdir("/proc/self/task"):
            try:
                os.sched_setaffinity(int(tid), mask)
            except OSError:
                pass
    pin_all({min(cores)})
    try:
        return fn(*args)
    finally:
        pin_all(cores)


def _orchestrator(scn, compiled: bool = True) -> float:
    """Wall time (s) of a run, its loop compiled (``compiled_loop``) or in Python."""
    before, compiled_loop.ENABLED = compiled_loop.ENABLED, compiled
    try:
        t0 = time.perf_counter()
        with System(scn, build=False) as system:  # built once before: like the floors, no staleness check
            res = cosim_run(system)
        wall = time.perf_counter() - t0
    finally:
        compiled_loop.ENABLED = before
    if res.status != "complete":
        raise RuntimeError(res.error)
    return wall


def _reference(scn) -> float:
    with System(scn) as system:
        t = np.arange(0, float(scn.stop_time) + 1e-12, float(scn.output_interval))
        t0 = time.perf_counter()
        simulate_reference(scn, system.loaded, t)
        return time.perf_counter() - t0


def _stats(walls, stop, macro_steps, do_steps) -> dict:
    med = statistics.median(walls)
    return {"wall_s": med, "wall_min_s": min(walls), "wall_max_s": max(walls), "reps": len(walls),
            "sim_per_wall": stop / med, "us_per_macro_step": med / macro_steps * 1e6,
            "us_per_do_step": med / do_steps * 1e6 if do_steps else None}


def system_case(name: str, scenario: str, reps: int, stop: float, masters=True, log=print, profile=False,
                **overrides) -> dict:
    """Every master on one system; medians over ``reps`` interleaved repetitions. The SSP
    the other masters run is exported to a temporary folder, removed at the end."""
    from ..interop.ssp import export_ssp
    scn = load_scenario(scenario, stop_time=stop, algorithm="jacobi", **overrides)
    with tempfile.TemporaryDirectory(prefix="pipo-bench-") as tmp:
        ssp = Path(tmp) / f"{scn.name}.ssp"
        with System(scn) as system:
            steps = {n.name: n.step for n in system.nodes}
            stop_ticks = system.stop
            export_ssp(system, ssp)
            ticks_per_second = system.tb.ticks_per_second
        base = min(steps.values())
        macro = stop_ticks // base
        do_steps = sum(stop_ticks // s for s in steps.values())
        base_s = base / ticks_per_second
        trace = orchestrator_calls(scn)
        calls = {kind: sum(1 for _, n, _ in trace if n == kind) for kind in ("set_inputs", "do_step", "get_outputs")}
        flags = call_flags(trace, len(scn.instances))
        tape = replay_tape(trace) if native._native is not None else None
        del trace
        runners, missing = _runners(scn, flags, tape, ssp, base_s, stop, masters)
        walls = {k: [] for k in runners}
        for _ in range(reps):
            for key, fn in runners.items():        # interleaved: drift hits every case alike
                walls[key].append(fn())
        out = {"system": name, "scenario": scenario, "stop_time_s": stop,
               "steps_s": {k: v / ticks_per_second for k, v in steps.items()}, "macro_steps": macro,
               "do_steps": do_steps,
               "calls": {"floor": {"set_inputs": do_steps, "do_step": do_steps, "get_outputs": do_steps},
                         "orchestrator": calls}, "missing": missing}
        for key, w in walls.items():
            out[key] = _stats(w, stop, macro, do_steps if key != "reference" else None)
        if profile:
            out["time_split"] = time_split(scn, flags, ssp if masters else None, base_s, stop, log=log)
    _add_ratios(out)
    if log:
        _log_case(name, out, log)
    return out

def _runners(scn, flags, tape, ssp: Path, base_s: float, stop: float, masters: bool) -> tuple:
    """({case: a function that runs it once and returns its wall time, s}, {case: why it is
    absent}), in the order the cases are interleaved and reported."""
    runners = {"orchestrator": lambda: _orchestrator(scn)}
    if masters:
        runners["orchestrator-python"] = lambda: _orchestrator(scn, compiled=False)
    runners.update({"floor": lambda: _floor(scn),
                    "floor-same-calls": lambda: _floor(scn, flags)})
    missing = {}
    if tape is not None:
        runners["floor-same-calls-compiled"] = lambda: _floor_compiled(scn, tape)
    else:
        missing["floor-same-calls-compiled"] = "not built: the compiled helpers (a C compiler at install time)"
    runners["reference"] = lambda: _reference(scn)
    if masters:
        if _available("libcosimpy"):
            runners["libcosim"] = lambda: _libcosim(ssp, stop)
            runners["libcosim-1core"] = lambda: _one_core(_libcosim, ssp, stop)
        else:
            missing["libcosim"] = MISSING.format(module="libcosimpy")
        if _available("ecospy"):
            runners["ecos"] = lambda: _ecos(ssp, base_s, stop)
            runners["ecos-1core"] = lambda: _one_core(_ecos, ssp, base_s, stop)
        else:
            missing["ecos"] = MISSING.format(module="ecospy")
    return runners, missing


def _add_ratios(out: dict) -> None:
    """The orchestrator's wall time over each floor's and each other master's, into ``out``."""
    out["orchestrator_over_floor"] = out["orchestrator"]["wall_s"] / out["floor"]["wall_s"]
    out["orchestrator_over_floor_same_calls"] = out["orchestrator"]["wall_s"] / out["floor-same-calls"]["wall_s"]
    if "floor-same-calls-compiled" in out:
        out["orchestrator_over_floor_same_calls_compiled"] = \
            out["orchestrator"]["wall_s"] / out["floor-same-calls-compiled"]["wall_s"]
    if "orchestrator-python" in out:
        out["python_loop_over_floor_same_calls"] = \
            out["orchestrator-python"]["wall_s"] / out["floor-same-calls"]["wall_s"]
    for m in ("libcosim", "ecos", "libcosim-1core", "ecos-1core"):
        if m in out:
            out[f"orchestrator_over_{m}"] = out["orchestrator"]["wall_s"] / out[m]["wall_s"]


def _log_case(name: str, out: dict, log) -> None:
    log(f"  {name:<28} orchestrator {out['orchestrator']['wall_s']:.3f} s, floor {out['floor']['wall_s']:.3f} s "
        f"(x{out['orchestrator_over_floor']:.2f}), same calls {out['floor-same-calls']['wall_s']:.3f} s "
        f"(x{out['orchestrator_over_floor_same_calls']:.2f})"
        + "".join(f", {m} {out[m]['wall_s']:.3f} s" for m in ("libcosim", "ecos", "libcosim-1core", "ecos-1core")
                  if m in out))


MISSING = 'not installed: {module} (pip install -e ".[masters]")'


def _available(module: str) -> bool:
    try:
        __import__(module)
        return True
    except (ImportError, OSError):
        return False


def run_bench(out: Path, reps: int = 5, stop: float = 10.0, quick: bool = False, log=print) -> dict:
    """The whole benchmark; writes bench.json and bench.md into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if quick:
        reps, stop = min(reps, 2), min(stop, 1.0)
    machine = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "python": platform.python_version(), "platform": platform.platform()}
    log(f"pipo-cosim bench: {reps} repetitions, {stop:g} s simulated per run ({machine['cores']} cores)")
    report = {"machine": machine, "reps": reps, "stop_time_s": stop, "systems": [], "scaling": {}}
    systems = [("sdof-paper multi-rate", "sdof-paper", {}),
               ("mdof-paper multi-rate", "mdof-paper", {"steps": {"plant": 1e-4, "actuator": 1e-4}}),
               ("sdof-paper single-rate 1e-4", "sdof-paper", {"steps": {"controller": 1e-4}})]
    ensure_built(fmu_dir())
    log("time to answer:")
    report["end_to_end"] = end_to_end.run_cases(reps, stop if quick else None, log=log)
    write_reports(out, report)           # rewritten after every case: an interrupt keeps what was measured
    log("FMU calls against empty FMUs, and the call layer:")
    report["fmu_calls"] = fmu_cost.measure(_fmu_cases(), block=500 if quick else 5000, rounds=reps, log=log)
    report["call_layer"] = call_layer.measure(block=2000 if quick else 20000, rounds=reps, log=log)
    write_reports(out, report)
    for name, scenario, ov in systems:
        report["systems"].append(system_case(name, scenario, reps, stop, log=log, profile=True, **ov))
        write_reports(out, report)
    short = max(1.0, stop / 5)
    log("scaling:")
    few = reps                 # the scaling cases are short (a fifth of the run): as many repetitions
    groups = {"floors": [(f"{n} floor(s)", "mdof-paper" if n == 3 else "sdof-paper", _floors(n)) for n in (1, 3, 10)],
              "pipo_modes": [(f"{m} PIPO mode(s)", "mdof-paper", {"steps": {"plant": 1e-4, "actuator": 1e-4},
                                                                 "set": _modes(m)}) for m in (1, 2, 3, 4)],
              "step_ratio": [(f"controller/plant = {r}", "sdof-paper", {"steps": {"controller": r * 1e-4}})
                             for r in (1, 10, 100)]}
    for group, cases in groups.items():
        report["scaling"][group] = []
        for name, scenario, ov in cases:
            report["scaling"][group].append(system_case(name, scenario, few, short, masters=False, log=log, **ov))
            write_reports(out, report)
    report["sweep"] = sweep_throughput(points=4 if quick else 16, stop=min(stop, 5.0), reps=1 if quick else reps,
                                       log=log)
    write_reports(out, report)
    return report


def _fmu_cases() -> list:
    """``fmu_cost`` cases: every FMU of sdof-paper, sdof-servo and mdof-paper, bound as there."""
    cases, seen = [], set()
    for scenario in ("sdof-paper", "sdof-servo", "mdof-paper"):
        with System(load_scenario(scenario), build=False) as system:
            for case in fmu_cost.scenario_cases(system):
                if case[0] not in seen:
                    seen.add(case[0])
                    cases.append(case)
    return cases


def _floors(n: int) -> dict:
    if n == 1:
        return {}
    if n == 3:
        return {"steps": {"plant": 1e-4, "actuator": 1e-4}}
    # a 10-floor chain: the mdof-paper controller on Plant10DOF (defaults m = 1, k = 100, c = 0.1)
    return {"instance_keys": {"plant": {"fmu": "Plant10DOF"}}}


def _modes(m: int) -> dict:
    out = {}
    for i in range(1, 5):
        out[f"controller.omega{i}"] = f"mode:{min(i, 3)}" if i <= m else 0.0
        out[f"controller.g{i}"] = 0.1 / m if i <= m else 0.0
    return out


def sweep_throughput(points: int, stop: float, reps: int = 3, log=print) -> dict:
    """Runs per minute of one sweep with 1 and with 2 worker processes, interleaved,
    ``reps`` times each (medians, and min-max). A run of the 1-worker sweep happens in this
    process; the 2-worker sweep spawns its workers, so their start-up is counted."""
    from .sweep import SweepSpec, parse_axis, run_sweep
    gains = ",".join(f"{0.05 + 0.3 * i / max(1, points - 1):.4f}" for i in range(points))
    out = {"points": points, "stop_time_s": stop, "reps": reps}
    walls = {1: [], 2: []}
    for _ in range(reps):
        for workers in (1, 2):
            spec = SweepSpec("sdof-paper", [parse_axis("controller.g1", gains, "g1")], str(stop))
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                run_sweep(spec, Path(tmp), workers=workers, log=None)
                walls[workers].append(time.perf_counter() - t0)
    for workers, w in walls.items():
        med = statistics.median(w)
        out[f"workers_{workers}"] = {"wall_s": med, "wall_min_s": min(w), "wall_max_s": max(w),
                                     "runs_per_minute": points / med * 60}
    out["speedup"] = out["workers_1"]["wall_s"] / out["workers_2"]["wall_s"]
    if log:
        log(f"  sweep of {points} runs: {out['workers_1']['runs_per_minute']:.1f} runs/min with 1 worker, "
            f"{out['workers_2']['runs_per_minute']:.1f} with 2 (x{out['speedup']:.2f})")
    return out


def _fmt(v, f=".3f"):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, f)


def write_reports(out: Path, report: dict) -> None:
    """bench.json and bench.md from the report so far (called after every case)."""
    (out / "bench.json").write_text(json.dumps(report, indent=2))
    m = report["machine"]
    lines = ["# pipo-cosim bench", "",
             f"{m['cpu']}, {m['cores']} cores, Python {m['python']}; {report['reps']} interleaved repetitions, "
             f"{report['stop_time_s']:g} s simulated; medians (min-max).", ""]
    lines += bench_targets.markdown(report)
    if report.get("end_to_end"):
        lines += end_to_end.markdown(report["end_to_end"])
    if report.get("fmu_calls"):
        lines += fmu_cost.markdown(report["fmu_calls"])
    if "call_layer" in report:
        lines += call_layer.markdown(report["call_layer"])
    lines += _masters_table(report["systems"]) + _split_tables(report["systems"]) + _scaling_table(report["scaling"])
    sw = report.get("sweep")
    if sw is None:
        lines += ["", "(sweep throughput: not measured yet)", ""]
    else:
        lines += ["", f"Sweep of {sw['points']} runs of {sw['stop_time_s']:g} s ({sw.get('reps', 1)} interleaved "
                  f"repetitions, medians): {sw['workers_1']['runs_per_minute']:.1f} runs/min with 1 worker, "
                  f"{sw['workers_2']['runs_per_minute']:.1f} with 2 (speed-up {sw['speedup']:.2f}).", ""]
    (out / "bench.md").write_text("\n".join(lines))


def _masters_table(systems: list) -> list:
    """Every master's wall time on each system, and a row for each one not installed."""
    lines = ["", "| system | master | wall (s) | sim s / wall s | us / macro step | us / doStep | x orchestrator |",
             "|---|---|---|---|---|---|---|"]
    for s in systems:
        orch = s["orchestrator"]["wall_s"]
        for key in ("orchestrator", "orchestrator-python", "floor", "floor-same-calls", "floor-same-calls-compiled",
                    "libcosim", "libcosim-1core", "ecos", "ecos-1core", "reference"):
            r = s.get(key)
            if r is None:
                continue
            lines.append(f"| {s['system']} | {key} | {r['wall_s']:.3f} ({r['wall_min_s']:.3f}-{r['wall_max_s']:.3f}) | "
                         f"{r['sim_per_wall']:.2f} | {r['us_per_macro_step']:.1f} | {_fmt(r['us_per_do_step'], '.1f')} | "
                         f"{r['wall_s'] / orch:.2f} |")
        for key, why in (s.get("missing") or {}).items():
            lines.append(f"| {s['system']} | {key} | {why} | - | - | - | - |")
    return lines


def _split_tables(systems: list) -> list:
    """The hooked runs' split of each master's time, and the calls each made."""
    split = [s for s in systems if "time_split" in s]
    if not split:
        return []
    lines = ["", "Where the time goes (one run each with timing hooks on the FMUs' Python callbacks; a "
             "hooked call costs about 1 us more, so compare these rows with each other), us per macro step:", "",
             "| system | run | total | FMU Python: doStep | getReal | setReal | rest (master and call layer) |",
             "|---|---|---|---|---|---|---|"]
    for s in split:
        for key, v in s["time_split"].items():
            lines.append(f"| {s['system']} | {key} | {v['wall_us']:.1f} | {v['do_step_us']:.1f} | "
                         f"{v['get_real_us']:.1f} | {v['set_real_us']:.1f} | {v['rest_us']:.1f} |")
    lines += ["", "| system | calls | fmi2SetReal | fmi2DoStep | fmi2GetReal |", "|---|---|---|---|---|"]
    for s in split:
        for who, c in s["calls"].items():
            lines.append(f"| {s['system']} | {who} | {c['set_inputs']} | {c['do_step']} | {c['get_outputs']} |")
    return lines


def _scaling_table(scaling: dict) -> list:
    """The orchestrator against its floors as floors, PIPO modes and the step ratio grow."""
    lines = ["", "| scaling | case | orchestrator us / macro step | floor us / macro step | same-calls floor us / macro "
             "step | compiled same-calls floor us / macro step | orchestrator / floor | orchestrator / same-calls floor "
             "| orchestrator / compiled same-calls floor |", "|---|---|---|---|---|---|---|---|---|"]
    for group, cases in scaling.items():
        for s in cases:
            compiled = s.get("floor-same-calls-compiled")
            lines.append(f"| {group} | {s['system']} | {s['orchestrator']['us_per_macro_step']:.1f} | "
                         f"{s['floor']['us_per_macro_step']:.1f} | {s['floor-same-calls']['us_per_macro_step']:.1f} | "
                         f"{_fmt(compiled and compiled['us_per_macro_step'], '.1f')} | "
                         f"{s['orchestrator_over_floor']:.2f} | {s['orchestrator_over_floor_same_calls']:.2f} | "
                         f"{_fmt(s.get('orchestrator_over_floor_same_calls_compiled'), '.2f')} |")
    return lines

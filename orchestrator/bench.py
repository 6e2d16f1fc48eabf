"""``pipo-cosim bench``: what one co-simulation costs, beside other masters and the floor.

Cases (same FMUs, same step sizes; all in this process, interleaved, ``reps`` times each):

- ``orchestrator``: ``simulate`` without the reference, the theory or the fits (the
  master alone: ``api.simulate(..., analysis=False)``);
- ``floor``: the FMU calls of the schedule (set inputs, doStep, get outputs on every step,
  with the same bound variables) in a tight loop, with preallocated ctypes buffers and no
  master logic at all: what any master making every call pays;
- ``floor-same-calls``: exactly the calls the orchestrator makes (traced from a run: it sets
  inputs only when they changed and fetches outputs only when they are read, see
  ``algorithm``), replayed in a tight loop on fresh instances: the orchestrator's own floor;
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
from pathlib import Path

import numpy as np

from .api import System, load_scenario, simulate
from .fmu_access import FmuInstance
from .reference import simulate_reference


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


def _floor(scn) -> float:
    """Wall time (s) of the bare FMU calls of the scenario's schedule: open the FMUs,
    instantiate and initialise them, then set inputs, doStep and get outputs in a tight loop
    (Jacobi order, every instance's outputs bound as in a run), and free them."""
    t_setup = time.perf_counter()
    with System(scn, build=False) as system:
        return _floor_loop(system, t_setup)


def _floor_loop(system, t_setup) -> float:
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
        plan = [(i, node.step, [s for s in sources[i]]) for i, node in enumerate(nodes)]
        with _NoCyclicGc():
            for tick in range(0, stop, base):
                for i, step, src in plan:
                    if tick % step:
                        continue
                    inst = insts[i]
                    inst.set_inputs([outs[a][b] for a, b in src])
                    inst.do_step(tick / tps, step / tps)
                    outs[i] = inst.get_outputs()
    finally:
        for inst in insts:
            inst.close()
    return time.perf_counter() - t_setup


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


def _instances(system):
    insts = []
    for node in system.nodes:
        inst = FmuInstance(node.name, system.loaded[node.name])
        inst.instantiate()
        inst.initialize(system.scn.instances[node.name].parameters, 0.0, system.stop / system.tb.ticks_per_second)
        inst.bind(node.inputs, node.outputs)
        insts.append(inst)
    return insts


def orchestrator_calls(scn) -> list:
    """The per-step FMU calls the orchestrator makes on ``scn``, in order:
    ``[(instance index, method, args)]`` (a traced run)."""
    from .algorithm import Stepper
    trace: list = []
    with System(scn, build=False) as system:
        insts = _instances(system)
        try:
            for i, (node, inst) in enumerate(zip(system.nodes, insts)):
                node.slave = _Tracing(i, inst, trace)
                node.initial_outputs = list(inst.get_outputs())
            Stepper(system.nodes, system.links, system.stop, system.tb.ticks_per_second, system.gauss_seidel,
                    system.order, system.record, system.record_ticks, sink=lambda tick, values: None).run()
        finally:
            for inst in insts:
                inst.close()
    return trace


def _floor_same_calls(scn, trace) -> float:
    """Wall time (s) of exactly the orchestrator's own FMU calls (``trace``) replayed in a
    tight loop on fresh instances: open, instantiate, initialise, the calls, free."""
    t_setup = time.perf_counter()
    with System(scn, build=False) as system:
        insts = _instances(system)
        try:
            t_bind = time.perf_counter()        # binding the trace to the instances is not counted
            with _NoCyclicGc():
                calls = [(getattr(insts[i], name), args) for i, name, args in trace]
                t_calls = time.perf_counter()
                for fn, args in calls:
                    fn(*args)
        finally:
            for inst in insts:
                inst.close()
    return time.perf_counter() - t_setup - (t_calls - t_bind)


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


def _orchestrator(scn) -> float:
    t0 = time.perf_counter()
    res = simulate(scn, analysis=False)
    wall = time.perf_counter() - t0
    if not res.complete:
        raise RuntimeError(res.summary["error"])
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


def system_case(name: str, scenario: str, reps: int, stop: float, masters=True, log=print, **overrides) -> dict:
    """Every master on one system; medians over ``reps`` interleaved repetitions."""
    from .ssp import export_ssp
    scn = load_scenario(scenario, stop_time=stop, algorithm="jacobi", **overrides)
    with System(scn) as system:
        steps = {n.name: n.step for n in system.nodes}
        stop_ticks = system.stop
        base = min(steps.values())
        macro = stop_ticks // base
        do_steps = sum(stop_ticks // s for s in steps.values())
        tmp = Path(tempfile.mkdtemp(prefix="pipo-bench-"))
        ssp = tmp / f"{scn.name}.ssp"
        export_ssp(system, ssp)
        base_s = base / system.tb.ticks_per_second
    trace = orchestrator_calls(scn)
    calls = {name: sum(1 for _, n, _ in trace if n == name) for name in ("set_inputs", "do_step", "get_outputs")}
    runners = {"orchestrator": lambda: _orchestrator(scn),
               "floor": lambda: _floor(scn),
               "floor-same-calls": lambda: _floor_same_calls(scn, trace),
               "reference": lambda: _reference(scn)}
    if masters:
        if _available("libcosimpy"):
            runners["libcosim"] = lambda: _libcosim(ssp, stop)
            runners["libcosim-1core"] = lambda: _one_core(_libcosim, ssp, stop)
        if _available("ecospy"):
            runners["ecos"] = lambda: _ecos(ssp, base_s, stop)
            runners["ecos-1core"] = lambda: _one_core(_ecos, ssp, base_s, stop)
    walls = {k: [] for k in runners}
    for _ in range(reps):
        for key, fn in runners.items():        # interleaved: drift hits every case alike
            walls[key].append(fn())
    out = {"system": name, "scenario": scenario, "stop_time_s": stop,
           "steps_s": {k: v / (base / base_s) for k, v in steps.items()}, "macro_steps": macro, "do_steps": do_steps,
           "calls": {"floor": {"set_inputs": do_steps, "do_step": do_steps, "get_outputs": do_steps},
                     "orchestrator": calls}}
    for key, w in walls.items():
        out[key] = _stats(w, stop, macro, do_steps if key != "reference" else None)
    out["orchestrator_over_floor"] = out["orchestrator"]["wall_s"] / out["floor"]["wall_s"]
    out["orchestrator_over_floor_same_calls"] = out["orchestrator"]["wall_s"] / out["floor-same-calls"]["wall_s"]
    for m in ("libcosim", "ecos", "libcosim-1core", "ecos-1core"):
        if m in out:
            out[f"orchestrator_over_{m}"] = out["orchestrator"]["wall_s"] / out[m]["wall_s"]
    if log:
        log(f"  {name:<28} orchestrator {out['orchestrator']['wall_s']:.3f} s, floor {out['floor']['wall_s']:.3f} s "
            f"(x{out['orchestrator_over_floor']:.2f}), same calls {out['floor-same-calls']['wall_s']:.3f} s "
            f"(x{out['orchestrator_over_floor_same_calls']:.2f})"
            + "".join(f", {m} {out[m]['wall_s']:.3f} s" for m in ("libcosim", "ecos", "libcosim-1core", "ecos-1core")
                      if m in out))
    return out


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
    report["systems"].append(system_case("sdof-paper multi-rate", "sdof-paper", reps, stop, log=log))
    report["systems"].append(system_case("mdof-paper multi-rate", "mdof-paper", reps, stop, log=log,
                                         steps={"plant": 1e-4, "actuator": 1e-4}))
    report["systems"].append(system_case("sdof-paper single-rate 1e-4", "sdof-paper", reps, stop, log=log,
                                         steps={"controller": 1e-4}))
    short = max(1.0, stop / 5)
    log("scaling:")
    scaling = report["scaling"]
    scaling["floors"] = [system_case(f"{n} floor(s)", "mdof-paper" if n == 3 else "sdof-paper", max(2, reps // 2), short,
                                     masters=False, log=log, **_floors(n)) for n in (1, 3, 10)]
    scaling["pipo_modes"] = [system_case(f"{m} PIPO mode(s)", "mdof-paper", max(2, reps // 2), short, masters=False,
                                         log=log, steps={"plant": 1e-4, "actuator": 1e-4}, set=_modes(m))
                             for m in (1, 2, 3, 4)]
    scaling["step_ratio"] = [system_case(f"controller/plant = {r}", "sdof-paper", max(2, reps // 2), short,
                                         masters=False, log=log, steps={"controller": r * 1e-4})
                             for r in (1, 10, 100)]
    report["sweep"] = sweep_throughput(points=4 if quick else 16, stop=min(stop, 5.0), reps=1 if quick else reps,
                                       log=log)
    write_reports(out, report)
    return report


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
    (out / "bench.json").write_text(json.dumps(report, indent=2))
    m = report["machine"]
    lines = [f"# pipo-cosim bench", "",
             f"{m['cpu']}, {m['cores']} cores, Python {m['python']}; {report['reps']} interleaved repetitions, "
             f"{report['stop_time_s']:g} s simulated; medians (min-max).", "",
             "| system | master | wall (s) | sim s / wall s | us / macro step | us / doStep | x orchestrator |",
             "|---|---|---|---|---|---|---|"]
    for s in report["systems"]:
        orch = s["orchestrator"]["wall_s"]
        for key in ("orchestrator", "floor", "floor-same-calls", "libcosim", "libcosim-1core", "ecos", "ecos-1core",
                    "reference"):
            if key not in s:
                continue
            r = s[key]
            lines.append(f"| {s['system']} | {key} | {r['wall_s']:.3f} ({r['wall_min_s']:.3f}-{r['wall_max_s']:.3f}) | "
                         f"{r['sim_per_wall']:.2f} | {r['us_per_macro_step']:.1f} | {_fmt(r['us_per_do_step'], '.1f')} | "
                         f"{r['wall_s'] / orch:.2f} |")
    lines += ["", "| scaling | case | orchestrator us / macro step | floor us / macro step | orchestrator / floor |",
              "|---|---|---|---|---|"]
    for group, cases in report["scaling"].items():
        for s in cases:
            lines.append(f"| {group} | {s['system']} | {s['orchestrator']['us_per_macro_step']:.1f} | "
                         f"{s['floor']['us_per_macro_step']:.1f} | {s['orchestrator_over_floor']:.2f} |")
    sw = report["sweep"]
    lines += ["", f"Sweep of {sw['points']} runs of {sw['stop_time_s']:g} s ({sw.get('reps', 1)} interleaved repetitions, "
              f"medians): {sw['workers_1']['runs_per_minute']:.1f} runs/min with 1 worker, "
              f"{sw['workers_2']['runs_per_minute']:.1f} with 2 (speed-up {sw['speedup']:.2f}).", ""]
    (out / "bench.md").write_text("\n".join(lines))

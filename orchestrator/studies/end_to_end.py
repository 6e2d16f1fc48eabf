"""Time to answer: the ``run`` command as a user types it, and one sweep point, split into
phases (a benchmark; it prints figures, it is no test).

- ``run_case``: ``pipo-cosim run SCENARIO --out DIR`` in a new process, timed from outside
  (interpreter start-up, imports, files written, exit: what the user waits for), with
  the phases the command records in ``summary.json["timing"]`` (``cosim.timing``).
- ``sweep_point_case``: one point of a sweep as a sweep worker runs it
  (``sweep_exec.run_point``, in this process, FMUs built), with the same phases recorded
  around it.
- ``loop_alone_case``: the least a ``run`` of the scenario can take in a new process: the
  interpreter, the imports ``run`` makes before its loop (the api), the scenario read and
  its FMUs opened, the same stepping loop, and the process's end at once: no theory,
  analysis, files or plot. Its ratio to the loop is the floor under ``run``'s.
- ``fmus_start_case``: the least any master in Python pays for these FMUs, with no master
  at all: a new process that imports only the master's FMU layer (``cosim.fmu_access``,
  the standard library's ctypes; no numpy), opens the scenario's FMUs, instantiates and
  initialises each (its own Python starting: pythonfmu and the model's modules), frees
  them and ends at once. Added to the run's loop (the loop alone's, same repetition), it
  is the floor of every Python host of these FMUs, below ``loop_alone_case``'s.
- ``foreign_scenario``: a scenario of one FMU that is not this project's: Dahlquist's test
  equation (``tests/data/Dahlquist.py``, a plain pythonfmu script) built with pythonfmu,
  stepped at 0.1 ms for 10 s with nothing connected, so the study adds nothing to the run.

``run_cases`` byte-compiles the project first (``compile_bytecode``), then interleaves the
cases over ``reps`` repetitions and reports medians: the whole command, each phase, and
the command over its stepping loop (``loop_s``).
"""
from __future__ import annotations

import functools
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..cosim.timing import PHASES, Phases

FOREIGN_SOURCE = Path(__file__).resolve().parents[2] / "tests" / "data" / "Dahlquist.py"

FOREIGN_TOML = """description = "A lone FMU of another tool: Dahlquist's test equation x' = k x (tests/data/Dahlquist.py)"

[simulation]
stop_time = {stop}
output_interval = 1e-3

[instances.dahlquist]
fmu = "Dahlquist.fmu"
step_size = 1e-4
parameters = {{ k = -0.5, x0 = 1.0 }}
"""


def foreign_scenario(out_dir: Path, stop: float = 10.0) -> Path | None:
    """The lone foreign FMU's scenario file in ``out_dir`` (None without the test data)."""
    if not FOREIGN_SOURCE.is_file():
        return None
    from pythonfmu import FmuBuilder
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    FmuBuilder.build_FMU(FOREIGN_SOURCE, dest=out_dir)
    path = out_dir / "dahlquist.toml"
    path.write_text(FOREIGN_TOML.format(stop=stop))
    return path


def compile_bytecode() -> None:
    """Byte-compile the project's packages, as an install or a first import does by
    default: a machine that sets ``PYTHONDONTWRITEBYTECODE`` (this one does) would
    otherwise compile every module of the orchestrator again in every command timed."""
    import compileall
    root = Path(__file__).resolve().parents[2]
    for package in ("orchestrator", "components"):
        compileall.compile_dir(str(root / package), quiet=1)


def command() -> list:
    """``pipo-cosim`` as installed beside this interpreter, else ``python -m orchestrator.cli``."""
    script = Path(sys.executable).with_name("pipo-cosim")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "orchestrator.cli"]


def run_case(scenario: str, out: Path, extra=()) -> dict:
    """One ``pipo-cosim run``: {"command_s", "loop_s", "timing": {...}} or {"error": ...}."""
    shutil.rmtree(out, ignore_errors=True)
    env = dict(os.environ)
    t0 = time.perf_counter()
    done = subprocess.run(command() + ["run", str(scenario), "--out", str(out), *extra], capture_output=True,
                          text=True, env=env, stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    summary_path = Path(out) / "summary.json"
    if done.returncode != 0 or not summary_path.is_file():
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return {"error": f"exit status {done.returncode}: {last}"}
    summary = json.loads(summary_path.read_text())
    return {"command_s": wall, "loop_s": summary.get("wall_time_s"), "timing": summary.get("timing") or {}}


LOOP_ALONE = """
import json, os, sys, time
started = time.perf_counter()
from orchestrator.api import System, load_scenario
from orchestrator.cosim.run import run
imported = time.perf_counter()
system = System(load_scenario(sys.argv[1], **json.loads(sys.argv[2])))
ready = time.perf_counter()
result = run(system)
sys.stdout.write(json.dumps({"import_s": imported - started, "setup_s": ready - imported, "status": result.status,
                             "loop_s": result.wall_time_s}) + "\\n")
sys.stdout.flush()
os._exit(0)
"""


FMUS_START = """
import json, os, sys, time
started = time.perf_counter()
from orchestrator.cosim.fmu_access import FmuInstance, open_fmu
imported = time.perf_counter()
instances = [FmuInstance(f"i{k}", open_fmu(path)) for k, path in enumerate(sys.argv[2:])]
for instance in instances:
    instance.instantiate()
    instance.initialize({}, 0.0, float(sys.argv[1]))
for instance in instances:
    instance.close()
ready = time.perf_counter()
sys.stdout.write(json.dumps({"import_s": imported - started, "setup_s": ready - imported,
                             "numpy": "numpy" in sys.modules}) + "\\n")
sys.stdout.flush()
os._exit(0)
"""


def scenario_fmus(scenario: str) -> tuple:
    """(stop time, s; the FMU file of each instance) of a scenario, read and resolved."""
    from .common import load_scenario, open_system
    system = open_system(load_scenario(scenario))
    try:
        return system.scn.stop_time, [str(system.loaded[name].path) for name in system.scn.instances]
    finally:
        system.close()


def _child(script: str, *args) -> tuple:
    """(wall s, the JSON its last line prints) of ``python -c script args`` timed from
    outside; {"error": ...} in place of the JSON where it printed none."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    try:
        return wall, json.loads(done.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return wall, {"error": f"exit status {done.returncode}: {last}"}


def fmus_start_case(stop: float, fmus: list) -> dict:
    """``FMUS_START`` on ``fmus`` (module docstring): {"command_s", "timing"} or {"error"};
    ``command_s`` is the process's whole time, before the loop is added."""
    wall, got = _child(FMUS_START, repr(float(stop)), *fmus)
    if "error" in got:
        return got
    return {"command_s": wall, "numpy": got["numpy"],
            "timing": {"import_s": got["import_s"], "setup_s": got["setup_s"], "total_s": wall}}


def with_loop(start: dict, alone: dict) -> dict:
    """A ``fmus_start_case`` sample with the loop of the same repetition's loop alone added:
    the floor of any host (``command_s`` the start's process plus the loop)."""
    if "error" in start or "error" in alone:
        return start if "error" in start else alone
    timing = dict(start["timing"], loop_s=alone["loop_s"], total_s=start["command_s"] + alone["loop_s"])
    return {"command_s": timing["total_s"], "loop_s": alone["loop_s"], "timing": timing, "numpy": start["numpy"]}


def loop_alone_case(scenario: str, stop: float | None = None) -> dict:
    """The floor of ``run`` (module docstring): {"command_s", "loop_s", "timing"} or {"error"}."""
    overrides = {"stop_time": stop} if stop is not None else {}
    wall, got = _child(LOOP_ALONE, str(scenario), json.dumps(overrides))
    if "error" in got:
        return got
    if got["status"] != "complete":
        return {"error": f"the run ended {got['status']}"}
    timing = {"import_s": got["import_s"], "setup_s": got["setup_s"], "loop_s": got["loop_s"], "total_s": wall}
    return {"command_s": wall, "loop_s": got["loop_s"], "timing": timing}


def sweep_point_case(scenario: str, stop: float) -> dict:
    """One sweep point (``controller.g1`` = 0.1) as a worker runs it, with its phases."""
    from .sweep_exec import run_point
    phases = Phases()
    with phases.active():
        row = run_point(scenario, {"stop_time": str(stop), "set": {"controller.g1": "0.1"}}, "bench")
    timing = phases.report()
    if row.get("status") != "complete":
        return {"error": row.get("error") or row.get("status")}
    claimed = sum(v for k, v in timing.items() if k not in ("total_s", "setup_s"))
    timing["setup_s"] = timing["total_s"] - claimed      # reading, checking, opening and closing: the rest
    return {"command_s": timing["total_s"], "loop_s": timing["loop_s"], "timing": timing}


def _median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def summarize_case(label: str, samples: list) -> dict:
    """Medians of a case's repetitions; ``over_loop``: the command over its loop."""
    good = [s for s in samples if "error" not in s]
    if not good:
        return {"case": label, "error": samples[-1]["error"] if samples else "not run"}
    out = {"case": label, "reps": len(good), "command_s": _median([s["command_s"] for s in good]),
           "loop_s": _median([s["loop_s"] for s in good])}
    keys = [f"{p}_s" for p in PHASES] + ["total_s"]
    out["timing"] = {k: _median([s["timing"].get(k) for s in good]) for k in keys}
    out["over_loop"] = _median([s["command_s"] / s["loop_s"] for s in good if s["loop_s"]])
    out["beyond_loop"] = _median([(s["command_s"] - s["loop_s"]) / s["loop_s"] for s in good if s["loop_s"]])
    return out


def run_cases(reps: int, stop: float | None = None, log=print) -> dict:
    """The end-to-end cases, interleaved over ``reps`` repetitions: ``run`` on sdof-paper,
    mdof-paper (as typed: their own stop times, unless ``stop`` s is given) and the lone
    foreign FMU (10 s, or ``stop``), the loop alone of the first two (``loop_alone_case``),
    their FMUs' start with no master plus that loop (``fmus_start_case``, ``with_loop``),
    and a sweep point of sdof-paper (5 s, as the sweep benchmark's); plus how long
    ``--help`` and ``list`` take."""
    compile_bytecode()
    with tempfile.TemporaryDirectory(prefix="pipo-bench-e2e-") as tmp:
        foreign = foreign_scenario(Path(tmp) / "foreign", stop or 10.0)
        cases = _cases(Path(tmp), stop, foreign)
        samples = {k: [] for k in cases}
        light = {"--help": [], "list": []}
        for _ in range(reps):
            for key, fn in cases.items():          # interleaved: drift hits every case alike
                samples[key].append(fn())
            for key in light:
                light[key].append(_light(key))
    for name in ("sdof-paper", "mdof-paper"):
        key = f"FMUs' start + loop {name}"
        samples[key] = [with_loop(a, b) for a, b in zip(samples[key], samples[f"loop alone {name}"])]
    out = {"cases": [summarize_case(k, v) for k, v in samples.items()],
           "light": {k: _light_summary(v) for k, v in light.items()}}
    if foreign is None:
        out["cases"].append({"case": "run lone foreign FMU", "error": f"not measured: {FOREIGN_SOURCE} not found"})
    if log:
        _log_cases(out, log)
    return out


def _cases(tmp: Path, stop: float | None, foreign: Path | None) -> dict:
    """{case: a function timing it once} (``run_cases``), in the order they are interleaved."""
    extra = ("--stop-time", str(stop)) if stop is not None else ()
    cases = {"run sdof-paper": lambda: run_case("sdof-paper", tmp / "o1", extra),
             "run mdof-paper": lambda: run_case("mdof-paper", tmp / "o2", extra),
             "loop alone sdof-paper": lambda: loop_alone_case("sdof-paper", stop),
             "loop alone mdof-paper": lambda: loop_alone_case("mdof-paper", stop)}
    for name in ("sdof-paper", "mdof-paper"):
        own_stop, fmus = scenario_fmus(name)
        cases[f"FMUs' start + loop {name}"] = functools.partial(fmus_start_case, stop or own_stop, fmus)
    if foreign is not None:
        cases["run lone foreign FMU"] = lambda: run_case(str(foreign), tmp / "o3")
    cases["sweep point sdof-paper"] = lambda: sweep_point_case("sdof-paper", min(stop or 5.0, 5.0))
    return cases


def _log_cases(out: dict, log) -> None:
    for c in out["cases"]:
        if "error" in c:
            log(f"  {c['case']:<24} {c['error']}")
            continue
        t = c["timing"]
        log(f"  {c['case']:<24} command {c['command_s']:.2f} s, loop {c['loop_s']:.2f} s (x{c['over_loop']:.2f}): "
            + ", ".join(f"{p} {t[f'{p}_s']:.3f}" for p in PHASES if t.get(f"{p}_s") is not None))
    for k, v in out["light"].items():
        log(f"  pipo-cosim {k:<7} {v['command_s']:.3f} s in all, {v['import_s']:.3f} s of it importing")


def _light(sub: str) -> dict:
    """``pipo-cosim --help`` or ``list``: the whole process, and its imports
    (``-X importtime``: the sum of the top-level imports' cumulative times)."""
    args = ["--help"] if sub == "--help" else [sub]
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-X", "importtime", "-m", "orchestrator.cli", *args], capture_output=True,
                          text=True, stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    return {"command_s": wall, "import_s": import_seconds(done.stderr)}


def import_seconds(importtime_log: str) -> float:
    """Seconds of imports in a ``-X importtime`` log: the cumulative times of the top-level
    imports (those not nested in another), summed."""
    total = 0
    for line in importtime_log.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = line.split(":", 1)[1].split("|")
        if cumulative.strip().isdigit() and not name.startswith("  ") and name.strip():
            total += int(cumulative)
    return total / 1e6


def _light_summary(samples: list) -> dict:
    return {"command_s": _median([s["command_s"] for s in samples]),
            "import_s": _median([s["import_s"] for s in samples])}


def markdown(e2e: dict) -> list:
    """bench.md's table of the end-to-end cases (medians, s)."""
    names = [p for p in PHASES]
    lines = ["", "Time to answer (the command in a new process, timed from outside; its phases from summary.json "
             "\"timing\"; a sweep point in this process; medians, s):", "",
             "| case | whole command | " + " | ".join(names) + " | command / loop |",
             "|---|---|" + "---|" * len(names) + "---|"]
    for c in e2e.get("cases", []):
        if "error" in c:
            lines.append(f"| {c['case']} | {c['error']} |" + " |" * (len(names) + 1))
            continue
        t = c["timing"]
        cells = [("-" if t.get(f"{p}_s") is None else f"{t[f'{p}_s']:.3f}") for p in names]
        lines.append(f"| {c['case']} | {c['command_s']:.3f} | " + " | ".join(cells) + f" | {c['over_loop']:.2f} |")
    for k, v in e2e.get("light", {}).items():
        lines.append(f"| pipo-cosim {k} | {v['command_s']:.3f} | import {v['import_s']:.3f} |" + " |" * len(names))
    return lines

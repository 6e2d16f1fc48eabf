"""Crash isolation: ``run --isolate`` and ``paper --isolate`` (orchestrator/isolate.py).

The fault-injection FMU is written in C (tests/data/crashfmu/: modelDescription.xml and
crashfmu.c) and built here with the system C compiler into a temporary folder: y = time,
and the first fmi2DoStep whose communication point reaches ``crash_time`` calls abort()
(mode 0) or writes through a NULL pointer (mode 1). It runs alone: a scenario with one
non-PIPO FMU works when ``[analysis] signal`` names one of its outputs (the default, the
first connection's source or ``<first instance>.x1``, does not exist here).
"""
from __future__ import annotations

import csv
import json
import resource
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main

from c_fmu import build_c_fmu
from stepping import STOP_S, interrupted_run

CRASH_SRC = Path(__file__).parent / "data" / "crashfmu"
CRASH_TIME, OUTPUT_INTERVAL, STEP = 0.5, 0.01, 1e-3

SCENARIO = """
[simulation]
stop_time = 1.0
output_interval = {output_interval}
[instances.crash]
fmu = '{fmu}'
step_size = {step}
parameters = {{ mode = {mode}, crash_time = {crash_time} }}
[analysis]
signal = "crash.y"
"""


@pytest.fixture(autouse=True)
def no_core_files():
    """The crashing children inherit this limit: no core file lands in the working folder."""
    soft, hard = resource.getrlimit(resource.RLIMIT_CORE)
    resource.setrlimit(resource.RLIMIT_CORE, (0, hard))
    yield
    resource.setrlimit(resource.RLIMIT_CORE, (soft, hard))


@pytest.fixture(scope="module")
def crash_fmu(tmp_path_factory) -> Path:
    """CrashFmu.fmu built from tests/data/crashfmu with the system compiler."""
    return build_c_fmu("crashfmu", "CrashFmu", tmp_path_factory.mktemp("crashfmu"))


def crash_scenario(tmp_path: Path, fmu: Path, mode: int, crash_time=CRASH_TIME) -> Path:
    path = tmp_path / f"crash-{mode}.toml"
    path.write_text(SCENARIO.format(fmu=fmu.as_posix(), mode=mode, crash_time=crash_time, step=STEP,
                                    output_interval=OUTPUT_INTERVAL))
    return path


def read_results(out: Path) -> tuple:
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], float).reshape(len(rows) - 1, len(rows[0]))


def summary_of(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("mode, name", [(0, "SIGABRT"), (1, "SIGSEGV")])
def test_native_crash_is_isolated(tmp_path, crash_fmu, capsys, mode, name):
    out = tmp_path / "out"
    rc = main(["run", str(crash_scenario(tmp_path, crash_fmu, mode)), "--out", str(out), "--isolate"])
    err = capsys.readouterr().err
    assert rc == 1
    s = summary_of(out)
    assert s["status"] == "crashed" and s["incomplete"] is True
    assert s["signal"] == name and name in s["error"]
    lines = [line for line in err.splitlines() if name in line]
    assert len(lines) == 1 and "t = 0.49 s" in lines[0], err
    header, data = read_results(out)
    assert header == ["time", "crash.y"]
    t = data[:, 0]
    # every row before the crash: 0, 0.01, ..., the last one within an output step of crash_time
    assert CRASH_TIME - OUTPUT_INTERVAL - 1e-12 <= t[-1] < CRASH_TIME
    assert len(t) == round(t[-1] / OUTPUT_INTERVAL) + 1
    np.testing.assert_allclose(data[:, 1], t, rtol=0, atol=1e-12)     # y = time
    assert s["simulated_until"] == t[-1]


def test_refused_parameter_in_the_child_is_bad_input(tmp_path, crash_fmu, capsys):
    """An InputError raised in the child (the FMU refuses mode = 2) comes back as exit status 2."""
    out = tmp_path / "out"
    rc = main(["run", str(crash_scenario(tmp_path, crash_fmu, 2)), "--out", str(out), "--isolate"])
    assert rc == 2
    assert "mode must be 0 (abort) or 1 (NULL dereference)" in capsys.readouterr().err


def test_no_crash_with_isolate_completes(tmp_path, crash_fmu):
    out = tmp_path / "out"
    assert main(["run", str(crash_scenario(tmp_path, crash_fmu, 1, crash_time=5.0)), "--out", str(out),
                 "--isolate"]) == 0
    assert summary_of(out)["status"] == "complete"
    assert read_results(out)[1][-1, 0] == 1.0


def test_isolated_run_equals_the_direct_run(tmp_path, fmu_dir):
    runs = {}
    for flag in ([], ["--isolate"]):
        out = tmp_path / ("isolated" if flag else "direct")
        assert main(["run", "sdof-paper", "--stop-time", "0.5", "--out", str(out), *flag]) == 0
        runs[bool(flag)] = out
    assert (runs[True] / "results.csv").read_bytes() == (runs[False] / "results.csv").read_bytes()
    direct, isolated = summary_of(runs[False]), summary_of(runs[True])
    for summary in (direct, isolated):          # what differs is how long things took
        summary.pop("wall_time_s")
        summary.pop("timing")
        for outcome in summary["expectations"]:
            outcome.pop("time_s")
    assert isolated == direct


def test_the_rows_file_holds_the_loops_rows_as_they_are_recorded(fmu_dir):
    """A run recording into a rows file (the isolated child's) is the run recording in its
    own memory, bit for bit, and the file holds the same rows and ticks for another process."""
    import os
    from orchestrator.api import System, load_scenario
    from orchestrator.cosim.rows_file import RowsFile, read_rows
    from orchestrator.cosim.run import run
    scn = load_scenario("mdof-paper", stop_time=0.3)
    with System(scn, build=False) as system:
        direct = run(system)
    fd = os.memfd_create("test-rows") if hasattr(os, "memfd_create") else os.open(".", os.O_TMPFILE | os.O_RDWR)
    try:
        with System(scn, build=False) as system:
            shared = run(system, storage=RowsFile(fd))
            labels = [r[0] for r in system.record]
            ticks, data = read_rows(fd)
            assert np.array_equal(system.tb.seconds_of(ticks), direct.time)
    finally:
        os.close(fd)
    assert shared.status == direct.status == "complete" and shared.extra["loop"] == direct.extra["loop"]
    assert np.array_equal(shared.time, direct.time) and shared.steps == direct.steps
    assert all(np.array_equal(shared.signals[k], direct.signals[k]) for k in direct.signals)
    assert np.array_equal(data, np.column_stack([direct.signals[k] for k in labels]))


def test_the_isolated_run_reports_progress_and_its_warnings_while_the_child_runs(fmu_dir):
    """``simulate_isolated``: the progress comes from the child's rows (the last one's time
    over the stop time: rising, to 1),
    and ``warn`` gets the linear analysis before the run is summarised (once)."""
    from orchestrator.api import load_scenario
    from orchestrator.isolate import simulate_isolated
    seen, warned = [], []
    result = simulate_isolated(load_scenario("sdof-paper", stop_time=0.5), progress=seen.append,
                               warn=lambda theory: warned.append((theory, len(seen))))
    assert result.summary["status"] == "complete"
    assert seen and seen == sorted(seen) and seen[-1] == 1.0     # the last row is at the stop time
    assert len(warned) == 1 and warned[0][0] == result.summary["theory"] and warned[0][1] == 0


def test_run_isolated_warns_as_the_direct_run_does(tmp_path, fmu_dir, capsys):
    warnings = {}
    for flag in ([], ["--isolate"]):
        main(["run", "sdof-paper", "--stop-time", "0.2", "--set", "controller.g1=1.5", "--out",
              str(tmp_path / str(bool(flag))), *flag])
        warnings[bool(flag)] = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]
    assert len(warnings[True]) == 2 and "eq. 9" in warnings[True][0] and "UNSTABLE" in warnings[True][1]
    assert warnings[True] == warnings[False]


def test_paper_runs_isolated(tmp_path, fmu_dir):
    """``paper --isolate``: a case's co-simulation in the child gives the same result."""
    from orchestrator.isolate import simulate_isolated
    from orchestrator.studies.paper import Paper
    results = []
    for folder, fn in (("direct", None), ("isolated", simulate_isolated)):
        paper = Paper(tmp_path / folder, log=None, simulate_fn=fn)
        paper.plan["k"] = ("sdof-paper", {"stop_time": 0.3})      # a short run beside the paper's own
        results.append(paper.run("k")[1])
    direct, isolated = results
    assert np.array_equal(isolated.time, direct.time)
    assert all(np.array_equal(isolated[k], direct[k]) for k in direct.signals)
    assert isolated.steps == direct.steps
    assert (tmp_path / "isolated" / "runs" / "k" / "results.csv").read_bytes() == \
        (tmp_path / "direct" / "runs" / "k" / "results.csv").read_bytes()


def isolated_child(parent: int, timeout=60.0) -> int:
    """The pid of ``python -m orchestrator.isolate`` started by ``parent`` (Linux /proc)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for entry in Path("/proc").iterdir():
            try:
                stat = (entry / "stat").read_text()
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:            # not a process, or gone meanwhile
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == parent and b"orchestrator.isolate" in cmdline:
                return int(entry.name)
        time.sleep(0.1)
    raise AssertionError("the isolated run's child process did not start")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the child process through /proc")
def test_sigterm_reaches_the_isolated_run(tmp_path, fmu_dir):
    """SIGTERM to the parent is passed on: the child stops between steps, the rows so far are written."""
    out = tmp_path / "out"
    def stepping(proc):
        isolated_child(proc.pid)
        time.sleep(4.0)                 # its start-up done, it is stepping
    code, stdout, stderr = interrupted_run(["sdof-paper", "--out", str(out), "--isolate"], signal.SIGTERM, stepping)
    assert code == 130, stdout + stderr
    s = summary_of(out)
    assert s["status"] == "interrupted" and s["incomplete"] is True
    t = read_results(out)[1][:, 0]
    assert 0 < t[-1] < float(STOP_S), stdout

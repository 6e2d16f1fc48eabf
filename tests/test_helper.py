"""The helper process (cosim.helper): a run's theory, references and plot worked out in a
forked child while the loop steps and the files are written, the same answers as made in
the process, and nothing lost when the child fails. The Helper is exercised in fresh
interpreters: it refuses to fork a process that runs other Python threads, as pytest's may."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

from orchestrator.cosim import native
from orchestrator.cosim.helper import Helper

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the helper forks on Linux only")


two_cores = pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2 if hasattr(os, "sched_getaffinity") else True,
                               reason="no helper process with a single usable core")


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120)


@two_cores
def test_functions_run_in_the_child_in_order_and_their_results_come_back():
    out = _python("""
        import os, time
        from orchestrator.cosim.helper import Helper, HelperFailed
        shared = {"big": list(range(5))}
        d = Helper.start(shared=(shared,))
        assert d is not None and d.pid != os.getpid()
        slow = d.submit(time.sleep, 0.5)
        child = d.submit(os.getpid)
        print(child.ready(), slow.result(), child.result() != os.getpid())
        shared["big"].append(5)                 # the child has the object as it was at the fork
        print(d.submit(len, shared["big"]).result(), d.submit(sorted, shared).result())
        bad = d.submit(int, "not a number")
        unsent = d.submit(print, lambda: None)  # not picklable: never sent, the child goes on
        after = d.submit(abs, -3)
        for job in (bad, unsent):
            try:
                job.result()
            except HelperFailed as exc:
                print("failed:", exc)
        print(after.result())
        d.close()
        print(d.pid, d.submit(abs, 1).ready())
        try:
            after.result()
        except HelperFailed as exc:
            print("failed:", exc)
        d = Helper.start()
        d.close()           # never given work: the child ends
        print("closed")
    """)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "False None True"
    assert lines[1] == "6 ['big']"
    assert lines[2].startswith("failed: ValueError: invalid literal for int()")
    assert lines[3].startswith("failed: the work cannot be sent to the helper process")
    assert lines[4] == "3"
    assert lines[5] == "None True"
    assert lines[6].startswith("failed: ")
    assert lines[7] == "closed"


def test_cancelled_work_is_skipped_and_results_keep_their_order():
    """A cancelled job that has not started is not done (the next comes sooner); a result
    is taken once; a result that cannot be pickled fails alone; a large job goes through
    while a large result waits to be read."""
    out = _python("""
        import os, threading, time
        from orchestrator.cosim.helper import Helper, HelperFailed
        d = Helper.start()
        first = d.submit(time.sleep, 0.5)
        skipped = d.submit(time.sleep, 30)
        skipped.cancel()
        started = time.monotonic()
        after = d.submit(time.monotonic)
        print(first.result(), after.result() - started < 5)
        for job in (skipped, after, d.submit(threading.Lock)):   # cancelled; taken; not picklable
            try:
                job.result()
            except HelperFailed as exc:
                print("failed:", exc)
        big = d.submit(bytes, 8 << 20)
        echo = d.submit(len, b"x" * (8 << 20))
        print(len(big.result()), echo.result())
    """)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "None True"
    assert lines[1] == "failed: it was cancelled"
    assert lines[2] == "failed: its result was already taken"
    assert lines[3].startswith("failed: the result cannot be sent back (TypeError")
    assert lines[4] == f"{8 << 20} {8 << 20}"


def test_a_large_result_does_not_hold_up_the_next_job():
    """The child writes results on a thread of its own: a result bigger than a pipe holds
    does not wait for the parent to read it before the next job runs."""
    out = _python("""
        import os, time
        from orchestrator.cosim.helper import Helper
        d = Helper.start()
        big = d.submit(bytes, 8 << 20)
        stamp = d.submit(time.monotonic)
        time.sleep(1.0)                         # the parent reads nothing meanwhile
        started = time.monotonic()
        print(len(big.result()), stamp.result() < started - 0.5)
    """)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(8 << 20), "True"]


def test_a_child_that_dies_is_reported_not_waited_for():
    out = _python("""
        import os
        from orchestrator.cosim.helper import Helper, HelperFailed
        d = Helper.start()
        job = d.submit(os._exit, 3)
        try:
            job.result()
        except HelperFailed as exc:
            print("failed:", exc)
    """)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "failed: the helper process ended without a result"


@two_cores
def test_a_stop_heard_while_waiting_ends_the_wait_not_the_work_already_stopped_for():
    """A Ctrl-C (``interrupts.requested``) while the parent waits for the child (a
    reference of minutes): the wait ends, the child is ended, HelperFailed; before, the
    parent waited the child out (SIGTERM from ``timeout`` went unheard for minutes). A stop
    already heard when the wait began (the run's own, whose plot is still wanted) waits."""
    out = _python("""
        import threading, time
        from orchestrator.cosim import interrupts
        from orchestrator.cosim.helper import Helper, HelperFailed
        d = Helper.start()
        long = d.submit(time.sleep, 60)
        threading.Timer(0.3, lambda: setattr(interrupts, "requested", True)).start()
        try:
            long.result()
        except HelperFailed as exc:
            print("failed:", exc)
        d = Helper.start()          # the stop still pending: a wait for the work after it
        print("waited:", d.submit(sum, [1, 2]).result())
    """)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:2] == ["failed: stopped by an interrupt", "waited: 3"]


def test_no_child_where_other_threads_run():
    # this process (pytest) may or may not run threads; a fresh one with a thread started must not fork
    out = _python("""
        import threading, time
        from orchestrator.cosim.helper import Helper
        threading.Thread(target=time.sleep, args=(2,), daemon=True).start()
        print(Helper.start())
    """)
    assert out.stdout.strip() == "None", out.stderr


@two_cores
def test_run_works_in_the_child_the_same_as_in_process(fmu_dir, tmp_path):
    """`run` as a command asks the child for the theory, the two references, the plot and
    (without the compiled helpers) the last rows of results.csv; with PIPO_COSIM_NO_HELPER
    it makes them in its own process: results.csv, plot.png and summary.json (but for the
    times) are identical, byte for byte."""
    # the command line's main, with Job.result wrapped to say which process answered
    wrapper = textwrap.dedent("""
        import os, sys
        import orchestrator.cosim.helper as helper
        plain = helper.Job.result
        def result(self):
            value = plain(self)
            print("answered by the child", file=sys.stderr)
            return value
        helper.Job.result = result
        from orchestrator.cli import entry
        sys.argv[0] = "pipo-cosim"
        entry()
    """)
    files, said = [], []
    for no_helper in ("", "1"):
        out = tmp_path / f"o{no_helper}"
        env = dict(os.environ, PIPO_COSIM_NO_HELPER=no_helper, PIPO_COSIM_NO_DRAWER="")
        proc = subprocess.run([sys.executable, "-c", wrapper, "run", "sdof-paper", "--stop-time", "5",
                               "--out", str(out)], capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["timing"]["plot_s"] > 0
        for key in ("timing", "wall_time_s", "expectations"):
            summary.pop(key)
        files.append(((out / "plot.png").read_bytes(), (out / "results.csv").read_bytes(), summary))
        said.append(proc.stderr.count("answered by the child"))
    # the theory, the controlled and the free reference, the plot, the last rows of
    # results.csv (5001 rows of 17 columns: more than HELPER_VALUES) when they are
    # formatted in pure Python (compiled, they are all formatted in the command's process)
    assert said == [4 + (native.csv_text is None), 0]
    assert files[0] == files[1] and files[0][0][:8] == b"\x89PNG\r\n\x1a\n"
    assert "reference" in files[0][2] and files[0][2]["theory"]["verdict"]


@two_cores
def test_run_warns_of_an_unstable_loop_from_the_childs_theory(fmu_dir, tmp_path):
    """The verdict's warning comes from the child's theory while the loop steps (printed
    between steps, at a fraction of the run below 1), once; the same words as made in the
    process before the first step."""
    wrapper = textwrap.dedent("""
        import sys
        import orchestrator.cli as cli
        import orchestrator.cosim.helper as helper
        plain_result, plain_call, plain_flush = helper.Job.result, cli._VerdictWarning.__call__, cli._VerdictWarning.flush
        def result(self):
            print("answered by the child", file=sys.stderr)
            return plain_result(self)
        def call(self, fraction):
            self.fraction = fraction
            return plain_call(self, fraction)
        def flush(self):
            if not self.done:
                print(f"flushed at {getattr(self, 'fraction', 0.0)}", file=sys.stderr)
            return plain_flush(self)
        helper.Job.result, cli._VerdictWarning.__call__, cli._VerdictWarning.flush = result, call, flush
        sys.argv[0] = "pipo-cosim"
        cli.entry()
    """)
    said = []
    for no_helper in ("", "1"):
        env = dict(os.environ, PIPO_COSIM_NO_HELPER=no_helper, PIPO_COSIM_NO_DRAWER="")
        proc = subprocess.run([sys.executable, "-c", wrapper, "run", "sdof-paper", "--stop-time", "40",
                               "--delay", "controller.x=0.12", "--no-plot", "--out", str(tmp_path / f"o{no_helper}")],
                              capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
        lines = proc.stderr.splitlines()
        warnings = [line for line in lines if line.startswith("warning:")]
        flushed = [float(line.split()[-1]) for line in lines if line.startswith("flushed at")]
        said.append((warnings, flushed, "answered by the child" in proc.stderr))
    (with_helper, at, asked), (in_process, before, not_asked) = said
    assert with_helper == in_process and len(with_helper) == 1 and "UNSTABLE" in with_helper[0]
    assert asked and not not_asked
    assert len(at) == 1 and 0.0 < at[0] < 1.0          # while the loop stepped
    assert before == [0.0]                              # made in the process: before the first step


def test_helper_start_is_none_without_fork(monkeypatch):
    monkeypatch.delattr(os, "fork")
    assert Helper.start() is None


def _late_drawing(late, then: str) -> subprocess.CompletedProcess:
    """A process that gives its helper work writing ``late`` after 1.5 s, then runs ``then``
    (Python, with ``d`` the Helper), and 2 s later is gone."""
    return _python(f"""
        import os, time
        from orchestrator.cosim.helper import Helper
        def slow(path):
            time.sleep(1.5)
            open(path, "w").write("drawn")
        d = Helper.start()
        d.submit(slow, {str(late)!r})
        {then}
        time.sleep(2.0)
    """)



@two_cores
def test_results_csv_formatted_in_two_processes_is_the_same_file(tmp_path):
    """write_csv with a helper: the child formats the last rows (``HELPER_SHARE``) while the
    parent formats the first; with a helper that has failed, all are formatted here. The
    file is the same in every case, byte for byte. (The formatting in pure Python: compiled,
    it is quick enough to do all of it here.)"""
    out = _python(f"""
        import os
        os.environ["PIPO_COSIM_NO_NATIVE"] = "1"
        import numpy as np
        from pathlib import Path
        from orchestrator.cosim import results
        from orchestrator.cosim.helper import Helper
        out = Path({str(tmp_path)!r})
        t = np.arange(10001) * 1e-3
        signals = {{"a.x": np.sin(7 * t), "b.y": np.cos(t) * 1e-7, "c.z": np.exp(-t)}}
        results.write_csv(out / "here.csv", t, signals)
        h = Helper.start()
        jobs = []
        plain = h.submit
        h.submit = lambda fn, *a: jobs.append((fn.__name__, len(a[0]))) or plain(fn, *a)
        results.write_csv(out / "split.csv", t, signals, helper=h)
        h.close()
        results.write_csv(out / "failed.csv", t, signals, helper=h)
        print(jobs)
    """)
    assert out.returncode == 0, out.stderr
    from orchestrator.cosim.results import HELPER_SHARE
    tail = int(HELPER_SHARE * 10001)
    assert out.stdout.strip() == str([("csv_text", tail), ("csv_text", tail)])
    here = (tmp_path / "here.csv").read_bytes()
    assert here.count(b"\n") == 10002
    assert (tmp_path / "split.csv").read_bytes() == here and (tmp_path / "failed.csv").read_bytes() == here


def test_a_result_never_taken_is_not_drawn(tmp_path):
    """close() after submit, without result() (the command failed while writing its files):
    the child is ended, and what it would have written never appears."""
    late = tmp_path / "late.txt"
    out = _late_drawing(late, "d.close(); print(d.pid)")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "None" and not late.exists()


def test_the_child_ends_with_its_parent(tmp_path):
    """A command that exits at once (a second Ctrl-C: os._exit) leaves no child drawing and
    holding its output open: the kernel ends it (PR_SET_PDEATHSIG)."""
    late = tmp_path / "late.txt"
    out = _late_drawing(late, "os._exit(130)")
    assert out.returncode == 130
    time.sleep(2.0)           # past the moment the child would have written
    assert not late.exists()


def test_no_child_when_fork_fails():
    out = _python("""
        import os
        from orchestrator.cosim import helper
        def refuse():
            raise BlockingIOError(11, "Resource temporarily unavailable")
        before = len(os.listdir("/proc/self/fd"))
        os.fork = refuse
        print(helper.Helper.start(), len(os.listdir("/proc/self/fd")) == before)
    """)
    assert out.stdout.split() == ["None", "True"], out.stderr


def test_csv_by_columns_is_the_row_formatting_character_for_character():
    """results.csv's text when columns repeat or hold one value (formatted once each):
    the same characters as ``%.17g`` row by row, -0.0, NaN and infinities included."""
    import numpy as np
    from orchestrator.cosim import results
    rng = np.random.default_rng(5)
    data = rng.standard_normal((5000, 9)) * 10.0 ** rng.integers(-12, 12, (5000, 9))
    data[:, 3] = data[:, 1]                      # an input recorded beside the output it copies
    data[:, 4] = 0.0
    data[:, 5] = -0.0
    data[:, 6] = data[:, 2]
    data[7, 6], data[8, 7], data[9, 8] = np.nan, np.inf, -np.inf
    data[::2, 8] = -0.0                          # -0.0 and 0.0 differ: not one value
    data[1::2, 8] = 0.0
    row = ",".join(["%.17g"] * data.shape[1]) + "\n"
    expected = (row * len(data)) % tuple(data.ravel().tolist())
    assert results._repeats(data) >= results.REPEATS_BY_COLUMN
    assert "".join(results.csv_rows(data)) == expected
    assert "".join(results.csv_rows(data[:, [0, 1, 2]])) == (",".join(["%.17g"] * 3) + "\n") * len(data) \
        % tuple(data[:, [0, 1, 2]].ravel().tolist())


def test_work_named_by_a_string_is_imported_and_called_in_the_child():
    """``call("module:function", *args)``: the parent hands over work without importing its
    module (how `run` has the child ready the plot's modules and fonts while the loop steps)."""
    out = _python("""
        import sys
        from orchestrator.cosim.helper import Helper, HelperFailed, call
        d = Helper.start()
        print(d.submit(call, "math:hypot", 3.0, 4.0).result())
        print(d.submit(call, "orchestrator.pipo.plots:warm").result(), "orchestrator.pipo.plots" in sys.modules)
        for target in ("math:no_such_function", "math"):
            try:
                d.submit(call, target).result()
            except HelperFailed as exc:
                print("failed:", exc)
        d.close()
    """)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "5.0"
    assert lines[1] == "None False"          # imported and run there, not here
    assert lines[2].startswith("failed: AttributeError")
    assert lines[3] == "failed: ValueError: 'math' names no function: expected 'module:function'"


@two_cores
def test_large_arrays_go_both_ways_through_shared_memory_and_come_back_bit_for_bit():
    """``shared_arrays``: an array of 64 KiB or more, contiguous or not (a column of a
    record), reaches the child as a view of the parent's region, not a copy in the pickle
    (the job's pickle stays small); the child's large results come back as views of its
    region, writeable (a copy made for the hand-over alone); an array that already lies in
    a region is sent by its place there (a reversed view too), with no new copy, and is
    read-only where it arrives; a structured dtype keeps its fields; small arrays, arrays
    of objects and anything once a region is full travel in the pickle as before; every
    value is the one sent, bit for bit, and a view stays readable after ``close``."""
    out = _python("""
        import pickle
        import numpy as np
        from orchestrator.cosim import helper as h, shared_arrays as sa
        d = h.Helper.start()
        regions = d._regions
        rng = np.arange(200_000, dtype=np.float64) * np.pi
        record = rng.reshape(-1, 4)                      # a column of it is not contiguous
        column = record[:, 2]
        sent = h._dumps((sum, (column,)), regions, 0)
        print(len(sent) < 1000, regions.regions[0].used >= column.nbytes)
        back = d.submit(np.copy, column).result()         # a new array of the child's: its region
        print(np.array_equal(back, column), regions.regions[1].offset_of(back) is not None, back.flags.writeable)
        used = regions.regions[0].used
        again = d.submit(np.sum, back).result()           # back to the child by its place: no copy
        print(again == column.sum(), regions.regions[0].used == used)
        rev = d.submit(np.copy, back[::-1]).result()      # by its place, with a negative stride
        print(np.array_equal(rev, column[::-1]), regions.regions[0].used == used)
        same = pickle.loads(h._dumps(back, regions, 0))   # arrives read-only: another view holds it
        print(same.flags.writeable, np.shares_memory(same, back))
        rows = np.zeros(10_000, dtype=[("a", "f8"), ("b", "i4")])
        rows["a"], rows["b"] = np.arange(10_000) / 3, np.arange(10_000)
        kept = pickle.loads(h._dumps(rows, regions, 0))
        print(kept.dtype == rows.dtype, np.array_equal(kept, rows))
        small, objects = np.arange(10.0), np.array([None] * 20_000, dtype=object)
        used = regions.regions[0].used
        print(np.array_equal(pickle.loads(h._dumps(small, regions, 0)), small), regions.regions[0].used == used,
              len(h._dumps(objects, regions, 0)) > 20_000)
        full = sa.Regions.make(size=1 << 17)              # room for one array of 100 KB, not two
        a, b = np.ones(12_800), np.full(12_800, 2.0)
        x, y = pickle.loads(full.dumps((a, b), 0))
        print(full.regions[0].offset_of(x) is not None, full.regions[0].offset_of(y) is None,
              np.array_equal(x, a), np.array_equal(y, b))
        d.close()
        print(regions.token in sa._OPEN, np.array_equal(back, column))
    """)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True"] * 9 + ["False", "True"] + ["True"] * 9 + ["False", "True"]


@two_cores
def test_frequency_figures_drawn_on_the_helper_are_the_same_files(fmu_dir, tmp_path):
    """``frequency_plots.draw_all`` with a helper: the figures it draws there and the ones
    drawn here are the same bytes as all drawn here; with the helper closed before they
    are waited for, the figures it did not draw are drawn here, the same again."""
    out = _python(f"""
        from pathlib import Path
        from orchestrator.api import System, load_scenario
        from orchestrator.cosim.helper import Helper
        from orchestrator.pipo import frequency_plots
        from orchestrator.pipo.frequency import frequency_command
        system = System(load_scenario("mdof-paper"), build=False)
        runs = {{}}
        for case in ("here", "helper", "closed"):
            out = Path({str(tmp_path)!r}) / case
            helper = Helper.start() if case != "here" else None
            if case == "closed":
                helper.close()
            drawn, draw = [], frequency_plots.draw_figure      # this process's; the child has its own
            frequency_plots.draw_figure = lambda name, *args: (drawn.append(name), draw(name, *args))
            _, names = frequency_command(system, out, helper)
            frequency_plots.draw_figure = draw
            runs[case] = {{n: (out / n).read_bytes() for n in names}}
            print(case, len(drawn))
        # the helper ended after the figures were handed to it, before they are waited for
        out = Path({str(tmp_path)!r}) / "ended"
        out.mkdir()
        from orchestrator.pipo.frequency import all_margins, frequency_grid, theory_curves
        from orchestrator.pipo.theory import loop_parts
        model, sl, _ = loop_parts(system)
        curves = theory_curves(model, frequency_grid(model), sl)
        helper = Helper.start()
        names, wait = frequency_plots.draw_all(out, curves, all_margins(model, sl), model, "mdof-paper", helper)
        helper.close()
        wait()
        print(all((out / n).read_bytes() == runs["here"][n] for n in names))
        print(runs["helper"] == runs["here"], runs["closed"] == runs["here"], len(runs["here"]))
        """)
    assert out.returncode == 0, out.stderr
    # here all four figures; with the helper, the one not ON_HELPER; with it closed, all four here
    assert out.stdout.split() == ["here", "4", "helper", "1", "closed", "4", "True", "True", "True", "8"]


def test_a_stop_that_ends_the_wait_for_the_theory_still_gives_the_summary_its_theory(fmu_dir):
    """The stop that ended the wait for the helper's theory (``Helper._take``) is still
    pending when the theory is made here instead: the schedule's probes step the algorithm,
    which stops on it, and the run lost every file (KeyboardInterrupt out of the summary).
    Made under ``interrupts.held``, the theory comes, and the stop stays for the caller."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.cosim import interrupts
    from orchestrator.cosim.helper import HelperFailed
    from orchestrator.pipo.ahead import Ahead

    class Stopped:
        def ready(self):
            return True

        def result(self):
            raise HelperFailed("stopped by an interrupt")

        def cancel(self):
            pass

    class Helper:
        def submit(self, *args):
            return Stopped()
    with System(load_scenario("sdof-paper")) as system:
        ahead = Ahead(system, Helper(), reference=False)
        interrupts.requested = True
        try:
            theory = ahead.theory()
            still = interrupts.requested
        finally:
            interrupts.requested = False
    assert theory["verdict"]["stable"] and theory["verdict"]["model"] == "sampled" and still


def test_a_reference_left_unmade_by_a_stop_is_said_where_it_is_missed(fmu_dir):
    """The stop ends the wait for the helper's reference (``Ahead.reference``): the summary
    says it was not made and why, and the expectation on it says so too (it read as a plain
    "no reference", a regression in a CI's eyes); the run's own status stays complete."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.cosim import interrupts
    from orchestrator.cosim.helper import HelperFailed
    from orchestrator.pipo.ahead import Ahead
    from orchestrator.pipo.study import simulate

    class Job:
        def __init__(self, stops):
            self.stops = stops

        def ready(self):
            return True

        def result(self):
            if self.stops:          # the signal's handler while the parent waits
                interrupts.requested = True
            raise HelperFailed("stopped by an interrupt" if self.stops else "made here")

        def cancel(self):
            pass

    class Helper:
        def submit(self, fn, *args):
            return Job(stops=fn is not None and getattr(fn, "__name__", "") == "_reference")
    scn = load_scenario("sdof-paper", stop_time="3", analysis_start="0")
    try:
        with System(scn) as system:
            result = simulate(scn, system=system, ahead=Ahead(system, Helper()))
    finally:
        interrupts.requested = False
    s = result.summary
    assert s["status"] == "complete" and result.reference is None
    said = "the reference was not made: the command was stopped while its helper process made it"
    assert s["reference_not_made"] == said
    close = next(e for e in s["expectations"] if e["name"] == "close to the continuous reference")
    assert close["message"].endswith(f"({said})")

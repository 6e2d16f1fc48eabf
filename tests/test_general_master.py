"""The master with FMUs that are not PIPO components (issue 14, "a general master").

Small FMUs of tests/data, none of them this project's: pythonfmu scripts (Dahlquist's test
equation, a step counter with Integer, Boolean and String outputs, a consumer of Integer
and Boolean inputs, an FMU that asks to end the simulation) and FeedStop, written in C
(tests/data/feedstop) and built here with the system compiler: a direct-feedthrough gain
y = k u, an integral, an Integer and an Enumeration output, a declared parameter range and
a request to end at ``end_time``. Each run is compared with ``fmpy.simulate_fmu`` on the
same FMU (bit for bit: both make the same calls at steps that are powers of two, so the
communication points are exact in both) or with the closed-form or recursive solution.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import fmpy
import numpy as np
import pytest

from c_fmu import build_c_fmu
from orchestrator import load_scenario, simulate
from orchestrator.cli import main
from orchestrator.cosim import interrupts
from orchestrator.cosim.algorithm import Link, Node, Stepper
from orchestrator.cosim.errors import EndRequested, FmuCallError, InputError
from orchestrator.cosim.fmu_access import FmuInstance, install_pythonfmu_guard, open_fmu
from orchestrator.cosim.raster import MAX_SIGNALS
from orchestrator.cosim.system import check_system

DATA = Path(__file__).parent / "data"
H = 1 / 128                     # s: an exact binary fraction, so fmpy's and our time points agree bit for bit


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> Path:
    """The pythonfmu FMUs of tests/data, built into a temporary folder."""
    from pythonfmu.builder import FmuBuilder
    out = tmp_path_factory.mktemp("general-fmus")
    for name in ("Dahlquist", "StepCounter", "CountConsumer", "EndRequest"):
        FmuBuilder.build_FMU(DATA / f"{name}.py", dest=out)
    return out


@pytest.fixture(scope="module")
def feedstop(tmp_path_factory) -> Path:
    """FeedStop.fmu built from tests/data/feedstop with the system compiler."""
    return build_c_fmu("feedstop", "FeedStop", tmp_path_factory.mktemp("feedstop"))


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def instance(name: str, fmu: Path, step, params: str = "") -> str:
    return f'[instances.{name}]\nfmu = "{fmu.as_posix()}"\nstep_size = "{step}"\n' + (f"parameters = {{ {params} }}\n" if params else "")


def connection(src: str, dst: str) -> str:
    return f'[[connections]]\nfrom = "{src}"\nto = "{dst}"\n'


def simulation(stop, interval=H, algorithm="jacobi") -> str:
    return f'[simulation]\nstop_time = "{stop}"\noutput_interval = "{interval}"\nalgorithm = "{algorithm}"\n'


def results(out: Path) -> tuple:
    """(column names, data) of results.csv."""
    lines = (out / "results.csv").read_text().splitlines()
    names = lines[0].split(",")
    return names, np.loadtxt(out / "results.csv", delimiter=",", skiprows=1, ndmin=2)


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def cli(*args):
    """pipo-cosim in a subprocess with every warning shown: (exit status, stdout, stderr)."""
    proc = subprocess.run([sys.executable, "-W", "always", "-m", "orchestrator.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)
    return proc.returncode, proc.stdout, proc.stderr


# ------------------------------------------------------------------ a lone FMU, no [analysis]
def test_a_lone_fmu_without_analysis_runs_and_equals_fmpy(fmus, tmp_path):
    dq = fmus / "Dahlquist.fmu"
    scn = write(tmp_path, "dahlquist", simulation(1.0) + instance("d", dq, "1/128", "k = -2.0, x0 = 1.5"))
    rc, out, err = cli("run", scn, "--out", tmp_path / "o")
    assert rc == 0, err
    assert err == ""                                   # no warning (matplotlib's legend warning included)
    assert "damping" not in out and "stable" not in out and " m;" not in out
    names, data = results(tmp_path / "o")
    assert names == ["time", "d.x"]
    theirs = fmpy.simulate_fmu(str(dq), stop_time=1.0, output_interval=H, start_values={"k": -2.0, "x0": 1.5})
    assert np.array_equal(data[:, 0], theirs["time"]) and np.array_equal(data[:, 1], theirs["x"])
    # the closed form x0 exp(k t) (each step multiplies by exp(k h): rounding grows with n)
    assert np.allclose(data[:, 1], 1.5 * np.exp(-2.0 * data[:, 0]), rtol=1e-13, atol=0)
    s = summary(tmp_path / "o")
    assert s["status"] == "complete" and s["steps"] == {"d": 128} and s["signals"] == ["d.x"]
    assert not {"damping_ratio", "modal_fit", "theory", "reference", "stable"} & set(s)
    assert (tmp_path / "o" / "plot.png").stat().st_size > 1000


def test_show_and_analyze_of_a_system_that_is_not_pipo(fmus, tmp_path, capsys):
    scn = write(tmp_path, "dahlquist", simulation(1.0) + instance("d", fmus / "Dahlquist.fmu", "1/128"))
    assert main(["show", str(scn)]) == 0
    shown = capsys.readouterr().out
    assert "d " in shown and "exactly 1/128 s" in shown and "loop delay" not in shown
    assert main(["analyze", str(scn)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "analyze needs a Plant{n}DOF and a PIPOController" in err[0] and "Traceback" not in err[0]


def test_too_many_signals_skip_the_plot_with_a_message(fmus, tmp_path, capsys):
    n = MAX_SIGNALS + 1
    text = simulation(0.25) + "".join(instance(f"d{i}", fmus / "Dahlquist.fmu", "1/128", f"k = {-i}.0")
                                      for i in range(n))
    assert main(["run", str(write(tmp_path, "many", text)), "--out", str(tmp_path / "o")]) == 0
    assert f"no plot: {n} recorded signals" in capsys.readouterr().out
    assert not (tmp_path / "o" / "plot.png").exists()
    names, data = results(tmp_path / "o")
    assert len(names) == n + 1
    for i in range(n):      # x(t) = exp(-i t)
        assert np.allclose(data[:, 1 + i], np.exp(-i * data[:, 0]), rtol=1e-13, atol=0)


# ------------------------------------------------------------------ an FMU that ends the run
def test_a_request_to_end_ends_the_run_normally_as_fmpy_does(fmus, tmp_path):
    fmu = fmus / "EndRequest.fmu"
    scn = write(tmp_path, "end", simulation(1.0, "1/64") + instance("e", fmu, "1/64", "end_time = 0.5"))
    rc, out, err = cli("run", scn, "--out", tmp_path / "o")
    assert rc == 0, err
    assert "status         terminated: instance 'e' requested the end of the simulation at t = 0.5 s" in out
    s = summary(tmp_path / "o")
    assert s["status"] == "terminated" and s["terminated_by"] == {"instance": "e", "time": 0.5}
    assert s["simulated_until"] == 0.5 and s["steps"] == {"e": 32}       # the 33rd step, refused, is not counted
    names, data = results(tmp_path / "o")
    theirs = fmpy.simulate_fmu(str(fmu), stop_time=1.0, output_interval=1 / 64, start_values={"end_time": 0.5})
    # fmpy samples the last successful time once more after the refused step: the same row twice
    assert theirs["time"][-1] == theirs["time"][-2] == 0.5
    assert np.array_equal(data[:, 0], theirs["time"][:-1]) and np.array_equal(data[:, 1], theirs["y"][:-1])


def test_the_c_fmu_alone_equals_fmpy_with_its_integer_and_enumeration_outputs(feedstop, tmp_path):
    scn = write(tmp_path, "feed", simulation(1.0, 0.125) + instance("f", feedstop, "1/8", "u = 1.5, end_time = 0.5"))
    res = simulate(load_scenario(str(scn)))
    assert res.summary["status"] == "terminated" and res.summary["terminated_by"] == {"instance": "f", "time": 0.5}
    theirs = fmpy.simulate_fmu(str(feedstop), stop_time=1.0, output_interval=0.125,
                               start_values={"u": 1.5, "end_time": 0.5})[:-1]      # without fmpy's repeated last row
    assert list(res.signals) == ["f.y", "f.s", "f.n", "f.parity"]
    assert np.array_equal(res.time, theirs["time"])
    for name in ("y", "s", "n", "parity"):
        assert np.array_equal(res[f"f.{name}"], theirs[name]), name
    assert list(res["f.parity"]) == [1, 2, 1, 2, 1]         # the Enumeration's values: even, odd, ...


def test_terminated_in_the_middle_of_a_gauss_seidel_round_keeps_the_consistent_row(fmus, feedstop, tmp_path):
    """FeedStop refuses its step at 4/128 s after the Dahlquist instance already stepped
    from there: the run ends at 4/128 s, and its row is the one a complete run records."""
    text = (simulation("1/16", algorithm="gauss-seidel") + instance("d", fmus / "Dahlquist.fmu", "1/128")
            + instance("f", feedstop, "1/128") + connection("d.x", "f.u"))
    ended = simulate(load_scenario(str(write(tmp_path, "gs", text)), set={"f.end_time": 4 / 128}))
    full = simulate(load_scenario(str(write(tmp_path, "gs", text))))
    assert ended.summary["status"] == "terminated" and ended.summary["simulated_until"] == 4 / 128
    assert len(ended.time) == 5
    for name in full.signals:
        assert np.array_equal(ended[name], full[name][:5]), name


# ------------------------------------------------------------------ Integer and Boolean connections
def test_integer_and_boolean_outputs_connected_to_inputs(fmus, tmp_path):
    first = 3
    text = (simulation(0.25, "1/64") + instance("counter", fmus / "StepCounter.fmu", "1/64", f"first = {first}")
            + instance("reader", fmus / "CountConsumer.fmu", "1/32")
            + connection("counter.count", "reader.n_in") + connection("counter.odd", "reader.flag_in"))
    out = tmp_path / "o"
    assert main(["run", str(write(tmp_path, "counting", text)), "--out", str(out)]) == 0
    names, data = results(out)
    assert names == ["time", "counter.count", "counter.odd", "reader.total", "reader.n_seen", "reader.flag_seen",
                     "reader.n_in", "reader.flag_in"]
    col = {n: data[:, k] for k, n in enumerate(names)}
    j = np.arange(len(data))                       # rows every 1/64 s: the counter's steps
    assert np.array_equal(col["time"], j / 64)
    assert np.array_equal(col["counter.count"], first + j)
    assert np.array_equal(col["counter.odd"], (first + j) % 2)
    # Jacobi: the reader at its points 2m/64 (m = 0..7, before the stop) reads the count
    # published at 2m/64 (first + 2m); its outputs of the step from 2m/64 are stamped (2m + 2)/64
    applied = first + 2 * np.minimum(j // 2, 7)
    assert np.array_equal(col["reader.n_in"], applied) and np.array_equal(col["reader.flag_in"], applied % 2)
    last = j // 2 - 1                              # the reader's last step ended by row j (-1: none)
    assert np.array_equal(col["reader.n_seen"], np.where(last >= 0, first + 2 * last, -1))
    assert np.array_equal(col["reader.flag_seen"], np.where(last >= 0, (first + 2 * last) % 2, 0))
    assert np.array_equal(col["reader.total"], [sum(first + 2 * i for i in range(m + 1)) for m in last])
    s = summary(out)
    assert s["not_recorded"]["signals"] == ["counter.label"] and "String" in s["not_recorded"]["note"]


def test_integer_and_boolean_outputs_alone_equal_fmpy(fmus, tmp_path):
    fmu = fmus / "StepCounter.fmu"
    res = simulate(load_scenario(str(write(tmp_path, "c", simulation(0.5, "1/64") + instance("c", fmu, "1/64",
                                                                                               "first = 7")))))
    theirs = fmpy.simulate_fmu(str(fmu), stop_time=0.5, output_interval=1 / 64, start_values={"first": 7})
    assert np.array_equal(res.time, theirs["time"])
    assert np.array_equal(res["c.count"], theirs["count"]) and np.array_equal(res["c.odd"], theirs["odd"])


def test_mismatched_types_are_refused_together(fmus, tmp_path, capsys):
    text = (simulation(0.25, "1/64") + instance("counter", fmus / "StepCounter.fmu", "1/64")
            + instance("d", fmus / "Dahlquist.fmu", "1/64") + instance("reader", fmus / "CountConsumer.fmu", "1/64")
            + connection("counter.count", "reader.flag_in") + connection("d.x", "reader.n_in"))
    assert main(["run", str(write(tmp_path, "bad", text)), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2 problems" in err[0]
    assert "connections[1]: 'counter.count' is Integer but 'reader.flag_in' is Boolean" in err[0]
    assert "connections[2]: 'd.x' is Real but 'reader.n_in' is Integer" in err[0]


# ------------------------------------------------------------------ initialisation
def test_inputs_get_their_producers_initial_outputs_before_the_first_step(fmus, feedstop, tmp_path):
    """x0 = 1.5 reaches f1.u and, through f1.y = k1 u, f2.u before the first step: the row
    at t = 0 shows y = k u from the initial inputs (FeedStop computes y on every get).
    f2 comes before f1 in the file: the exchange follows the connections (d, f1, f2)."""
    k_d, x0, k1, k2 = -2.0, 1.5, 3.0, 0.5
    text = (simulation("1/16") + instance("d", fmus / "Dahlquist.fmu", "1/128", f"k = {k_d}, x0 = {x0}")
            + instance("f2", feedstop, "1/128", f"k = {k2}") + instance("f1", feedstop, "1/128", f"k = {k1}")
            + connection("d.x", "f1.u") + connection("f1.y", "f2.u"))
    res = simulate(load_scenario(str(write(tmp_path, "init", text))))
    assert res["f1.y"][0] == k1 * x0 and res["f2.y"][0] == k2 * (k1 * x0)
    assert res["f1.u"][0] == x0 and res["f2.u"][0] == k1 * x0
    # later rows (Jacobi): y published at t_n + h is k u(t_n), u(t_n) the producer's output at t_n
    x = [x0]
    for _ in range(len(res.time) - 1):
        x.append(x[-1] * math.exp(k_d * H))        # the FMU's own recursion
    assert np.array_equal(res["d.x"], x)
    assert np.array_equal(res["f1.y"][1:], k1 * np.array(x[:-1]))
    assert np.array_equal(res["f1.s"][1:], np.cumsum(np.array(x[:-1]) * H))


# ------------------------------------------------------------------ the last completed point
def test_the_row_of_the_last_completed_point_is_kept_after_a_failure(fmus, tmp_path):
    from pythonfmu.builder import FmuBuilder
    FmuBuilder.build_FMU(DATA / "FaultyActuator.py", dest=tmp_path)
    """The failing step starts at 0.5 s, an output point: its row is written (the last row
    used to be 0.49 s). From 0.501 s, between output points, the row stays at 0.5 s: the
    failed actuator's outputs at 0.501 s were never fetched (nobody reads them) and it
    accepts no call after its error."""
    for fail_time, at in ((0.5, 0.5), (0.5005, 0.501)):
        text = (simulation(1.0, 0.01) + instance("d", fmus / "Dahlquist.fmu", 0.001)
                + instance("a", tmp_path / "FaultyActuator.fmu", 0.001, f"fail_time = {fail_time}, fail_mode = 1")
                + connection("d.x", "a.u_cmd"))
        res = simulate(load_scenario(str(write(tmp_path, "fault", text))))
        assert res.summary["status"] == "failed" and f"t = {at:g} s" in res.summary["error"]
        assert res.summary["simulated_until"] == res.time[-1] == 0.5 and res.time[-2] == 0.49
        assert math.isclose(res["d.x"][-1], math.exp(-0.5), rel_tol=1e-13)   # x(0.5 s), closed form e^(k t)


class _Counting:
    """A mock slave: output = number of steps done; asks to stop (as Ctrl-C does) in its
    step from ``stop_at`` s, which it completes."""

    def __init__(self, stop_at=None):
        self.n, self.stop_at, self.inputs = 0, stop_at, []

    def set_inputs(self, values):
        self.inputs = values

    def do_step(self, t, h):
        if self.stop_at is not None and t >= self.stop_at:
            interrupts.requested = True
        self.n += 1

    def get_outputs(self):
        return [float(self.n)]

    def set_value(self, name, value):
        pass


def test_an_interrupt_keeps_the_row_of_the_last_completed_point():
    rows = []
    a = Node("a", _Counting(), 2, 0, [], ["n"], [0.0])
    b = Node("b", _Counting(stop_at=0.6), 1, 0, ["n_in"], ["n"], [0.0])
    record = [("a.n", "out", 0, 0), ("b.n", "out", 1, 0), ("b.n_in", "in", 1, 0)]
    stepper = Stepper([a, b], [Link(0, 0, 1, 0)], 20, 10, record=record, record_ticks=range(0, 21, 5),
                      sink=lambda tick, values: rows.append((tick, values)))
    try:
        with pytest.raises(KeyboardInterrupt):
            stepper.run()
    finally:
        interrupts.requested = False
    assert stepper.time == 7            # the request is acted on between steps, after the round at 6
    stepper.record_stop()
    # rows at ticks 0 and 5, then at the point reached, 7: a's output ended by 7 is that of its
    # step ending at 6 (3 steps), b has done 7 steps (its outputs fetched now: nobody had read
    # them), and b's input at 7 is a's 3
    assert [t for t, _ in rows] == [0, 5, 7]
    assert rows[-1][1] == [3.0, 7.0, 3.0]


# ------------------------------------------------------------------ the FMI state of an instance
def test_an_instance_refuses_calls_its_state_does_not_allow(fmus):
    loaded = open_fmu(fmus / "EndRequest.fmu")
    inst = FmuInstance("e", loaded)
    try:
        with pytest.raises(FmuCallError, match="refused \\(the instance is created\\)"):
            inst.do_step(0.0, 0.1)
        inst.instantiate()
        with pytest.raises(FmuCallError, match="refused \\(the instance is instantiated\\)"):
            inst.do_step(0.0, 0.1)
        inst.initialize({"end_time": 0.15}, 0.0, 1.0)
        inst.bind([], ["y"])
        assert inst.state == "initialised"
        inst.do_step(0.0, 0.1)
        assert inst.get_outputs() == [0.1]
        with pytest.raises(EndRequested) as req:
            inst.do_step(0.1, 0.1)
        assert req.value.instance == "e" and req.value.time == 0.1 and inst.state == "terminated"
        for call in (lambda: inst.do_step(0.2, 0.1), inst.get_outputs, lambda: inst.set_value("end_time", 1.0)):
            with pytest.raises(FmuCallError, match="refused \\(the instance is terminated\\)"):
                call()
    finally:
        inst.close()
        loaded.close()
    assert inst.state == "freed"
    with pytest.raises(FmuCallError, match="refused \\(the instance is freed\\)"):
        inst.do_step(0.2, 0.1)


def test_a_failed_instance_gets_no_further_call(fmus, tmp_path):
    from pythonfmu.builder import FmuBuilder
    install_pythonfmu_guard()          # its exception must not reach pythonfmu's C++ side
    FmuBuilder.build_FMU(DATA / "FaultyActuator.py", dest=tmp_path)
    loaded = open_fmu(tmp_path / "FaultyActuator.fmu")
    inst = FmuInstance("a", loaded)
    try:
        inst.instantiate()
        inst.initialize({"fail_time": 0.0, "fail_mode": 1}, 0.0, 1.0)
        inst.bind(["u_cmd"], ["u"])
        with pytest.raises(FmuCallError, match="fmi2DoStep returned Discard"):   # an error logged: not an end request
            inst.do_step(0.0, 0.1)
        assert inst.state == "failed" and inst.dead
        for call in (lambda: inst.do_step(0.1, 0.1), lambda: inst.set_inputs([1.0]), inst.get_outputs):
            with pytest.raises(FmuCallError, match="refused \\(the instance is failed\\)"):
                call()
    finally:
        inst.close()
        loaded.close()


# ------------------------------------------------------------------ declared ranges
def _variable(name, vtype, causality="parameter", min=None, max=None):
    return SimpleNamespace(name=name, type=vtype, causality=causality, variability="fixed", min=min, max=max,
                           declaredType=None, start=None)


def test_parameter_values_outside_the_declared_range_are_refused_together():
    from orchestrator.cosim.scenario import scenario_from_dict
    doc = {"simulation": {"stop_time": 1.0},
           "instances": {"m": {"fmu": "m.fmu", "step_size": 0.1, "parameters": {"gain": 150.0, "count": -1, "ok": 5.0}}}}
    scn = scenario_from_dict(doc, "ranges")
    variables = {"gain": _variable("gain", "Real", min="0", max="100"), "count": _variable("count", "Integer", min="0"),
                 "ok": _variable("ok", "Real", min="0", max="10")}
    loaded = {"m": SimpleNamespace(variables=variables, md=SimpleNamespace(modelName="M"))}
    with pytest.raises(InputError) as err:
        check_system(scn, loaded)
    assert err.value.problems == [
        "instances.m.parameters.gain: 150.0 is outside the range [0, 100] that the FMU declares for 'gain'",
        "instances.m.parameters.count: -1 is outside the range [0, inf] that the FMU declares for 'count'"]


def test_a_range_of_the_c_fmu_is_named_on_the_command_line(feedstop, tmp_path, capsys):
    scn = write(tmp_path, "feed", simulation(1.0, 0.125) + instance("f", feedstop, "1/8"))
    assert main(["run", str(scn), "--set", "f.k=1000", "--set", "f.end_time=-1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "1000 is outside the range [0, 100] that the FMU declares for 'k'" in err
    assert "-1 is outside the range [0, inf] that the FMU declares for 'end_time'" in err


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("interval", ["15/10000", "1/1000"])
def test_the_rows_kept_after_an_interrupt_are_those_of_a_complete_run(fmu_dir, algorithm, interval):
    """sdof-paper (three FMUs at 0.1 ms and 1 ms) interrupted at 0.2 s, between output points
    (15/10000) or on one (1/1000): every row written, the one at the point reached
    included where every value there is known, equals the same instant of a complete run
    recorded at every step. Under Gauss-Seidel the actuator's input at 0.2 s is the
    controller's step from 0.2 s, which never ran: that row is left out."""
    from orchestrator.api import System, read_document
    from orchestrator.cosim.run import run
    from orchestrator.cosim.scenario import scenario_from_dict
    doc, name, source = read_document("sdof-paper")

    def scenario(every, stop):
        d = json.loads(json.dumps(doc))
        d["simulation"].update(output_interval=every, stop_time=stop, algorithm=algorithm)
        return scenario_from_dict(d, name, source)

    def stop_now(fraction):                  # called every 2000 macro steps (0.2 s here)
        interrupts.requested = True

    with System(scenario("1/10000", 0.25)) as system:
        full = run(system)
    with System(scenario(interval, 1.0)) as system:
        try:
            part = run(system, progress=stop_now)
        finally:
            interrupts.requested = False
    assert part.status == "interrupted"
    reached = 0.2 if algorithm == "jacobi" else (0.1995 if interval == "15/10000" else 0.199)
    assert part.time[-1] == reached
    k = np.searchsorted(full.time, part.time)
    assert np.array_equal(full.time[k], part.time)
    for signal in full.signals:
        assert np.array_equal(part.signals[signal], full.signals[signal][k]), signal


def test_instance_names_must_be_identifiers_all_refused_at_once():
    from orchestrator.cosim.scenario import scenario_from_dict
    doc = {"simulation": {"stop_time": 1.0},
           "instances": {name: {"fmu": "x.fmu", "step_size": 0.1} for name in ("a.b", "1st", "with-dash", "ok_2", "_x")}}
    with pytest.raises(InputError) as err:
        scenario_from_dict(doc, "names")
    rule = "is not an identifier: use letters, digits and '_', not starting with a digit"
    assert err.value.problems == [f"instances.{name}: instance name '{name}' {rule} (it is referred to as "
                                  "'instance.variable')" for name in ("a.b", "1st", "with-dash")]


@pytest.mark.parametrize("shared", [False, True])
def test_kept_fmus_are_extracted_once_and_again_when_the_file_changes(fmu_paths, tmp_path, monkeypatch, shared):
    """``FmuCache``: the same instance for an unchanged file (closing it keeps it), a new
    one for a rewritten file; extracted for this process (the cache off): the old folder
    removed then, none left after ``clear``; in the cache (``cosim.extracted``): the same
    folder for the same bytes, another for other bytes, all left for other processes."""
    import os
    import shutil
    import zipfile
    from orchestrator.cosim.fmu_access import FmuCache
    monkeypatch.setenv("PIPO_COSIM_FMU_CACHE", "on" if shared else "off")
    path = tmp_path / "IdealActuator.fmu"
    shutil.copy(fmu_paths["IdealActuator"], path)
    cache = FmuCache()
    first = cache.open(path)
    first.close()
    assert cache.open(path) is first and Path(first.unzip_dir).is_dir() and first.shared == shared
    path.write_bytes(fmu_paths["IdealActuator"].read_bytes() + b"")        # rewritten: a new modification time
    os.utime(path, ns=(1, 1))
    second = cache.open(path)
    assert second is not first and Path(second.unzip_dir).is_dir()
    assert Path(first.unzip_dir).exists() == shared and (second.unzip_dir == first.unzip_dir) == shared
    with zipfile.ZipFile(fmu_paths["IdealActuator"]) as zin, zipfile.ZipFile(path, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, zin.read(item))
        zout.writestr("documentation/changed.txt", "other bytes")
    os.utime(path, ns=(2, 2))
    third = cache.open(path)
    assert third.unzip_dir != second.unzip_dir and Path(second.unzip_dir).exists() == shared
    cache.clear()
    assert Path(third.unzip_dir).exists() == shared
    with pytest.raises(InputError, match="does not exist"):
        cache.open(tmp_path / "missing.fmu")


def test_sweep_points_reuse_their_fmus_and_give_the_same_rows(fmu_dir):
    """Two points run one after another in a process open each FMU once; their rows are
    those of points run on freshly extracted FMUs (the first point's row, again)."""
    from orchestrator.cosim import fmu_access
    from orchestrator.studies.sweep_exec import run_point
    fmu_access.KEPT_FMUS.clear()
    opened = []
    plain = fmu_access.open_fmu

    def counting(path, where=None):
        opened.append(Path(path).name)
        return plain(path, where)
    fmu_access.open_fmu, before = counting, fmu_access.open_fmu
    try:
        point = {"stop_time": "0.5", "set": {"controller.g1": "0.1"}}
        rows = [run_point("sdof-paper", point, "a"), run_point("sdof-paper", point, "b")]
    finally:
        fmu_access.open_fmu = before
        fmu_access.KEPT_FMUS.clear()
    assert sorted(opened) == ["IdealActuator.fmu", "PIPOController.fmu", "Plant1DOF.fmu"]
    same = {k: v for k, v in rows[0].items() if k not in ("point", "wall_time_s")}
    assert same == {k: v for k, v in rows[1].items() if k not in ("point", "wall_time_s")}
    assert rows[0]["status"] == "complete" and rows[0]["continuous_delay_margin_s"] is not None

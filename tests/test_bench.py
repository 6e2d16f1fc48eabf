"""Optimisations keep results bit for bit (stored slow-path results), and the benchmark runs."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from orchestrator import load_scenario
from orchestrator.api import System
from orchestrator.cosim import compiled_loop, native
from orchestrator.cosim.run import run

DATA = Path(__file__).parent / "data"
CASES = json.loads((DATA / "slow_path.json").read_text())


@pytest.mark.parametrize("loop", ["compiled", "python"])
@pytest.mark.parametrize("key", sorted(CASES))
def test_results_equal_the_stored_slow_path(fmu_dir, key, loop, monkeypatch):
    """tests/data/slow_path.npz was written by the master before its hot loop was optimised
    (commit "Bad input and faults ..."): every recorded value must be identical, with the
    loop in compiled code (``compiled_loop``) and in Python."""
    if loop == "compiled" and native._native is None:
        pytest.skip(native.describe())
    monkeypatch.setattr(compiled_loop, "ENABLED", loop == "compiled")
    stored = np.load(DATA / "slow_path.npz")
    case = dict(CASES[key])
    name = case.pop("name")
    with System(load_scenario(name, **case)) as system:     # the master alone
        res = run(system)
    assert res.extra["loop"] == ("python" if key == "jitter" else loop)     # jitter: always in Python
    assert np.array_equal(res.time, stored[f"{key}.time"])
    for sig in ("plant.x1", "actuator.u", "controller.u_cmd"):
        assert np.array_equal(res.signals[sig], stored[f"{key}.{sig}"]), sig


def test_bench_case_runs_and_reports(fmu_dir, tmp_path):
    from orchestrator.studies.bench import system_case, write_reports
    case = system_case("smoke", "sdof-paper", reps=1, stop=0.2, masters=False, log=None)
    assert case["macro_steps"] == 2000 and case["do_steps"] == 2000 + 200 + 2000
    for key in ("orchestrator", "floor", "floor-same-calls", "reference") + \
            (("floor-same-calls-compiled",) if native._native is not None else ()):
        assert case[key]["wall_s"] > 0 and case[key]["us_per_macro_step"] > 0
    assert "orchestrator-python" not in case          # with masters only
    # the traced orchestrator steps every instance as scheduled and skips calls the floor makes
    calls = case["calls"]["orchestrator"]
    assert calls["do_step"] == case["do_steps"]
    assert calls["get_outputs"] < 0.6 * case["do_steps"] and calls["set_inputs"] < 0.6 * case["do_steps"]
    report = {"machine": {"cpu": "x", "cores": 1, "python": "3"}, "reps": 1, "stop_time_s": 0.2,
              "systems": [case], "scaling": {"floors": [case]},
              "sweep": {"points": 1, "stop_time_s": 0.2, "workers_1": {"runs_per_minute": 1.0},
                        "workers_2": {"runs_per_minute": 2.0}, "speedup": 2.0}}
    write_reports(tmp_path, report)
    assert "| smoke | floor |" in (tmp_path / "bench.md").read_text()
    assert json.loads((tmp_path / "bench.json").read_text())["systems"][0]["system"] == "smoke"


def test_call_flags_reproduce_the_traced_calls(fmu_dir):
    """The same-calls floor makes exactly the sets and gets of a traced orchestrator run."""
    from orchestrator.studies.bench import call_flags, orchestrator_calls
    trace = orchestrator_calls(load_scenario("sdof-paper", stop_time=0.05, algorithm="jacobi"))
    sets, gets = call_flags(trace, 3)
    count = {name: sum(1 for _, n, _ in trace if n == name) for name in ("set_inputs", "do_step", "get_outputs")}
    assert [len(f) for f in sets] == [len(f) for f in gets] == [500, 50, 500]
    assert sum(map(sum, sets)) == count["set_inputs"] and sum(map(sum, gets)) == count["get_outputs"]
    assert count["do_step"] == 1050 and count["get_outputs"] < count["do_step"]


def test_targets_read_the_report():
    """bench_targets: each target's measured ratio taken from its place in the report and
    judged against its limit (the numbers here are made up; the rule is what is tested)."""
    from orchestrator.studies.bench_targets import targets
    report = {"end_to_end": {"cases": [{"case": "run sdof-paper", "over_loop": 1.25, "beyond_loop": 0.25},
                                       {"case": "run mdof-paper", "over_loop": 1.6, "beyond_loop": 0.6},
                                       {"case": "loop alone mdof-paper", "over_loop": 1.4, "beyond_loop": 0.4},
                                       {"case": "FMUs' start + loop mdof-paper", "over_loop": 1.2, "beyond_loop": 0.2},
                                       {"case": "sweep point sdof-paper", "over_loop": 1.08, "beyond_loop": 0.08}],
                             "light": {"--help": {"import_s": 0.05}}},
              "fmu_calls": [{"fmu": "Plant1DOF", "get_real_ratio": 0.9, "set_real_ratio": 1.6, "do_step_ratio": 1.9}],
              "systems": [{"system": "sdof-paper single-rate 1e-4", "orchestrator_over_floor_same_calls": 1.1,
                           "orchestrator_over_ecos-1core": 1.2}]}
    met = {r["target"]: r["met"] for r in targets(report)}
    assert met["`run sdof-paper` at most 1.3x its stepping loop"] is True
    assert met["`run mdof-paper` at most 1.3x its stepping loop"] is False
    assert met["a sweep point's time beyond its loop at most 10 % of it"] is True
    assert met["`pipo-cosim --help` under 0.3 s of import"] is True
    assert met["Plant1DOF fmi2SetReal at most 1.5x the empty FMU's"] is False
    assert met["Plant1DOF fmi2DoStep at most 2x the empty FMU's"] is True
    assert met["single-rate at most 1.0x Ecos pinned to one core"] is False
    measured = {r["target"]: r["measured"] for r in targets(report)}
    assert measured["`run mdof-paper` at most 1.3x its stepping loop"] == ("1.60x (the loop alone in a new process: 1.40x; "
                                                                          "the FMUs' start with no master, plus the loop: 1.20x)")
    assert measured["`run sdof-paper` at most 1.3x its stepping loop"] == "1.25x"


def test_the_loop_alone_is_a_new_process_that_only_steps(fmu_dir):
    """end_to_end.loop_alone_case: the floor under run's ratio, a new process that imports
    what run imports before its loop, steps the same loop and ends: its loop time is the
    run's, its phases import, set-up and loop only (a short run: 0.2 s simulated)."""
    from orchestrator.studies.end_to_end import loop_alone_case
    case = loop_alone_case("sdof-paper", 0.2)
    assert set(case["timing"]) == {"import_s", "setup_s", "loop_s", "total_s"}
    t = case["timing"]
    assert 0 < t["loop_s"] < case["command_s"] and t["import_s"] + t["setup_s"] + t["loop_s"] < case["command_s"]
    assert loop_alone_case("no-such-scenario")["error"].startswith("exit status 1")


def test_the_fmus_start_alone_imports_no_numpy_and_adds_the_loop(fmu_dir):
    """end_to_end.fmus_start_case: a new process that only starts and frees the scenario's
    FMUs through the master's FMU layer, numpy never imported; ``with_loop`` adds the loop
    of the same repetition's loop alone, so its ratio is (start + loop) / loop."""
    from orchestrator.studies.end_to_end import fmus_start_case, scenario_fmus, with_loop
    stop, fmus = scenario_fmus("sdof-paper")
    assert stop == 10.0 and [Path(f).name for f in fmus] == ["Plant1DOF.fmu", "PIPOController.fmu",
                                                              "IdealActuator.fmu"]
    start = fmus_start_case(stop, fmus)
    assert start["numpy"] is False and 0 < start["timing"]["setup_s"] < start["command_s"]
    floor = with_loop(start, {"loop_s": 0.5, "command_s": 0.7})
    assert floor["command_s"] == start["command_s"] + 0.5 and floor["loop_s"] == 0.5 and floor["numpy"] is False
    assert with_loop(start, {"error": "the run ended failed"}) == {"error": "the run ended failed"}
    assert fmus_start_case(stop, ["no-such.fmu"])["error"].startswith("exit status 1")


def test_import_seconds_sums_the_top_level_imports():
    """end_to_end.import_seconds on a -X importtime log: nested imports are inside their
    parent's cumulative time and not counted again."""
    from orchestrator.studies.end_to_end import import_seconds
    log = ("import time: self [us] | cumulative | imported package\n"
           "import time:       100 |        100 |   encodings.utf_8\n"
           "import time:       200 |        300 | encodings\n"
           "import time:      1000 |      40000 |     numpy._core\n"
           "import time:      5000 |      50000 | numpy\n")
    assert import_seconds(log) == 0.0503


def test_the_compiled_floor_replays_every_traced_call(fmu_dir):
    """``replay_tape`` keeps every traced call in order; ``replay_calls`` makes them all on
    fresh instances (the count it returns) and refuses a tape that does not fit the FMUs."""
    if native._native is None:
        pytest.skip(native.describe())
    from orchestrator.studies.bench import _floor_compiled, orchestrator_calls, replay_tape
    scn = load_scenario("sdof-paper", stop_time=0.05, algorithm="jacobi")
    trace = orchestrator_calls(scn)
    ops, values = replay_tape(trace)
    assert len(ops) == 3 * len(trace) and list(ops[:3]) == [{"set_inputs": 0, "do_step": 1, "get_outputs": 2}[
        trace[0][1]], trace[0][0], 0]
    steps = [k for k in range(len(trace)) if trace[k][1] == "do_step"]
    assert [values[ops[3 * k + 2]:ops[3 * k + 2] + 2].tolist() for k in steps[:3]] == \
        [list(trace[k][2]) for k in steps[:3]]
    assert _floor_compiled(scn, (ops, values)) > 0
    with pytest.raises(ValueError, match="malformed"):
        native._native.replay_calls(np.array([1, 0, 0, 0, 0, 5, 5], dtype=np.int64), ops, values)

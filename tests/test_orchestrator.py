"""The orchestrator with the real FMUs: the paper's SDOF figures, convergence, swaps, CLI."""
from __future__ import annotations

import json
import re
import subprocess
import sys

from pathlib import Path

import numpy as np
import pytest

from orchestrator import load_scenario, simulate
from orchestrator.api import System
from orchestrator.cli import main
from orchestrator.cosim.errors import InputError


@pytest.fixture(scope="module")
def paper_run(fmu_dir):
    return simulate(load_scenario("sdof-paper"))


def test_sdof_paper_damping_matches_the_paper(paper_run):
    # paper, Fig. 5-6 and its results table: controlled damping 0.107 (logarithmic decrement)
    s = paper_run.summary
    assert s["status"] == "complete" and s["stable"]
    assert s["damping_ratio"] == pytest.approx(0.107, abs=0.005)
    assert s["steps"] == {"plant": 100000, "controller": 10000, "actuator": 100000}
    assert s["reference"]["max_abs_error"] < 0.01 * s["peak_abs"]


def test_sdof_paper_uncontrolled_damping(fmu_dir):
    # paper: uncontrolled damping 0.010 (zeta = 0.01 by construction, eq. 2)
    r = simulate(load_scenario("sdof-paper", set={"controller.g1": 0.0}, stop_time=20))
    assert r.summary["damping_ratio"] == pytest.approx(0.010, abs=0.002)


def test_reference_damping_matches_the_closed_loop_roots(paper_run):
    """The continuous reference decays as the slowest root of eq. (8) predicts."""
    wn, z, zf, g = 20.1, 0.01, 0.3, 0.1
    roots = np.roots([1, 2 * (z + zf) * wn, 2 * (1 + 2 * (1 - g) * z * zf) * wn ** 2,
                      2 * (1 - g) * (z + zf) * wn ** 3, (1 - g) * wn ** 4])
    slow = roots[np.argmax(roots.real)]
    from orchestrator.pipo.analysis import positive_peaks
    times, amps = positive_peaks(paper_run.reference["time"], paper_run.reference["plant.x1"], start=3.0)
    decay_rate = -np.polyfit(times, np.log(amps), 1)[0]        # 1/s, after the faster mode died out
    assert decay_rate == pytest.approx(-slow.real, rel=0.01)


def test_error_falls_as_the_controller_step_shrinks(fmu_dir):
    errors = []
    for h in ("1e-2", "5e-3", "1e-3", "1e-4"):
        r = simulate(load_scenario("sdof-paper", steps={"controller": h}, stop_time=3))
        errors.append(r.summary["reference"]["max_abs_error"])
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 1e-5


def test_servo_in_place_of_the_ideal_actuator(fmu_dir, paper_run):
    r = simulate(load_scenario("sdof-servo"))
    assert r.summary["status"] == "complete"
    assert r.summary["instances"]["actuator"]["fmu"] == "ServoActuator"
    diff = np.max(np.abs(r["actuator.u"] - paper_run["actuator.u"]))
    assert diff > 1e-6                       # the servo lags the command: a different result
    assert r.summary["damping_ratio"] == pytest.approx(paper_run.summary["damping_ratio"], abs=0.02)


def test_switch_on_at_4_s(fmu_dir):
    r = simulate(load_scenario("sdof-switch-on"))
    t, u = r.time, r["controller.u_cmd"]
    assert np.all(u[t < 4.0] == 0.0) and np.max(np.abs(u[t > 4.05])) > 0
    assert r.summary["damping_ratio"] == pytest.approx(0.11, abs=0.01)   # controlled after 4 s
    assert r.summary["reference"]["max_abs_error"] < 0.02 * r.summary["peak_abs"]


def test_force_pulse_event_and_reference(fmu_dir, tmp_path):
    scn = tmp_path / "pulse.toml"
    text = open(load_scenario("sdof-paper").source).read()
    text = text.replace("parameters = { v1_start = 1.0 }", "")
    text += '\n[[events]]\ntime = 0.5\nduration = 0.01\nset = { "plant.d1" = 100.0 }\n'
    scn.write_text(text)
    r = simulate(load_scenario(scn))
    assert np.all(r["plant.x1"][r.time < 0.5] == 0.0)
    assert np.max(np.abs(r["plant.x1"])) > 1e-3
    assert r.summary["reference"]["max_abs_error"] < 0.02 * r.summary["peak_abs"]


def test_api_overrides_and_bad_overrides(fmu_dir):
    scn = load_scenario("sdof-paper", set={"controller.g1": "0.2"}, delays={"actuator.u_cmd": 0.002})
    assert scn.instances["controller"].parameters["g1"] == 0.2
    assert next(c for c in scn.connections if c.dst == "actuator.u_cmd").delay == pytest.approx(0.002)
    with pytest.raises(InputError) as err:     # found with the file's problems, when the FMUs are opened
        System(load_scenario("sdof-paper", set={"controler.g1": 1}, steps={"plantt": "1e-3"}))
    assert "did you mean 'controller'" in str(err.value) and "did you mean 'plant'" in str(err.value)
    with pytest.raises(InputError) as err:     # each named as written, not by the file's key; a bad
        System(load_scenario("sdof-paper", steps={"plant": "-1"}, stop_time="0",   # stop time hides no other
                             set={"controller.g9": 1}))
    assert err.value.where == "load_scenario's overrides"         # the script's keywords, not the command line's
    assert "steps={'plant': '-1'}: must be > 0 s" in str(err.value)
    assert "stop_time='0': must be > 0 s" in str(err.value)
    assert "set={'controller.g9': 1}" in str(err.value) and "has no parameter 'g9'" in str(err.value)


def test_cli_run_writes_results_and_show_prints_the_loop_delay(fmu_dir, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "sdof-paper", "--stop-time", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    for key in ("scenario", "stop_time", "instances", "connections", "loop_delay_s", "damping_ratio",
                "peak_abs", "stable", "reference", "wall_time_s", "steps"):
        assert key in summary
    assert summary["reference"]["max_abs_error"] >= 0 and (out / "plot.png").stat().st_size > 1000
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "plant.x1" in header and "controller.x" in header and "actuator.u" in header
    assert f"loop delay: {summary['loop_delay_s'] * 1e3:.4g} ms" in printed


def test_cli_bad_input_is_one_line_and_exit_2(fmu_dir, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[simulation]\nstop_tme = 1\n[instances.plant]\nfmu = "Plant1DOF"\nstep_size = -1\n')
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "stop_tme" in lines[0] and "did you mean 'stop_time'" in lines[0] and "step_size" in lines[0]


def test_unknown_port_and_unconnected_actuator_are_reported_together(fmu_dir, tmp_path):
    text = open(load_scenario("sdof-paper").source).read()
    text = text.replace('to = "controller.x"', 'to = "controller.xx"').replace('to = "actuator.u_cmd"', 'to = "actuator.du_cmd"', 1)
    path = tmp_path / "ports.toml"
    path.write_text(text)
    from orchestrator.api import System
    with pytest.raises(InputError) as err:
        System(load_scenario(path))
    text = str(err.value)
    assert "no variable 'xx'" in text and "did you mean 'x'" in text
    assert "already connected" in text and "u_cmd' is not connected" in text


def test_an_actuator_outside_the_loop_is_run_as_given(fmu_dir, tmp_path):
    """The actuator contract binds the actuator that drives the plant: an actuator alone
    (no PIPO system) and a spare one beside the loop's run with their u_cmd left free."""
    from orchestrator.api import System
    alone = tmp_path / "alone.toml"
    alone.write_text('[simulation]\nstop_time = 0.01\n\n[instances.act]\nfmu = "IdealActuator"\nstep_size = 1e-3\n')
    assert simulate(load_scenario(str(alone))).summary["status"] == "complete"
    spare = tmp_path / "spare.toml"
    spare.write_text(open(load_scenario("sdof-paper").source).read().split("# Expectations")[0].replace(
        "[[connections]]", '[instances.spare]\nfmu = "IdealActuator"\nstep_size = 1e-4\n\n[[connections]]', 1))
    with System(load_scenario(str(spare), stop_time="0.01")):
        pass


def test_what_drives_the_plant_in_a_loop_meets_the_actuator_contract(fmu_dir, tmp_path):
    """In sdof-paper, a second PIPOController in the actuator's place, fed by the controller
    (no u_cmd input, no u or du outputs): refused, naming what it lacks and what it has (the
    theory would take it for an ideal actuator without a word). An Excitation driving the
    plant while the controller only reads it is no loop: run as given."""
    from orchestrator.api import System
    text = open(load_scenario("sdof-paper").source).read().split("# Expectations")[0]
    path = tmp_path / "driver.toml"
    path.write_text(text.replace('fmu = "IdealActuator"', 'fmu = "PIPOController"').replace(
        'to = "actuator.u_cmd"', 'to = "actuator.x"').replace('to = "actuator.du_cmd"', 'to = "plant.d1"')
        .replace('from = "actuator.u"', 'from = "actuator.u_cmd"').replace('from = "actuator.du"', 'from = "actuator.du_cmd"'))
    with pytest.raises(InputError) as err:
        System(load_scenario(str(path)))
    said = str(err.value)
    assert "instances.actuator: 'actuator' (PIPOController) drives 'plant.u' but does not meet the actuator contract" \
        in said
    assert "no Real input 'u_cmd' (m; its Real inputs: x)" in said
    assert "no Real output 'u' (m; its Real outputs: du_cmd, u_cmd, u_mode1" in said and "no Real output 'du'" in said
    shaker = tmp_path / "shaker.toml"
    shaker.write_text(text.replace('fmu = "IdealActuator"', 'fmu = "Excitation"').replace(
        '[[connections]]\nfrom = "controller.u_cmd"\nto = "actuator.u_cmd"\n', "").replace(
        '[[connections]]\nfrom = "controller.du_cmd"\nto = "actuator.du_cmd"\n', "")
        .replace('from = "actuator.u"', 'from = "actuator.y"').replace('from = "actuator.du"', 'from = "actuator.dy"'))
    with System(load_scenario(str(shaker))):
        pass


def test_a_plant_whose_du_is_not_connected_is_modelled_so_by_the_sampled_loop(fmu_dir, tmp_path):
    """sdof-paper without actuator.du -> plant.du: the damper c1 sees no actuator rate. The
    continuous models are said not to describe it; the sampled model leaves du out, and its
    least damping is the co-simulation's (0.1139 against 0.1105 with du)."""
    from orchestrator.api import System
    from orchestrator.pipo.theory import analyze_system, model_warnings
    text = open(load_scenario("sdof-paper").source).read().split("# Expectations")[0]
    path = tmp_path / "nodu.toml"
    path.write_text(text.replace('[[connections]]\nfrom = "actuator.du"\nto = "plant.du"\n', ""))
    with System(load_scenario(str(path))) as system:
        assert any("'plant.du' is not connected" in w for w in model_warnings(system))
    s = simulate(load_scenario(str(path))).summary
    v = s["theory"]["verdict"]
    assert v["model"] == "sampled" and v["latency_du_s"] is None and "du not fed by the loop" in v["reason"]
    assert s["modal_fit"]["dominant_damping"] == pytest.approx(v["least_damping"], rel=1e-3)
    with System(load_scenario("sdof-paper")) as system:      # with du fed: another loop
        assert abs(analyze_system(system)["verdict"]["least_damping"] - v["least_damping"]) > 2e-3


def test_a_loop_held_at_its_command_limit_is_not_stable(fmu_dir, paper_run, capsys):
    """g1 = 1.5, beyond eq. (9): the linear loop has a growing real root, the controller's
    command sits at u_limit = 1 m and x1 swings between about +-2 m, a limit cycle whose
    envelope stays level. Not stable (summary._decays), the time at the limit said
    (command_limit), the continuous reference said to grow; sdof-paper's own run decays,
    never touches its limit, and its reference does not grow."""
    from orchestrator.studies.sweep_exec import _least
    r = simulate(load_scenario("sdof-paper", set={"controller.g1": 1.5}))
    s = r.summary
    assert s["status"] == "complete" and s["stable"] is False
    assert s["theory"]["verdict"]["stable"] is False and _least(s["theory"]["closed_loop_modes"]) == -1.0
    held = s["command_limit"]
    assert held["u_limit_m"] == 1.0 and held["share"] > 0.5 and 0 < held["from_s"] < 1.0
    assert np.isclose(np.max(np.abs(r["controller.u_cmd"])), 1.0) and s["peak_abs"] > 1.5
    assert s["reference"]["grows"] is True
    p = paper_run.summary
    assert p["stable"] is True and p["command_limit"]["share"] == 0.0 and p["command_limit"]["from_s"] is None
    assert p["reference"]["grows"] is False


def test_an_event_on_u_limit_is_the_limit_in_force(fmu_dir, tmp_path):
    """command_limit judges each row by the limit in force: sdof-paper with u_limit set to
    1 mm at 0.5 s (its command is still above that there): at the limit from there, never
    before."""
    scn = tmp_path / "limit.toml"
    text = open(load_scenario("sdof-paper").source).read()
    scn.write_text(text + '\n[[events]]\ntime = 0.5\nset = { "controller.u_limit" = 0.001 }\n')
    r = simulate(load_scenario(scn, stop_time=2))
    held = r.summary["command_limit"]
    assert held["u_limit_m"] == 1.0 and held["from_s"] >= 0.5 and held["share"] > 0.0
    assert np.all(np.abs(r["controller.u_cmd"][r.time >= 0.501]) <= 0.001)
    assert np.max(np.abs(r["controller.u_cmd"][r.time < 0.5])) > 0.001


def test_an_fmu_of_ones_own_named_or_misspelt_is_told_where_it_is(fmu_dir, tmp_path):
    """fmu = "Mine" with Mine.fmu beside the scenario: the line to write; a misspelt path:
    where it was looked for and the .fmu file of that folder meant."""
    import shutil
    from orchestrator.api import System
    shutil.copy(fmu_dir / "IdealActuator.fmu", tmp_path / "Mine.fmu")
    text = open(load_scenario("sdof-paper").source).read().split("# Expectations")[0]
    for spec, said in (("Mine", f"{tmp_path / 'Mine.fmu'} is beside the scenario: write fmu = \"Mine.fmu\""),
                       ("Mein.fmu", f"FMU file '{tmp_path / 'Mein.fmu'}' does not exist; did you mean "
                                    f"'{tmp_path / 'Mine.fmu'}'?")):
        path = tmp_path / "s.toml"
        path.write_text(text.replace('fmu = "IdealActuator"', f'fmu = "{spec}"'))
        with pytest.raises(InputError) as err:
            System(load_scenario(str(path)))
        assert said in str(err.value), spec


def test_a_connected_input_given_a_value_is_refused(fmu_dir):
    """--set actuator.u_cmd=1 mm: the connection from the controller sets it before every
    step, so the value would never be used (an event doing the same is refused too); an
    unconnected input (a constant force on the floor) is taken."""
    from orchestrator.api import System
    with pytest.raises(InputError) as err:
        System(load_scenario("sdof-paper", set={"actuator.u_cmd": 1e-3}))
    assert "'actuator.u_cmd' is a connected input: the connection sets it before every step" in str(err.value)
    with System(load_scenario("sdof-paper", set={"plant.d1": 1e-3})):
        pass


def test_a_servo_sub_step_too_short_for_its_step_is_refused_before_the_run(fmu_dir):
    """internal_step = 1e-10 s at the servo's 0.1 ms step is 1e6 sub-steps a step: refused
    with the other parameters' problems, before anything steps (it failed at t = 0)."""
    from orchestrator.api import System
    with pytest.raises(InputError) as err:
        System(load_scenario("sdof-servo", set={"actuator.internal_step": 1e-10}))
    assert "internal_step = 1e-10 s makes 1000000 sub-steps of a communication step of 0.0001 s" in str(err.value)


def test_a_window_shorter_than_the_loops_slowest_mode_is_not_judged(fmu_dir):
    """g1 = 0.9 brings a loop mode down to 0.73 Hz (below the chain's 3.2 Hz): 1.2 s of it
    is not judged (it was 'does not decay'); a run an FMU ends early is judged on what it
    recorded (summary._decays took only complete runs)."""
    from orchestrator.pipo.summary import _decays
    s = simulate(load_scenario("sdof-paper", set={"controller.g1": 0.9}, stop_time=1.2)).summary
    assert s["stable"] is None and "(1.38 s at 0.726 Hz)" in s["stable_not_judged"]
    t = np.linspace(0.0, 6.0, 6001)
    x = np.exp(-0.5 * t) * np.cos(2 * np.pi * 3.2 * t)
    assert _decays("terminated", t, x, 0.0, {}) and _decays("complete", t, x, 0.0, {})
    assert not _decays("failed", t, x, 0.0, {})


def test_a_limit_cycle_at_the_command_limit_is_not_stable(fmu_dir):
    """g1 = 1000 (the sampled loop: spectral radius 1.196) holds u_cmd at u_limit for the
    whole run, x1 swinging about 2 m: its quarters' envelopes (2.18, 2.07, 2.18, 2.04 m)
    passed the 'still falling' test and the run read stable True. A command at its limit in
    the window's last quarter, and a decrement that finds the peaks rising, are not decay."""
    from orchestrator.pipo.summary import _decays
    s = simulate(load_scenario("sdof-paper", set={"controller.g1": 1000.0})).summary
    assert s["theory"]["verdict"]["stable"] is False
    assert s["command_limit"]["share"] > 0.99 and s["command_limit"]["until_s"] > 9.9
    assert s["stable"] is False
    t = np.linspace(0.0, 10.0, 10001)
    wobble = 2.0 + 0.07 * np.cos(2 * np.pi * 0.4 * t) - 0.01 * t       # a level envelope, wobbling 7 %
    x = wobble * np.sin(2 * np.pi * 3.0 * t)
    assert _decays("complete", t, x, 0.0, {})                            # the envelope test alone passes it
    assert not _decays("complete", t, x, 0.0, {}, limit_until=9.0)       # at the limit in the last quarter
    assert _decays("complete", t, x, 0.0, {}, limit_until=5.0)           # only before it
    assert not _decays("complete", t, x, 0.0, {"grows": True, "damping_ratio": None})
    # sdof-paper as published: stable, its command never at the limit
    assert simulate(load_scenario("sdof-paper", stop_time=5)).summary["stable"] is True


def test_a_forced_response_that_grows_is_not_bounded(fmu_dir):
    """Under ground motion 'stays bounded' took a last quarter within twice the earlier
    maximum: a response growing 1.9x a quarter passed. One rising quarter on quarter without
    slowing is not bounded; one that builds up to its steady state (rising by less and
    less) still is; over quarters of less than 4 periods of the slowest mode the two are not
    told apart, and the run is not judged. A loop grown until its command saturated
    (sdof-ground-sine at 120 ms: the sampled verdict UNSTABLE, x1 at 25 m) and a stable one
    held at a tight limit are not judged either: held at the limit, neither says whether
    the loop is stable."""
    from orchestrator.pipo.summary import _bounded
    t = np.linspace(0.0, 40.0, 40001)
    growing = np.exp(np.log(1.9) / 10.0 * t) * np.sin(2 * np.pi * 3.0 * t)      # 1.9x per 10 s quarter
    approaching = (1.0 - np.exp(-0.1 * t)) * np.sin(2 * np.pi * 3.0 * t)
    assert not _bounded("complete", t, growing, 0.0) and _bounded("complete", t, approaching, 0.0)
    s = simulate(load_scenario("sdof-ground-sine", delays={"controller.x": 0.12}, stop_time=60,
                               analysis_start=30)).summary
    assert s["theory"]["verdict"]["stable"] is False and s["command_limit"]["until_s"] == 60.0
    assert s["stable"] is None and "sat at its limit u_limit = 1 m" in s["stable_not_judged"]
    assert simulate(load_scenario("sdof-ground-sine")).summary["stable"] is True
    # over quarters of less than 4 periods a build-up (stable) and a growth (unstable) read alike:
    # neither is judged (they were: the build-up False, by the growth rule; the growth True)
    for g1, delays, stop in ((0.0, {}, 1), (0.1, {"controller.x": 0.12}, 3)):
        short = simulate(load_scenario("sdof-ground-sine", set={"controller.g1": g1}, delays=delays, stop_time=stop,
                                       analysis_start=0)).summary
        assert short["stable"] is None and "too short to tell a forced response's growth" in short["stable_not_judged"]


def test_a_modal_fit_over_less_than_a_period_of_the_slowest_mode_is_not_judged(fmu_dir):
    """sdof-paper's loop (theory: 0.1105 at 2.85 Hz, 0.1986 at 3.41 Hz; period 0.351 s):
    over 0.1 s the pencil fitted one mode of 0.056 at 3.19 Hz with a misfit of 4e-6, and the
    expectation on it failed as if the fit had measured it. It is kept, not judged, and the
    expectation on it fails as not computable; over 0.5 s the fit gives the theory's dampings."""
    short = simulate(load_scenario("sdof-paper", stop_time=0.1)).summary
    fit = short["modal_fit"]
    assert fit["dominant_damping"] is None and fit["modes"]
    assert "window of 0.1 s is shorter than 1 period of the slowest mode (0.351 s at 2.85 Hz)" in fit["not_judged"]
    said = {e["name"]: e for e in short["expectations"]}["modal fit recovers the theory"]
    assert said["passed"] is False and "not computable: modal fit not judged" in said["message"]
    judged = simulate(load_scenario("sdof-paper", stop_time=0.5)).summary
    theory = judged["theory"]["verdict"]["least_damping"]
    assert "not_judged" not in judged["modal_fit"]
    assert judged["modal_fit"]["dominant_damping"] == pytest.approx(theory, abs=1e-3)


def test_load_scenario_names_an_override_of_the_wrong_kind():
    """set= as a list, a misspelt keyword, a pattern string for output_variables: one TypeError
    naming it (an AttributeError inside the overrides, a TypeError naming an internal
    function, a pattern split into its characters)."""
    for kw, said in ((dict(set=[("controller.g1", 0.2)]), "set= takes a mapping"),
                     (dict(sets={}), "no override 'sets' (did you mean 'set'?)"),
                     (dict(output_variables="plant.x*"), "output_variables= takes a list of patterns")):
        with pytest.raises(TypeError, match=re.escape(said)):
            load_scenario("sdof-paper", **kw)


def test_a_scripts_bad_override_values_are_named_as_the_script_gave_them(fmu_dir):
    """A parameter the FMU does not have and a step that is no time, given to load_scenario:
    the InputError named them as command-line options (``command line: --set
    controller.gain1=0.2``), which a script never typed; now as its keywords."""
    from orchestrator.cosim.errors import InputError
    scn = load_scenario("sdof-paper", set={"controller.gain1": 0.2}, steps={"controller": "abc"})
    with pytest.raises(InputError) as info:
        simulate(scn)
    err = info.value
    assert err.where == "load_scenario's overrides"
    assert "set={'controller.gain1': 0.2}: 'controller' (PIPOController) has no parameter 'gain1' (did you mean " \
           "'g1'?)" in err.problems
    assert any(p.startswith("steps={'controller': 'abc'}: expected seconds") for p in err.problems)


def test_summary_json_has_the_warnings_run_prints(fmu_dir):
    """A script or CI job reading summary.json (or Result.summary) learned of a gain outside
    the paper's range only by reading stderr: the warnings are in the summary too."""
    s = simulate(load_scenario("sdof-paper", set={"controller.g1": 1.2}, stop_time=1)).summary
    assert any("1.2 is outside the PIPO stability range 0 < g < 1 (paper eq. 9)" in w for w in s["warnings"])
    assert "warnings" not in simulate(load_scenario("sdof-paper", stop_time=1)).summary


def test_a_loop_that_diverges_is_diverged_not_a_controller_fault(fmu_dir):
    """g1 = 1000 with no command limit: under Gauss-Seidel the plant's NaN reaches the
    controller's x in the step it is made, before a row records it. The controller refuses
    a sample that is not finite (held, with a warning): the run is 'diverged' at the plant's
    output, judged unstable, as before that refusal (which, failing the step, made it
    'failed', not judged); and no numpy overflow warning from the analysis of 1e304 m."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        s = simulate(load_scenario("sdof-paper", set={"controller.g1": 1000.0, "controller.u_limit": 1e308},
                                   stop_time=20)).summary
    assert s["status"] == "diverged" and s["error"].startswith("run diverged: plant.")
    assert s["stable"] is False


def test_the_run_without_control_zeroes_a_controller_whatever_its_file_is_named(fmu_paths, tmp_path):
    """--compare-uncontrolled found the controller by its file's name: the project's
    controller copied to myctrl.fmu kept its gains, and 'every g_i = 0' was the controlled
    run again. It is found by its model (and author)."""
    import shutil
    from orchestrator.pipo.builtin import scenario_source
    shutil.copy(fmu_paths["PIPOController"], tmp_path / "myctrl.fmu")
    text = Path(scenario_source("sdof-paper")).read_text()
    assert 'fmu = "PIPOController"' in text
    (tmp_path / "s.toml").write_text(text.replace('fmu = "PIPOController"', 'fmu = "myctrl.fmu"'))
    r = simulate(load_scenario(str(tmp_path / "s.toml"), stop_time=5), uncontrolled=True)
    controlled = r.summary["floors"]["plant"]["x1"]["rms_m"]
    free = r.summary["uncontrolled"]["floors"]["x1"]["rms_m"]
    assert free > 2.0 * controlled            # zeta 0.01 against 0.11 (paper Fig. 5)

"""Expectations in scenario files: measures against closed forms, pass and fail messages,
golden results, refusal before the run, ``pipo-cosim test`` with its JUnit report, and the
pytest plugin (through pytester)."""
from __future__ import annotations

import importlib.metadata
import json
import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.cosim import golden
from orchestrator.cosim.assess import evaluate
from orchestrator.cosim.errors import InputError
from orchestrator.cosim.measures import GENERAL, NotComputable, RunView, overshoot, settling_time
from orchestrator.cosim.scenario import parse_toml, scenario_from_dict
from orchestrator.pipo.builtin import SCENARIO_DIR

pytest_plugins = ["pytester"]

SDOF = (SCENARIO_DIR / "sdof-paper.toml").read_text().split("# Expectations")[0]


def scenario_text(expect: str, stop_time: float = 1.0) -> str:
    """sdof-paper (the paper's SDOF case, Fig. 5), shortened, with the given [[expect]] entries."""
    return SDOF.replace("stop_time = 10.0", f"stop_time = {stop_time}") + "\n" + expect


def write(path, expect: str, **kw):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(scenario_text(expect, **kw))
    return path


def bare_scenario(tmp_path, expect: list):
    """A checked scenario with no FMU behind it (measures and goldens need only its text)."""
    doc = {"simulation": {"stop_time": 1.0}, "instances": {"a": {"fmu": "a.fmu", "step_size": 0.01}}, "expect": expect}
    return scenario_from_dict(doc, "bare", tmp_path / "bare.toml")


# ------------------------------------------------------------------ measures, closed forms

def test_settling_time_of_an_exponential_decay():
    """x = e^(-t/tau): |x - x_end| <= 0.02 (1 - x_end) from t* = -tau ln(0.02 (1 - x_end) + x_end)."""
    tau, dt = 0.5, 1e-3
    t = np.arange(0, 10 + dt / 2, dt)
    x = np.exp(-t / tau)
    end = x[-1]
    exact = -tau * np.log(0.02 * (1 - end) + end)
    assert exact <= settling_time(t, x, 0.02) <= exact + dt


def test_a_response_still_ringing_at_the_end_does_not_settle():
    """A sine of constant amplitude is near its last sample just before the end: that is no
    settling (it was said to settle 5 ms before the end of any run); a decay that enters
    its band in the last 5 % of the run is not told apart from it."""
    t = np.arange(0, 1 + 1e-4 / 2, 1e-4)
    with pytest.raises(NotComputable, match="does not settle within 0.02 .* before the last 5 % of the run"):
        settling_time(t, 0.049 * np.sin(2 * np.pi * 2.85 * t), 0.02)
    late = np.exp(-t)      # in the band from t* = -ln(0.02 (1 - e^-1) + e^-1) = 0.966 s (the decay's closed form)
    with pytest.raises(NotComputable):
        settling_time(t, late, 0.02)
    end = np.exp(-1 / 0.2)                # settles at 0.725 s: before the last 5 %, as before
    assert settling_time(t, np.exp(-t / 0.2), 0.02) == pytest.approx(-0.2 * np.log(0.02 * (1 - end) + end), abs=2e-4)


def test_overshoot_of_a_second_order_step():
    """Unit step of wn^2 / (s^2 + 2 zeta wn s + wn^2): overshoot exp(-pi zeta / sqrt(1 - zeta^2))."""
    zeta, wn = 0.2, 5.0
    t = np.linspace(0, 30, 300001)
    wd = wn * np.sqrt(1 - zeta ** 2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta ** 2) * np.sin(wd * t))
    assert overshoot(y) == pytest.approx(np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2)), rel=1e-6)


def _view(scn, t, signals, status="complete", **summary):
    return RunView(t, signals, dict(summary, status=status), None, scn, {})


def test_an_expectation_that_passes_one_that_fails_and_one_not_computable(tmp_path):
    scn = bare_scenario(tmp_path, [
        {"what": "rms(a.y)", "approx": 2 / np.sqrt(2), "rtol": 1e-9},    # 2 sin over whole periods: 2 / sqrt 2
        {"what": "peak(a.y, 0.5)", "max": 1.5, "name": "peak late"},
        {"what": "overshoot(a.w)", "min": 0},
        {"what": "final(a.z)", "min": "peak(a.y)"}])
    t = np.arange(1000) / 1000
    signals = {"a.y": 2 * np.sin(2 * np.pi * 4 * t), "a.z": t, "a.w": np.zeros_like(t)}
    out = evaluate(scn.expectations, GENERAL, _view(scn, t, signals))
    assert [o["passed"] for o in out] == [True, False, False, False]
    assert out[1]["name"] == "peak late" and out[1]["value"] == pytest.approx(2, rel=1e-4)
    assert "peak(a.y, 0.5) = 1.99" in out[1]["message"] and "is above the maximum 1.5" in out[1]["message"]
    assert "not computable" in out[2]["message"] and "first and last samples are equal" in out[2]["message"]
    assert "final(a.z) = 0.999 is below the minimum peak(a.y) (= 1.99" in out[3]["message"]
    failed = evaluate(scn.expectations, GENERAL, _view(scn, t, signals, status="failed", error="boom"))
    assert all(not o["passed"] and "the run did not complete (failed: boom)" in o["message"] for o in failed)


def test_bounds_typed_with_a_unit_convert_to_the_unit_of_the_signal(tmp_path):
    """'5 mm' against a signal in m is 0.005 (an SI prefix), '50 %' of a dimensionless
    measure is 0.5; the outcome and its message carry the signal's unit, a bound that no
    longer converts (the signal's unit changed) is not computable, never compared."""
    scn = bare_scenario(tmp_path, [
        {"what": "peak(a.y)", "max": "2.5 mm", "min": "1500 um"},          # 2 mm: inside
        {"what": "peak(a.y)", "max": "1.9 mm"},                            # 2 mm: above
        {"what": "overshoot(a.w)", "max": "50 %"},                         # 0.25: inside
        {"what": "final(a.z)", "approx": "999 ms", "atol": 1e-9}])         # 0.999 s
    t = np.arange(1000) / 1000
    signals = {"a.y": 2e-3 * np.sin(2 * np.pi * 4 * t), "a.z": t, "a.w": np.minimum(1.25 * t / 0.5, 1 + 0.5 * (1 - t))}
    units = {"a.y": "m", "a.z": "s"}
    out = evaluate(scn.expectations, GENERAL, _view(scn, t, signals, units=units))
    assert [o["passed"] for o in out] == [True, False, True, True], [o["message"] for o in out]
    assert [o["unit"] for o in out] == ["m", "m", "-", "s"]
    assert out[0]["bound"] == ">= 1500 um (= 0.0015 m) and <= 2.5 mm (= 0.0025 m)"
    assert re.search(r"peak\(a\.y\) = 0\.00199\d* m is above the maximum 1\.9 mm \(= 0\.0019 m\)", out[1]["message"])
    assert out[2]["bound"] == "<= 50 % (= 0.5)"
    moved = evaluate(scn.expectations, GENERAL, _view(scn, t, signals, units={"a.y": "s", "a.z": "s"}))
    assert not moved[0]["passed"] and "'1500 um' does not convert to s" in moved[0]["message"]


def test_a_bound_whose_unit_does_not_convert_is_refused_before_the_run(fmu_dir, tmp_path, capsys):
    path = write(tmp_path / "units.toml", """
[[expect]]
what = "peak(plant.x1)"
max = "5 ms"
[[expect]]
what = "damping_ratio"
min = "10 mm"
[[expect]]
what = "peak_abs"
max = "60 mm"
[[expect]]
what = "loop_delay_s"
max = "2 ms"
[[expect]]
what = "peak(plant.x1)"
max = "loop_delay_s"
[[expect]]
what = "peak(plant.xx1)"
max = "1 mm"
[[expect]]
what = "peak(plant.x1)"
max = "1e400 mm"
""")
    assert main(["test", str(path)]) == 2
    err = capsys.readouterr().err
    assert "5 problems" in err
    assert "expect[1].max: '5 ms' does not convert to m, the unit of peak(plant.x1) (give m, or m with an SI " \
           "prefix such as mm or um);" in err         # Plant1DOF declares x1 in m; ms is a unit: no "did you mean"
    assert "expect[2].min: '10 mm' does not convert: damping_ratio has no unit" in err
    assert "expect[5].max: loop_delay_s is in s and peak(plant.x1) in m: the two do not compare" in err
    # a signal not recorded is said once, not also as one without a unit
    assert "'plant.xx1' is not a recorded signal (did you mean 'plant.x1'?)" in err and "has none to convert" not in err
    assert "expect[7].max: '1e400 mm': 1e400 is beyond the range of a float" in err


def test_tolerances_and_arguments_take_their_units_too(tmp_path):
    """atol in a prefixed unit ('0.5 mm' of a signal in m), rtol as a percentage, a time
    argument in ms or as a fraction, a band as a percentage: each the same outcome as the
    plain numbers it stands for (the signal a.y: 2 mm sin 4 Hz over 1 s)."""
    typed = [{"what": "peak(a.y)", "approx": "2 mm", "atol": "0.5 um"},
             {"what": "peak(a.y)", "approx": 0.002, "rtol": "0.01 %"},
             {"what": "peak(a.y, 500 ms)", "max": "2.1 mm"},
             {"what": "peak(a.y, 1/2)", "max": 0.0021},
             {"what": "settling_time(a.z, 5 %)", "max": 1}]
    plain = [{"what": "peak(a.y)", "approx": 0.002, "atol": 5e-7},
             {"what": "peak(a.y)", "approx": 0.002, "rtol": 1e-4},
             {"what": "peak(a.y, 0.5)", "max": 0.0021},
             {"what": "peak(a.y, 0.5)", "max": 0.0021},
             {"what": "settling_time(a.z, 0.05)", "max": 1}]
    t = np.arange(1000) / 1000
    signals = {"a.y": 2e-3 * np.sin(2 * np.pi * 4 * t), "a.z": np.exp(-5 * t)}
    outs = [evaluate(bare_scenario(tmp_path, entries).expectations, GENERAL,
                     _view(None, t, signals, units={"a.y": "m", "a.z": "m"})) for entries in (typed, plain)]
    assert [o["value"] for o in outs[0]] == [o["value"] for o in outs[1]]
    assert [o["passed"] for o in outs[0]] == [o["passed"] for o in outs[1]] == [True, True, True, True, True]
    assert outs[0][0]["bound"] == "2 mm (= 0.002 m) +- 5e-07 m"
    assert outs[0][1]["bound"] == "0.002 m +- 2e-07 m"                  # 0.01 % of 0.002 m: the % taken
    assert outs[0][2]["bound"] == "<= 2.1 mm (= 0.0021 m)"


def test_arguments_and_numbers_past_their_range_or_kind_are_refused_in_one_line(fmu_dir, tmp_path, capsys):
    """A time argument past a float (it was an internal error), a rate where a time is
    wanted (read_time's own words), an exponent too large to build (refused at once: 10 **
    10 ** 8 took minutes), an atol past a float; and a bad argument does not hide the same
    entry's bound in the wrong unit."""
    path = write(tmp_path / "range.toml", """
[[expect]]
what = "peak(plant.x1, 1e400 ms)"
max = 1
[[expect]]
what = "peak(plant.x1, 2 Hz)"
max = "5 s"
[[expect]]
what = "peak(plant.x1)"
max = "1e100000000 mm"
[[expect]]
what = "peak(plant.x1)"
approx = "50 mm"
atol = "1e400 mm"
[[expect]]
what = "loop_delay_s"
max = "1/2"
""")
    assert main(["test", str(path)]) == 2
    err = capsys.readouterr().err
    assert "internal error" not in err and "5 problems" in err
    assert "expect[1].what: peak(plant.x1, 1e400 ms): '1e400 ms' is beyond the range of a float" in err
    assert "expect[2].what: peak(plant.x1, 2 Hz): '2 Hz' is a rate, not a time" in err
    assert "expect[2].max: '5 s' does not convert to m, the unit of peak(plant.x1, 2 Hz)" in err
    assert "expect[3].max: '1e100000000 mm': 1e100000000 is beyond the range of a float" in err
    assert "expect[4].atol: '1e400 mm': 1e400 is beyond the range of a float" in err
    assert "expect[5]" not in err                                    # '1/2' s: a number, as an argument takes it


def test_a_signal_left_out_by_output_variables_is_said_so(fmu_dir, tmp_path, capsys):
    path = write(tmp_path / "left.toml", """
[[expect]]
what = "peak(actuator.u)"
max = "8 mm"
[[expect]]
what = "peak(plant.x1)"
max = "50 mmm"
[[expect]]
what = "peak(plant.x1)"
max = "60 mm"
min = "peak(plant.x1)"
""")
    assert main(["run", str(path), "--output-variables", "plant.x*", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "2 problems" in err
    assert ("expect[1].what: peak(actuator.u): 'actuator.u' is not recorded: output_variables leaves it out (add it "
            "there, or a pattern that matches it) (output_variables set by --output-variables plant.x*)") in err
    assert "'50 mmm' does not convert to m, the unit of peak(plant.x1) (give m, or m with an SI prefix such as mm " \
           "or um) (did you mean 'mm'?)" in err


def test_a_bound_typed_in_a_prefixed_unit_is_the_nearest_float_to_its_value(tmp_path):
    """'1.55 ms' is 0.00155 s exactly as typed, not 1.55 * 0.001 (0.0015500000000000002):
    a loop delay of 0.00155 s meets min = '1.55 ms' as it meets min = 0.00155; the approx
    band carries the unit."""
    scn = bare_scenario(tmp_path, [{"what": "final(a.t)", "min": "1.55 ms"}, {"what": "final(a.t)", "min": 0.00155},
                                   {"what": "final(a.t)", "approx": "1550 us", "atol": 1e-6}])
    t = np.arange(3) / 1000
    out = evaluate(scn.expectations, GENERAL, _view(scn, t, {"a.t": np.full(3, 0.00155)}, units={"a.t": "s"}))
    assert [o["passed"] for o in out] == [True, True, True], [o["message"] for o in out]
    assert out[2]["bound"] == "1550 us (= 0.00155 s) +- 1e-06 s"


def test_bad_expectations_are_refused_in_the_file_with_every_problem(tmp_path):
    doc = parse_toml(scenario_text("""
[[expect]]
wat = "stable"
[[expect]]
what = "damping_ratio"
mx = 0.1
[[expect]]
what = "peak(plant.x1"
max = 1
[[expect]]
what = "golden"
file = "g.csv"
min = 0
[[expect]]
what = "damping_ratio"
approx = 0.1
[[expect]]
what = "damping_ratio"
max = "0.1 0.2"
[[expect]]
what = "golden"
file = "g.csv"
tolerances = { "plant.*" = { rtool = 1e-6 } }
"""), "bad")
    with pytest.raises(InputError) as err:
        scenario_from_dict(doc, "bad")
    text = "\n".join(err.value.problems)
    assert "expect[1]: unknown key 'wat' (did you mean 'what'?)" in text
    assert "expect[1]: missing required key 'what'" not in text       # said once, as the misspelt key
    assert "expect[2]: unknown key 'mx' (did you mean 'max'?)" in text
    assert "expect[3].what: 'peak(plant.x1' is not a measure" in text
    assert "expect[4].min: a golden comparison takes file" in text
    assert "expect[5]: approx needs a tolerance" in text
    assert "expect[6].max: '0.1 0.2' is not a measure" in text         # neither a quantity nor a measure
    assert "expect[7].tolerances.plant.*: unknown key 'rtool' (did you mean 'rtol'?)" in text


# ------------------------------------------------------------------ golden results

def test_golden_match_and_mismatch_name_the_signal_and_the_time(tmp_path):
    scn = bare_scenario(tmp_path, [])
    t = np.linspace(0, 1, 101)
    signals = {"a.y": np.sin(7 * t) / 3, "a.z": np.exp(-t)}
    path = golden.write_golden(tmp_path / "g" / "a.csv", scn, {}, t, signals)
    stored = golden.read_golden(path)
    assert np.array_equal(stored.time, t) and all(np.array_equal(stored.signals[k], v) for k, v in signals.items())
    assert golden.compare(stored, t, signals).passed                  # exact: 17 digits read back bit for bit
    moved = {"a.y": signals["a.y"] + 1e-10, "a.z": signals["a.z"].copy()}
    moved["a.z"][37] += 2e-6
    cmp = golden.compare(stored, t, moved, atol=1e-9)
    assert not cmp.passed and cmp.largest == pytest.approx(2e-6, rel=1e-6)
    assert cmp.message.startswith("1 of 2 signals differ; the largest difference is a.z by 2e-06 at t = 0.37 s")
    assert golden.compare(stored, t, moved, atol=1e-9, tolerances=(("a.z*", 0.0, 1e-5),)).passed
    assert "time grids differ" in golden.compare(stored, t[:-1], {k: v[:-1] for k, v in signals.items()}).message


def _fake_fmu(path, guid: str, code: str):
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", f'<fmiModelDescription fmiVersion="2.0" modelName="A" guid="{guid}" '
                                           f'generationDateAndTime="{guid}-date"/>')
        z.writestr("resources/model.py", code)
    return path


def test_fmu_digests_ignore_the_build_guid_and_a_golden_of_other_fmus_says_so_first(tmp_path):
    one = _fake_fmu(tmp_path / "one.fmu", "{1}", "x = 1")
    rebuilt = _fake_fmu(tmp_path / "rebuilt.fmu", "{2}", "x = 1")
    other = _fake_fmu(tmp_path / "other.fmu", "{3}", "x = 2")
    assert golden.fmu_digest(one) == golden.fmu_digest(rebuilt) != golden.fmu_digest(other)
    scn = bare_scenario(tmp_path, [{"what": "golden", "file": "g.csv"}])
    t = np.linspace(0, 1, 11)
    golden.write_golden(tmp_path / "g.csv", scn, {"a": one}, t, {"a.y": t})
    same = evaluate(scn.expectations, GENERAL, RunView(t, {"a.y": t}, {"status": "complete"}, None, scn, {"a": rebuilt}))
    assert same[0]["passed"] and "other FMUs" not in same[0]["message"]
    new = evaluate(scn.expectations, GENERAL, RunView(t, {"a.y": t}, {"status": "complete"}, None, scn, {"a": other}))
    assert new[0]["passed"] and new[0]["message"].startswith("the golden was made from other FMUs: a (a.fmu)")


# ------------------------------------------------------------------ with the FMUs

def test_the_delay_margin_expected_of_sdof_paper_is_the_closed_form_one():
    """|L(jw)| = 1 for L = H P of eq. (1) and (5) (m = 1 kg, wn = 20.1 rad/s, zeta = 0.01,
    g = 0.1, zf = 0.3): the roots of N(s)N(-s) - D(s)D(-s) on the imaginary axis; the
    margin is the least (angle L(jw) mod 2 pi) / w. The file's number must agree."""
    m, wn, z, zf, g = 1.0, 20.1, 0.01, 0.3, 0.1
    k, c = m * wn ** 2, 2 * z * m * wn
    num = np.polymul(g * np.array([2 * zf * wn, wn ** 2]), [c, k])
    den = np.polymul([1, 2 * zf * wn, wn ** 2], [m, c, k])
    mirror = lambda p: p * (-1.0) ** np.arange(len(p) - 1, -1, -1)      # p(-s)
    roots = np.roots(np.polysub(np.polymul(num, mirror(num)), np.polymul(den, mirror(den))))
    crossings = [r.imag for r in roots if r.imag > 0 and abs(r.real) < 1e-6 * abs(r)]
    loop = lambda w: np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    margin = min((np.angle(loop(w)) % (2 * np.pi)) / w for w in crossings)
    entry = next(e for e in parse_toml((SCENARIO_DIR / "sdof-paper.toml").read_text(), "x")["expect"]
                 if e.get("name") == "delay margin")
    assert entry["approx"] == pytest.approx(margin, rel=entry["rtol"])


def test_bounds_that_decide_nothing_are_refused_before_the_run(fmu_dir, tmp_path, capsys):
    """A peak, an rms, a delay margin are magnitudes (>= 0 by their definitions): a max or
    an approx band below 0 can never pass, a min below 0 always does; a min above the max
    admits no value. A damping ratio may be negative (a growing response): no bound on it
    is refused for its sign."""
    path = write(tmp_path / "range.toml", """
[[expect]]
what = "peak(plant.x1)"
max = -1
[[expect]]
what = "rms(plant.x1)"
min = "-2 mm"
[[expect]]
what = "peak(plant.x1)"
min = 5
max = 1
[[expect]]
what = "delay_margin_s"
approx = "-5 ms"
atol = "1 ms"
[[expect]]
what = "peak(plant.x1)"
approx = "-5 mm"
atol = "6 mm"
[[expect]]
what = "damping_ratio"
max = -0.5
[[expect]]
what = "peak(plant.x1)"
min = 0
[[expect]]
what = "peak(plant.x1)"
min = -1
max = 0.06
""")
    assert main(["test", str(path)]) == 2
    err = capsys.readouterr().err
    assert "4 problems" in err
    assert "expect[1].max: -1 can never pass: peak(plant.x1) is never negative" in err
    assert "expect[2].min: -2 mm always passes: rms(plant.x1) is never negative (a test that cannot fail)" in err
    assert "expect[3]: min 5 is above max 1: no value passes" in err
    assert "expect[4].approx: -5 ms can never pass: its whole band is below 0" in err
    # a band reaching 0; a damping's sign; a min of 0; a min below 0 beside the max that decides
    assert not any(f"expect[{i}]" in err for i in (5, 6, 7, 8))


def test_an_approx_without_a_tolerance_has_its_unit_checked_too(fmu_dir, tmp_path, capsys):
    """Both problems of one entry in one line: the missing tolerance (the file's) and a
    unit that does not convert (found against the FMU's declared unit, m)."""
    path = write(tmp_path / "approx.toml", """
[[expect]]
what = "peak(plant.x1)"
approx = "5 kg"
""")
    assert main(["test", str(path)]) == 2
    err = capsys.readouterr().err
    assert "2 problems" in err and "expect[1]: approx needs a tolerance: rtol and/or atol" in err
    assert "expect[1].approx: '5 kg' does not convert to m, the unit of peak(plant.x1)" in err


def test_a_status_expected_that_no_run_ends_with_is_refused(fmu_dir, tmp_path, capsys):
    path = write(tmp_path / "status.toml", '[[expect]]\nwhat = "status"\nequals = "complet"\n')
    assert main(["test", str(path)]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"pipo-cosim: error: test: {path}: expect[1].equals: status is one of 'complete', 'terminated', 'failed', "
        "'diverged', 'interrupted', 'crashed', got 'complet' (did you mean 'complete'?)")


def test_a_file_without_expectations_is_said_once(fmu_dir, tmp_path, capsys):
    path = write(tmp_path / "none.toml", "")
    assert main(["test", str(path)]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"pipo-cosim: error: test: {path}: no [[expect]] entries: nothing to test"]


def test_a_bad_expectation_is_refused_before_the_run(fmu_dir, tmp_path, capsys):
    path = write(tmp_path / "bad.toml", """
[[expect]]
what = "dampng_ratio"
min = 0.1
[[expect]]
what = "peak(actuator.uu)"
max = 1
[[expect]]
what = "stable"
min = 1
[[expect]]
what = "golden"
file = "missing.csv"
[[expect]]
what = "mode_damping(2)"
min = 0.05
[[expect]]
what = "peak(plant.x1, 1.5)"
max = 1
""")
    assert main(["test", str(path)]) == 2
    err = capsys.readouterr()
    assert "[1/1]" not in err.out                                    # nothing ran
    assert "6 problems" in err.err
    # what the run could only have called not computable: a chain mode past the plant's
    # floors, a time to read from past the stop time (scenario_text's 1 s)
    assert "expect[5].what: mode_damping(2): chain mode 2 of a plant of 1 floor(s) (Plant1DOF: modes 1 to 1)" in err.err
    assert "expect[6].what: peak(plant.x1, 1.5): 1.5 s is not before stop_time (1 s)" in err.err
    assert "unknown measure 'dampng_ratio' (did you mean 'damping_ratio'?)" in err.err
    assert "'actuator.uu' is not a recorded signal (did you mean 'actuator.u'?)" in err.err
    assert "stable is a boolean: compare it with equals" in err.err
    assert "missing.csv does not exist" in err.err


SCHEMA_STAMP = re.compile(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}")
DECIMAL = re.compile(r"-?\d+(\.\d+)?")


def check_junit_schema(root) -> None:
    """The rules of the common JUnit schema (Apache Ant's format, windyroad/JUnit-Schema
    JUnit.xsd): required attributes, their types, the order of a suite's children."""
    assert root.tag == "testsuites"
    for i, suite in enumerate(root):
        assert suite.tag == "testsuite" and suite.get("id") == str(i) and suite.get("package")
        for key in ("name", "hostname"):
            assert suite.get(key, "").strip()
        assert SCHEMA_STAMP.fullmatch(suite.get("timestamp"))
        assert DECIMAL.fullmatch(suite.get("time"))
        tags = [child.tag for child in suite]
        assert tags[0] == "properties" and tags[-2:] == ["system-out", "system-err"]
        assert set(tags[1:-2]) <= {"testcase"}
        cases = suite.findall("testcase")
        assert int(suite.get("tests")) == len(cases)
        assert int(suite.get("failures")) == sum(1 for c in cases if c.find("failure") is not None)
        assert int(suite.get("errors")) == sum(1 for c in cases if c.find("error") is not None)
        for prop in suite.find("properties"):
            assert prop.tag == "property" and prop.get("name") and prop.get("value") is not None
        for case in cases:
            assert case.get("name") and case.get("classname") and DECIMAL.fullmatch(case.get("time"))
            assert len(case) <= 1 and all(c.tag in ("failure", "error", "skipped") for c in case)
            assert all(c.get("type") for c in case if c.tag != "skipped")


def test_test_command_table_exit_code_and_junit_report(fmu_dir, tmp_path, capsys):
    write(tmp_path / "cases" / "ok.toml", """
[[expect]]
name = "decays"
what = "stable"
equals = true
[[expect]]
what = "delay_margin_s"
min = "loop_delay_s"
""")
    write(tmp_path / "cases" / "stroke.toml", """
[[expect]]
name = "stroke"
what = "peak(actuator.u)"
max = 0.001
[[expect]]
what = "settling_time(plant.x1, 0.5)"
max = 1
""")
    (tmp_path / "cases" / "notes.toml").write_text("title = 'not a scenario'\n")
    report = tmp_path / "report.xml"
    assert main(["test", str(tmp_path / "cases"), "--workers", "2", "--junit", str(report)]) == 1
    out = capsys.readouterr().out
    assert re.search(r"stroke\s+stroke\s+0\.00\d+ m\s+<= 0\.001 m\s+FAIL", out)      # the signal's unit (Actuator: m)
    assert re.search(r"ok\s+decays\s+true\s+== true\s+pass", out)
    assert "FAIL stroke: stroke: peak(actuator.u) = 0.00" in out and " m is above" in out and "is above the maximum 0.001" in out
    root = ET.parse(report).getroot()
    check_junit_schema(root)
    suites = {s.get("name"): s for s in root}
    assert set(suites) == {"ok", "stroke"}
    assert suites["ok"].get("failures") == "0" and suites["stroke"].get("failures") == "1"
    failure = suites["stroke"].find("testcase[@name='stroke']/failure")
    assert "is above the maximum 0.001" in failure.get("message") and "bound <= 0.001 m" in failure.text
    assert suites["stroke"].find("testcase[@name='settling_time(plant.x1, 0.5)']/failure") is None


def test_same_named_scenarios_in_two_folders_are_two_suites_and_a_file_given_twice_runs_once(
        fmu_dir, tmp_path, capsys):
    """s.toml in a/ and b/: each JUnit suite, table row and progress line named by its source;
    a/s.toml given again, by another spelling, and inside the folder given, is one scenario;
    so is a built-in scenario given by its name and by its file."""
    for folder, bound in (("a", "min = 0.0"), ("b", "max = 0.0")):
        write(tmp_path / folder / "s.toml", f'[[expect]]\nname = "peak"\nwhat = "peak(plant.x1)"\n{bound}\n')
    report = tmp_path / "report.xml"
    a, b = tmp_path / "a" / "s.toml", tmp_path / "b" / "s.toml"
    again = tmp_path / "b" / ".." / "a" / "s.toml"
    assert main(["test", str(a), str(tmp_path / "a"), str(b), str(again), "--workers", "1",
                 "--junit", str(report)]) == 1
    out = capsys.readouterr().out
    assert "2 scenario(s), 2 expectation(s)" in out
    assert f"[1/2] {a}: 1 of 1 expectation(s) passed" in out and f"[2/2] {b}: 0 of 1" in out
    suites = {s.get("name"): s for s in ET.parse(report).getroot()}
    assert set(suites) == {str(a), str(b)}
    assert suites[str(a)].get("failures") == "0" and suites[str(b)].get("failures") == "1"
    # the classname without the file's dot: Jenkins and GitLab split a classname at its last dot
    assert {s.find("testcase").get("classname") for s in suites.values()} == \
        {f"pipo-cosim.{str(p).replace('.', '_')}" for p in (a, b)}
    from orchestrator.studies.scenario_tests import find_targets
    found, _ = find_targets(["sdof-paper", str(SCENARIO_DIR / "sdof-paper.toml"), str(SCENARIO_DIR)], log=None)
    from orchestrator.pipo.builtin import scenario_source
    files = [scenario_source(t.source).resolve() for t in found]
    assert found[0].source == "sdof-paper" and len(set(files)) == len(files) > 1


def test_save_golden_compare_and_update(fmu_dir, tmp_path, capsys):
    expect = '[[expect]]\nwhat = "golden"\nfile = "golden/sdof.csv"\natol = 1e-12\n'
    path = write(tmp_path / "sdof.toml", expect, stop_time=0.5)
    assert main(["test", str(path)]) == 2                                    # no golden yet: refused
    gold = tmp_path / "golden" / "sdof.csv"
    assert main(["run", str(path), "--out", str(tmp_path / "run"), "--save-golden", str(gold)]) == 0
    head = gold.read_text().splitlines()[:5]
    assert head[0] == golden.MAGIC and head[1].startswith("# scenario sdof ") and head[2].startswith("# fmu plant Plant1DOF ")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["expectations"][0]["passed"] and summary["expectations"][0]["value"] == 0.0
    assert main(["test", str(path)]) == 0
    (tmp_path / "tuned.toml").write_text(scenario_text(expect, stop_time=0.5).replace("g1 = 0.1", "g1 = 0.2"))
    capsys.readouterr()
    assert main(["test", str(tmp_path / "tuned.toml")]) == 1
    line = next(l for l in capsys.readouterr().out.splitlines() if l.startswith("FAIL"))
    assert "the golden was made from another scenario ('sdof'" in line
    assert re.search(r"golden: \d+ of \d+ signals differ; the largest difference is \S+ by \S+ at t = \S+ s", line)
    assert main(["test", str(tmp_path / "tuned.toml"), "--update-golden"]) == 0
    assert f"rewrote {gold}" in capsys.readouterr().out
    assert main(["test", str(path)]) == 1                                    # the original no longer matches


def test_equals_on_a_number_is_exact_and_its_failure_says_by_how_much(fmu_dir, tmp_path, capsys):
    """equals compares a number exactly: the last recorded time equals the stop time (on the
    output grid), a signal differs from itself by exactly 0; a damping ratio equals 0.1 only
    by chance, and its failure says by how much and that approx takes a tolerance."""
    path = write(tmp_path / "eq.toml", """
[[expect]]
what = "simulated_until"
equals = 1.5
[[expect]]
what = "max_abs_difference(plant.x1, plant.x1)"
equals = 0
[[expect]]
what = "damping_ratio"
equals = 0.1
""", stop_time=1.5)
    assert main(["test", str(path)]) == 1
    out = capsys.readouterr().out
    assert out.count(" pass ") == 2
    fail = next(line for line in out.splitlines() if line.startswith("FAIL"))
    assert re.search(r"damping_ratio = \S+, expected 0\.1 exactly \(off by \S+; approx takes a tolerance\)", fail), fail


def test_a_tolerance_glob_no_signal_is_compared_under_is_refused(fmu_dir, tmp_path, capsys):
    """Each glob of a golden's tolerances must take at least one recorded signal: one that
    matches none is said with the closest; one that matches only what output_variables leaves
    out says so; one whose signals an earlier glob took says which (the first match wins)."""
    expect = ('[[expect]]\nwhat = "golden"\nfile = "g.csv"\natol = 1e-12\n'
              'tolerances = { "plant.*" = { atol = 1e-9 }, "plant.x1" = { atol = 1e-6 }, '
              '"controler.*" = { atol = 1e-6 }, "actuator.*" = { rtol = 1e-6 }, "controller.u_cmd" = { atol = 1e-6 } }\n')
    path = write(tmp_path / "sdof.toml", expect.replace("atol = 1e-12", 'atol = 1e-12\n'), stop_time=0.5)
    text = path.read_text().replace("[simulation]\n", '[simulation]\noutput_variables = ["plant.*", "controller.*"]\n')
    path.write_text(text)
    assert main(["show", str(path)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "3 problems" in line
    assert "expect[1].tolerances.plant.x1: every signal it matches is compared under the earlier 'plant.*' " \
           "(the first matching glob wins)" in line
    assert "expect[1].tolerances.controler.*: matches no recorded signal (did you mean" in line
    assert "expect[1].tolerances.actuator.*: matches only signals that output_variables leaves out (actuator." in line
    assert "controller.u_cmd" not in line


def test_builtin_scenarios_are_a_self_test(fmu_dir, capsys):
    assert main(["test", "sdof-paper", "mdof-paper", "sdof-servo", "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert out.count(" pass ") >= 15 and " FAIL " not in out


def test_the_readme_lists_every_measure():
    from orchestrator.pipo.measures import MEASURES
    readme = (SCENARIO_DIR.parents[2] / "README.md").read_text()
    listed = dict(re.findall(r"^\| `(\w+)(?:\([^`]*\))?` \| ([^|]+) \|", readme, re.M))
    assert set(MEASURES) <= set(listed), set(MEASURES) - set(listed)
    for m in MEASURES.values():
        assert m.unit == "-" or listed[m.name].strip() == m.unit, m.name


# ------------------------------------------------------------------ the pytest plugin

def test_the_plugin_is_registered_by_the_package():
    points = {e.name: e.value for e in importlib.metadata.entry_points(group="pytest11")}
    assert points.get("pipo-cosim") == "orchestrator.pytest_plugin"


def test_pytest_collects_each_expectation_as_an_item(fmu_dir, pytester):
    write(pytester.path / "scenarios" / "sdof.toml", """
[[expect]]
name = "decays"
what = "stable"
equals = true
tags = ["quick"]
[[expect]]
name = "stroke"
what = "peak(actuator.u)"
max = 0.001
[[expect]]
name = "margin"
what = "delay_margin_s"
min = "loop_delay_s"
""")
    result = pytester.runpytest_subprocess("scenarios", "-v", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=2, failed=1)
    result.stdout.fnmatch_lines(["*sdof.toml::decays PASSED*", "*sdof.toml::stroke FAILED*",
                                 "*sdof.toml: stroke: peak(actuator.u) = 0.00* is above the maximum 0.001*"])
    picked = pytester.runpytest_subprocess("scenarios", "-p", "no:cacheprovider", "-m", "quick or golden",
                                           "-k", "sdof and not margin")
    picked.assert_outcomes(passed=1, deselected=2)


def test_pytest_reports_a_bad_scenario_as_a_collection_error(fmu_dir, pytester):
    write(pytester.path / "bad.toml", '[[expect]]\nwhat = "peak(plant.x9)"\nmax = 1\n')
    result = pytester.runpytest_subprocess("bad.toml", "-p", "no:cacheprovider")
    result.assert_outcomes(errors=1)
    result.stdout.fnmatch_lines(["*bad.toml: expect[[]1[]].what: peak(plant.x9): 'plant.x9' is not a recorded signal*"])


def test_a_folder_of_scenarios_reports_every_bad_file_at_once(fmu_dir, tmp_path, capsys):
    """One file not TOML, one that reads but is refused: both named in one line, exit 2."""
    from orchestrator.pipo.builtin import scenario_source
    (tmp_path / "a.toml").write_text("[simulation\nstop_time = 1\n")
    text = Path(scenario_source("sdof-paper")).read_text()
    (tmp_path / "b.toml").write_text(text.replace("stop_time = 10.0", "stop_time = -1.0", 1))
    assert "stop_time = -1.0" in (tmp_path / "b.toml").read_text()
    assert main(["test", str(tmp_path)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"{tmp_path / 'a.toml'}: not valid TOML" in line and f"{tmp_path / 'b.toml'}: simulation.stop_time" in line


def test_an_unstable_loop_has_no_delay_margin_and_no_meaningful_error(fmu_dir, tmp_path, capsys):
    """g1 = 1.5, outside eq. (9): the continuous loop is unstable without delay, so the
    delay-margin expectations are not computable (not an infinite margin), and the gap to
    the growing reference is said not to mean anything."""
    assert main(["run", "sdof-paper", "--set", "controller.g1=1.5", "--stop-time", "2", "--no-plot",
                 "--out", str(tmp_path / "o")]) in (0, 1)
    out = capsys.readouterr().out
    assert "max |error| vs reference not meaningful (the reference grows" in out
    checks = json.loads((tmp_path / "o" / "summary.json").read_text())["expectations"]
    margin = [c for c in checks if c["what"] == "delay_margin_s"]
    assert margin and all("unstable without any delay: it has no delay margin" in c["message"] and not c["passed"]
                          for c in margin)


def test_the_test_command_says_a_scenarios_warnings(fmu_dir, tmp_path, capsys):
    path = write(tmp_path / "held.toml", """
[[expect]]
what = "stable"
equals = true
""")
    path.write_text(path.read_text().replace("output_interval = 1e-3", "output_interval = 1.5e-4"))
    assert main(["test", str(path)]) == 0
    err = capsys.readouterr().err
    assert f"warning: {path}: instances.plant.step_size: 100 us does not divide output_interval (150 us)" in err
    # the linear analysis' own warnings too, as run says them (test said none: a gain outside the
    # paper's range, an actuator the theory takes as ideal, went into the JUnit report unsaid)
    path.write_text(path.read_text().replace("g1 = 0.1,", "g1 = 1.2,"))
    main(["test", str(path)])
    err = capsys.readouterr().err
    assert f"warning: {path}: instances.controller.parameters.g1: 1.2 is outside the PIPO stability range" in err


def test_a_progress_line_says_a_runs_end_once():
    """A diverged run's error already says "run diverged": the progress line does not say it twice."""
    from orchestrator.studies.scenario_tests import progress_line
    o = {"name": "s", "expected": ["a"], "expectations": [{"passed": False}], "wall_time_s": 0.5,
         "status": "diverged", "error": "run diverged: plant.a1 = inf at t = 0.5 s"}
    assert "(run diverged: plant.a1 = inf at t = 0.5 s)" in progress_line(1, 1, o)
    o.update(status="failed", error="instance 'actuator': fmi2DoStep returned Error")
    assert "(run failed: instance 'actuator': fmi2DoStep returned Error)" in progress_line(1, 1, o)


def test_one_golden_two_scenarios_would_write_is_refused_before_anything_runs(fmu_dir, tmp_path, capsys):
    """--update-golden with two scenarios naming one golden file: both runs would write it
    (two workers interleaved their rows in one file): refused first, naming both."""
    expect = '[[expect]]\nwhat = "golden"\nfile = "shared.csv"\n'
    a, b = write(tmp_path / "a.toml", expect), write(tmp_path / "b.toml", expect)
    assert main(["test", str(a), str(b), "--update-golden", "--workers", "2"]) == 2
    err = capsys.readouterr()
    assert "[1/2]" not in err.out and not (tmp_path / "shared.csv").exists()
    assert f"{(tmp_path / 'shared.csv').resolve()}: the golden of {a} and of {b}: --update-golden would write it" in err.err


def test_the_junit_report_holds_what_did_not_run(fmu_dir, tmp_path, capsys, monkeypatch):
    """CI uploads the report whatever happened: an interrupt leaves the expectations not run
    as skipped (they were absent: a green partial report), and refused input is one error
    naming every problem (no report was written)."""
    from orchestrator.studies import scenario_tests
    a = write(tmp_path / "a.toml", '[[expect]]\nname = "decays"\nwhat = "stable"\nequals = true\n')
    b = write(tmp_path / "b.toml", '[[expect]]\nname = "one"\nwhat = "stable"\nequals = true\n'
                                   '[[expect]]\nname = "two"\nwhat = "peak(plant.x1)"\nmax = 1\n')
    real = scenario_tests.run_target

    def stopped(source, *args):
        if str(source) == str(b):
            raise KeyboardInterrupt
        return real(source, *args)
    monkeypatch.setattr(scenario_tests, "run_target", stopped)
    report = tmp_path / "r.xml"
    assert main(["test", str(a), str(b), "--workers", "1", "--junit", str(report)]) == 130
    root = ET.parse(report).getroot()
    check_junit_schema(root)
    suites = {s.get("name"): s for s in root}
    assert suites["b"].get("skipped") == "2" and suites["b"].get("tests") == "2"
    assert [c.find("skipped").get("message") for c in suites["b"].findall("testcase")] == \
        ["not run: the test run was interrupted"] * 2
    assert suites["a"].get("skipped") == "0" and suites["a"].find("testcase").find("skipped") is None
    bad = tmp_path / "bad.toml"
    bad.write_text(a.read_text().replace("stop_time = 1.0", "stop_tme = 1.0"))
    assert main(["test", str(bad), "--junit", str(report)]) == 2
    root = ET.parse(report).getroot()
    check_junit_schema(root)
    (case,) = root.iter("testcase")
    assert "unknown key 'stop_tme'" in case.find("error").get("message")


def test_a_golden_passed_against_other_fmus_is_noted_in_the_report():
    """A golden made from other FMUs that still matches passes, and the report says so (the
    table and the JUnit showed only "pass")."""
    from orchestrator.studies.scenario_tests import failures, junit_suites
    note = "the golden was made from other FMUs: plant (Plant1DOF); 16 signals within tolerance"
    o = {"name": "s", "source": "s.toml", "status": "complete", "wall_time_s": 0.1, "goldens": [], "expected": ["g"],
         "expectations": [{"name": "g", "passed": True, "message": note, "bound": "matches g.csv", "value": None},
                          {"name": "h", "passed": True, "message": "stable = true", "bound": "== true", "value": True}]}
    assert failures([o]) == [f"NOTE s: g: {note}"]
    assert junit_suites([o])[0].out == f"status complete\ng: {note}"


def test_a_diverged_run_is_tested_for_being_unstable(fmu_dir, tmp_path):
    """g1 = 1.2, past eq. (9), stopped at max_abs: the run diverges, and the expectations that
    it is unstable and that the theory says so pass (they were not computable: only a complete
    run was assessed), as do the schedule's and the theory's measures."""
    from orchestrator import load_scenario, simulate
    path = write(tmp_path / "unstable.toml", '[[expect]]\nwhat = "stable"\nequals = false\n'
                 '[[expect]]\nwhat = "theory_stable"\nequals = false\n'
                 '[[expect]]\nwhat = "loop_delay_s"\nmax = "1 ms"\n'
                 '[[expect]]\nwhat = "damping_ratio"\nmin = 0\n', stop_time=5.0)
    path.write_text(path.read_text().replace("g1 = 0.1", "g1 = 1.2").replace(
        "output_interval = 1e-3", "output_interval = 1e-3\nmax_abs = 1.5"))
    s = simulate(load_scenario(str(path))).summary
    assert s["status"] == "diverged"
    passed = [e["passed"] for e in s["expectations"]]
    assert passed == [True, True, True, False]
    assert "the run did not complete (diverged" in s["expectations"][3]["message"]


def test_a_stop_during_the_only_scenario_is_a_stop_not_its_expectations_failing(fmu_dir, tmp_path, monkeypatch, capsys):
    """One scenario runs in the command's own process, where a Ctrl-C ends the run as
    "interrupted": before, its expectations then failed as "not computable" and `test`
    exited 1 (a regression in CI's eyes); now 130, and the JUnit has them skipped."""
    from orchestrator.cosim import interrupts
    from orchestrator.studies import scenario_tests
    a = write(tmp_path / "a.toml", '[[expect]]\nname = "decays"\nwhat = "stable"\nequals = true\n')
    real = scenario_tests.load_scenario

    def stopped_as_it_starts(source, **kw):
        interrupts.requested = True        # the signal's handler, as the command line installs it
        return real(source, **kw)
    monkeypatch.setattr(scenario_tests, "load_scenario", stopped_as_it_starts)
    report = tmp_path / "r.xml"
    assert main(["test", str(a), "--junit", str(report)]) == 130
    assert "FAIL" not in capsys.readouterr().out
    (suite,) = ET.parse(report).getroot()
    assert suite.get("failures") == "0" and suite.get("skipped") == "1"


def test_two_expectations_of_one_name_are_two_cases_and_the_run_time_is_counted(fmu_dir, tmp_path, capsys):
    """Two unnamed peak(plant.x1) entries (their name is their ``what``): the table, the FAIL
    line and the JUnit name each by its entry number, as the pytest plugin does (before,
    two cases of one name and classname, merged by a CI's history); the run's time is on
    the first case, so that a CI that sums its cases' times (GitLab) shows it."""
    a = write(tmp_path / "dup.toml", '[[expect]]\nwhat = "peak(plant.x1)"\nmax = 1\n'
                                     '[[expect]]\nwhat = "peak(plant.x1)"\nmax = 1e-9\n')
    report = tmp_path / "r.xml"
    assert main(["test", str(a), "--junit", str(report)]) == 1
    out = capsys.readouterr().out
    assert "FAIL dup: peak(plant.x1) [2]: " in out and re.search(r"dup\s+peak\(plant\.x1\) \[1\]\s", out)
    (suite,) = ET.parse(report).getroot()
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ["peak(plant.x1) [1]", "peak(plant.x1) [2]"]
    assert cases[1].find("failure") is not None and cases[0].find("failure") is None
    assert float(cases[0].get("time")) >= float(suite.get("time")) - 0.0015 > 0

"""Bad input and faults: one clear line, nothing lost, no crashed host (issue 8).

The broken FMUs and scenario files are made here from the real ones; the fault-injection
FMU (tests/data/FaultyActuator.py, a plain pythonfmu script as another tool would make it,
without this project's wrappers) is built once per session. Runs that could crash a host
run in a subprocess, so a crash shows as a negative exit status instead of killing pytest.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from orchestrator import load_scenario, simulate
from orchestrator.api import System
from orchestrator.cli import main
from orchestrator.cosim.errors import InputError
from orchestrator.cosim.fmu_access import open_fmu
from orchestrator.cosim.scenario import KEYS, scenario_from_dict
from stepping import STOP_S, interrupted_run

DATA = Path(__file__).parent / "data"

BASE = (DATA / "pipo_loop_template.toml").read_text()


def scenario(tmp_path, text=None, name="s.toml", stop=1.0, actuator="IdealActuator", actuator_params=""):
    path = tmp_path / name
    path.write_text(text if text is not None else BASE.format(stop=stop, actuator=actuator,
                                                               actuator_params=actuator_params))
    return path


def cli(*args, timeout=300):
    """pipo-cosim in a subprocess: (exit status, stdout, stderr)."""
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=dict(os.environ))
    return proc.returncode, proc.stdout, proc.stderr


def one_error_line(capsys_or_text):
    text = capsys_or_text if isinstance(capsys_or_text, str) else capsys_or_text.readouterr().err
    lines = [ln for ln in text.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1, text
    assert "Traceback" not in text
    return lines[0]


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """A temporary folder of this test's own for FMU extraction (this process and its
    children), so that other processes' extractions cannot change what is counted; FMUs
    extracted there, not into the cache folder (``PIPO_COSIM_FMU_CACHE=off``), so that what
    is left behind is counted; the cache folder is checked too (``cache_leftovers``)."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    monkeypatch.setenv("TMPDIR", str(folder))
    monkeypatch.setenv("PIPO_COSIM_FMU_CACHE", "off")
    return folder


def cache_leftovers() -> list:
    """Temporary folders in the FMU cache (``cosim.extracted``: names starting with ".")."""
    from orchestrator.cosim.extracted import cache_root
    root = cache_root() / "extracted-fmus"
    return sorted(p.name for p in root.iterdir() if p.name.startswith(".")) if root.is_dir() else []


def temp_fmu_dirs() -> set:
    return {p.name for p in Path(tempfile.gettempdir()).glob("pipo_fmu_*")}


# ------------------------------------------------------------------ scenario files

@pytest.mark.parametrize("text, expected", [
    ("[simulation\nstop_time = 1", "line 1"),
    ('[simulation]\nstop_tme = 1\n[instances.a]\nfmu = "IdealActuator"\nstep_size = 1e-3', "did you mean 'stop_time'"),
    ('[simulation]\n[instances.a]\nfmu = "IdealActuator"\nstep_size = 1e-3', "missing required key 'stop_time'"),
    ('[simulation]\nstop_time = 1\n[instances.a]\nfmu = "IdealActuator"', "missing required key 'step_size'"),
    ('[simulation]\nstop_time = 1\n[instances.a]\nfmu = "IdealActuator"\nstep_size = "fast"', "expected seconds"),
    ('[simulation]\nstop_time = 1\n[instances.a]\nfmu = "IdealActuator"\nstep_size = -1e-3', "must be > 0"),
    ('[simulation]\nstop_time = 0\n[instances.a]\nfmu = "IdealActuator"\nstep_size = 1e-3', "stop_time: must be > 0"),
    ('[simulation]\nstop_time = 1\noutput_interval = 0\n[instances.a]\nfmu = "IdealActuator"\nstep_size = 1e-3',
     "output_interval: must be > 0"),
])
def test_bad_scenario_files_are_refused_in_one_line(tmp_path, capsys, text, expected):
    path = scenario(tmp_path, text)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert expected in line and str(path) in line
    assert not (tmp_path / "out").exists()


def test_invalid_toml_names_line_and_column(tmp_path):
    with pytest.raises(InputError) as err:
        load_scenario(str(scenario(tmp_path, "[simulation]\nstop_time = = 1\n")))
    assert "line 2" in str(err.value) and "column" in str(err.value)


def test_every_problem_of_a_file_is_reported_together(fmu_dir, tmp_path):
    """Read (a bad stop time among them) and then checked against the FMUs, in one error."""
    text = BASE.format(stop=-1, actuator="IdealActuator", actuator_params="")
    text = text.replace('step_size = 1e-3\nparameters = { v1_start', 'step_size = -2\nparameters = { v1_start')
    text += '[[connections]]\nfrom = "plant.x1"\nto = "controller.x"\ndelay = -0.1\n[bogus]\n'
    with pytest.raises(InputError) as err:
        System(load_scenario(str(scenario(tmp_path, text))))
    problems = "\n".join(err.value.problems)
    assert len(err.value.problems) >= 4
    for piece in ("stop_time", "instances.plant.step_size", "delay", "unknown key 'bogus'"):
        assert piece in problems


# ------------------------------------------------------------------ broken FMUs

def _rewrite(src: Path, dst: Path, edit=None, add=None, drop=()):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if item.filename in drop:
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml" and edit:
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
        for name, data in (add or {}).items():
            zout.writestr(name, data)
    return dst


def broken_fmus(fmu_paths, folder: Path) -> dict:
    good = fmu_paths["IdealActuator"]
    folder.mkdir(exist_ok=True)
    (folder / "text.fmu").write_text("not a zip")
    binary = "binaries/linux64/IdealActuator.so"
    return {
        "missing.fmu": ("does not exist", folder / "missing.fmu"),
        "text.fmu": ("not a zip archive", folder / "text.fmu"),
        "no-md.fmu": ("no modelDescription.xml", _rewrite(good, folder / "no-md.fmu", drop=("modelDescription.xml",))),
        "bad-xml.fmu": ("broken modelDescription.xml", _rewrite(good, folder / "bad-xml.fmu",
                                                                edit=lambda t: t[: len(t) // 2])),
        "fmi1.fmu": ("FMI 1.0", _rewrite(good, folder / "fmi1.fmu",
                                         edit=lambda t: t.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'))),
        "me-only.fmu": ("does not support co-simulation", _rewrite(
            good, folder / "me-only.fmu",
            edit=lambda t: t.replace("<CoSimulation", "<ModelExchange").replace("</CoSimulation>", "</ModelExchange>"))),
        "no-binary.fmu": ("no binary for this platform", _rewrite(good, folder / "no-binary.fmu", drop=(binary,))),
        "wrong-id.fmu": ("binaries/linux64/ holds IdealActuator.so, not Foo.so", _rewrite(
            good, folder / "wrong-id.fmu", edit=lambda t: t.replace('modelIdentifier="IdealActuator"',
                                                                    'modelIdentifier="Foo"'))),
        "slip.fmu": ("outside the extraction folder", _rewrite(good, folder / "slip.fmu",
                                                               add={"../../pipo-escaped.txt": "x"})),
        "absolute.fmu": ("outside the extraction folder", _rewrite(good, folder / "absolute.fmu",
                                                                   add={"/tmp/pipo-absolute.txt": "x"})),
    }


def test_broken_fmus_are_refused_and_nothing_escapes(fmu_paths, tmp_path, capsys, private_tmp):
    before = temp_fmu_dirs()
    for name, (expected, path) in broken_fmus(fmu_paths, tmp_path / "corpus").items():
        with pytest.raises(InputError) as err:
            open_fmu(path)
        assert expected in str(err.value), (name, str(err.value))
        # and through a scenario and the command line: exit 2, one line naming the instance
        scn = scenario(tmp_path, actuator=str(path), name=f"{name}.toml")
        assert main(["run", str(scn), "--out", str(tmp_path / "out")]) == 2, name
        line = one_error_line(capsys)
        assert "instances.actuator.fmu" in line and expected in line
    assert not (tmp_path / "pipo-escaped.txt").exists() and not Path("/tmp/pipo-absolute.txt").exists()
    assert not list(Path(tempfile.gettempdir()).glob("pipo-escaped.txt"))
    assert temp_fmu_dirs() == before
    os.environ["PIPO_COSIM_FMU_CACHE"] = "on"        # the same through the cache folder (private_tmp restores it)
    for name, (expected, path) in broken_fmus(fmu_paths, tmp_path / "corpus2").items():
        with pytest.raises(InputError, match=expected):
            open_fmu(path)
    assert cache_leftovers() == [] and temp_fmu_dirs() == before
    assert not (tmp_path / "pipo-escaped.txt").exists()


def test_an_actuator_swapped_in_is_told_what_does_not_fit(fmu_paths, fmu_dir, tmp_path, capsys):
    """Another tool's actuators, made from the servo: one the analysis has no model of (a
    warning: the theory takes it as ideal), one of another author that takes the servo's
    model name, one whose u_cmd is in mm (refused: the master passes values as they are),
    one whose u is named pos (the outputs no connection names)."""
    servo = fmu_paths["ServoActuator"]
    vendor = _rewrite(servo, tmp_path / "Vendor.fmu",
                      edit=lambda t: t.replace('modelName="ServoActuator"', 'modelName="VendorServo"'))
    assert main(["run", str(scenario(tmp_path, actuator=str(vendor), name="v.toml", stop=0.05)),
                 "--out", str(tmp_path / "v")]) == 0
    unmodelled = ("warning: instances.actuator: the linear analysis has no model of VendorServo (only of this project's "
                  "ServoActuator and IdealActuator): the theory and its verdict take it as ideal (u = u_cmd)")
    said = capsys.readouterr()
    assert unmodelled in said.err
    # the verdict's own line says it too (the run's theory line, the analysis's verdict)
    taken = "actuator: ideal, taken for VendorServo, not modelled"
    assert next(ln for ln in said.out.splitlines() if ln.startswith("theory ")).count(taken) == 1
    assert main(["analyze", str(tmp_path / "v.toml")]) == 0        # said where the analysis is shown, too
    said = capsys.readouterr()
    assert unmodelled in said.err
    assert taken in next(ln for ln in said.out.splitlines() if ln.startswith("verdict: "))

    # another tool's actuator model-named ServoActuator, without the servo's kp: the analysis
    # read its kp (an internal error: KeyError 'kp'); it is now an actuator like any other
    borrowed = _rewrite(servo, tmp_path / "ServoActuator.fmu", edit=lambda t: t.replace(
        'author="pipo-cosim"', 'author="Acme"').replace('name="kp"', 'name="gain_p"'))
    assert main(["analyze", str(scenario(tmp_path, actuator=str(borrowed), name="b.toml", stop=0.05))]) == 0
    said = capsys.readouterr()
    assert ("warning: instances.actuator: its FMU is model-named ServoActuator but is not this project's (author "
            "'Acme', not 'pipo-cosim'): the study has no model of it and takes it as any other FMU") in said.err
    assert "no model of ServoActuator of another author (only of this project's ServoActuator" in said.err
    assert "Traceback" not in said.err and "actuator: ideal, taken for ServoActuator of another author" in said.out

    def in_mm(text):         # the unit the build declares (from "(m)" in its description), made mm
        at = text.index("<Real", text.index('name="u_cmd"'))
        end = text.index("/>", at)
        return text[:at] + text[at:end].replace('unit="m"', 'unit="mm"') + text[end:]
    mm = _rewrite(servo, tmp_path / "Mm.fmu", edit=in_mm)
    assert main(["show", str(scenario(tmp_path, actuator=str(mm), name="mm.toml"))]) == 2
    assert "'controller.u_cmd' is in m and 'actuator.u_cmd' in mm: the master passes values as they are (no unit " \
           "conversion), so both ends need the same unit" in one_error_line(capsys)
    renamed = _rewrite(servo, tmp_path / "Pos.fmu", edit=lambda t: t.replace('name="u"', 'name="pos"'))
    assert main(["show", str(scenario(tmp_path, actuator=str(renamed), name="pos.toml"))]) == 2
    assert "'actuator' (ServoActuator) has no variable 'u' (its other outputs: pos)" \
        in one_error_line(capsys)


# ------------------------------------------------------------------ the system
# ------------------------------------------------------------------ the system

def test_bad_connections_are_reported_together_with_closest_names(fmu_dir, tmp_path, private_tmp):
    text = BASE.format(stop=1, actuator="IdealActuator", actuator_params="")
    text = text.replace('from = "plant.x1"\nto = "controller.x"', 'from = "plnt.x1"\nto = "controller.x"')
    text = text.replace('from = "controller.u_cmd"\nto = "actuator.u_cmd"', 'from = "controller.ucmd"\nto = "actuator.u"')
    text += ('[[connections]]\nfrom = "actuator.u_cmd"\nto = "controller.x"\n'
             '[[connections]]\nfrom = "plant.x1"\nto = "controller.enable"\n'
             '[[connections]]\nfrom = "controller.u_cmd"\nto = "plant.u"\n')
    before = temp_fmu_dirs()
    with pytest.raises(InputError) as err:
        System(load_scenario(str(scenario(tmp_path, text))))
    problems = "\n".join(err.value.problems)
    assert "unknown instance 'plnt'" in problems and "did you mean 'plant'" in problems
    assert "no variable 'ucmd'" in problems and "did you mean 'u_cmd'" in problems
    assert "'actuator.u' is output, not an input" in problems
    assert "'actuator.u_cmd' is input, not an output" in problems
    assert "connections[8].to: input 'plant.u' is already connected by connections[4]" in problems
    assert "connections[2].from: 'controller' (PIPOController) has no variable 'ucmd'" in problems
    assert "is Real but 'controller.enable' is Boolean" in problems
    assert "actuator input 'actuator.u_cmd' is not connected" in problems
    assert temp_fmu_dirs() == before


def test_step_sizes_that_cannot_be_scheduled(fmu_dir, tmp_path, capsys):
    text = BASE.format(stop=1, actuator="IdealActuator", actuator_params="")
    text = text.replace("step_size = 1e-3\n[instances.actuator]", "step_size = \"1/999999937\"\n[instances.actuator]")
    text = text.replace('fmu = "IdealActuator"\nstep_size = 1e-3', 'fmu = "IdealActuator"\nstep_size = "1/999999929"')
    assert main(["run", str(scenario(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    line = one_error_line(capsys)
    assert "cannot be scheduled together" in line and "ticks" in line


def test_refused_parameters_exit_2_with_the_components_words(fmu_dir, tmp_path, capsys):
    """Parameters this project's FMUs would refuse at initialisation are refused before
    anything runs (``checks.check_model_parameters``, by the models' own checks), every one
    at once, each named by the override that set it, or by its key in the file."""
    rc = main(["run", "sdof-paper", "--set", "plant.m1=0", "--set", "plant.k1=-5", "--set", "controller.zeta_f=0",
               "--out", str(tmp_path / "o")])
    assert rc == 2
    line = one_error_line(capsys)
    assert line == ("pipo-cosim: error: command line: 3 problems: --set plant.m1=0: m1 = 0.0 kg must be > 0; "
                    "--set plant.k1=-5: k1 = -5.0 N/m must be >= 0; --set controller.zeta_f=0: zeta_f = 0.0 must be > 0")
    assert not (tmp_path / "o").exists()
    text = open(load_scenario("sdof-paper").source).read().replace("{ v1_start = 1.0 }", "{ v1_start = 1.0, m1 = 0.0 }")
    assert "m1 = 0.0" in text
    assert main(["run", str(scenario(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    line = one_error_line(capsys)
    assert "instances.plant.parameters.m1: m1 = 0.0 kg must be > 0" in line and "command line" not in line


def test_gain_outside_eq9_warns_and_runs(fmu_dir, tmp_path, capsys):
    assert main(["run", "sdof-paper", "--set", "controller.g1=1.5", "--stop-time", "0.2",
                 "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "--set controller.g1=1.5: 1.5 is outside the PIPO stability range 0 < g < 1 (paper eq. 9)" in err
    assert (tmp_path / "o" / "summary.json").is_file()


@pytest.mark.parametrize("args, expected", [
    (["--set", "controler.g1=0.2"], "did you mean 'controller'"),
    (["--set", "controller.gain=0.2"], "no parameter 'gain'"),
    (["--set", "g1"], "expected KEY=VALUE"),
    (["--step", "controller=-1"], "must be > 0"),
    (["--delay", "controller.y=0.1"], "no connection to 'controller.y'"),
    (["--stop-time", "soon"], "expected seconds"),
    (["--set", "plant.x1=1"], "only parameters and inputs can be set"),
])
def test_bad_overrides_are_one_line_exit_2(fmu_dir, tmp_path, capsys, args, expected):
    assert main(["run", "sdof-paper", *args, "--out", str(tmp_path / "o")]) == 2
    assert expected in one_error_line(capsys) or expected in capsys.readouterr().err


# ------------------------------------------------------------------ faults while running

@pytest.fixture(scope="session")
def faulty_fmu(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder
    out = tmp_path_factory.mktemp("faulty")
    FmuBuilder.build_FMU(DATA / "FaultyActuator.py", dest=out)
    return out / "FaultyActuator.fmu"


@pytest.mark.parametrize("mode, status, words", [
    # the exception is caught before it reaches pythonfmu (fmu_access.install_pythonfmu_guard)
    (1, "failed", ["instance 'actuator'", "fmi2DoStep returned Discard", "t = 0.5 s",
                   "FaultyActuator.do_step raised RuntimeError: injected fault at t = 0.5"]),
    # do_step returning False (no error logged) is fmi2Discard with fmi2Terminated true from
    # pythonfmu: the FMU's request to end the run there (FMI 2.0; fmpy ends it the same way)
    (2, "terminated", ["instance 'actuator'", "requested the end of the simulation", "t = 0.5 s"]),
    (3, "diverged", ["run diverged", "actuator.u = nan", "t = 0.501 s"]),
])
def test_faulty_fmu_stops_the_run_cleanly(fmu_dir, faulty_fmu, tmp_path, mode, status, words):
    scn = scenario(tmp_path, actuator=str(faulty_fmu),
                   actuator_params=f"parameters = {{ fail_time = 0.5, fail_mode = {mode} }}")
    for attempt in range(3):              # the crash it prevents came about every other run
        rc, out, err = cli("run", scn, "--out", tmp_path / "o")
        assert rc == (0 if status == "terminated" else 1), (rc, err)    # not a crash (negative)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["status"] == status and summary["incomplete"] is True
    # a diverged response is unstable; a failed run is not judged, nor 0.5 s of a 3.2 Hz mode
    assert summary["stable"] is (False if status == "diverged" else None)
    why = summary["stable_not_judged"]
    if status == "terminated":
        assert "shorter than 2.5 periods of the slowest mode" in why
    else:
        assert why == {"failed": "the run failed", "diverged": None}[status]
    assert "stable         " + ("False" if status == "diverged" else "not judged (") in out
    for w in words:
        assert w in summary["error"]
    if status == "failed":          # the FMU's own traceback kept whole, shown with --verbose
        assert summary["fmu_messages"]["instance"] == "actuator"
        assert "Traceback (most recent call last)" in "\n".join(summary["fmu_messages"]["messages"])
        assert "its traceback: --verbose" in out
        rc, _, err = cli("run", scn, "--out", tmp_path / "o", "--verbose")
        assert rc == 1 and "messages of 'actuator':" in err and "RuntimeError: injected fault" in err
    rows = (tmp_path / "o" / "results.csv").read_text().strip().splitlines()
    assert 400 < len(rows) < 520               # everything recorded before the fault is kept
    assert (tmp_path / "o" / "plot.png").is_file()
    assert "status         " + status in out


def test_divergence_bound(fmu_dir, tmp_path):
    text = BASE.format(stop=10, actuator="IdealActuator", actuator_params="")
    text = text.replace('algorithm = "jacobi"', 'algorithm = "jacobi"\nmax_abs = 50')
    text = text.replace('step_size = 1e-3\n[instances.actuator]', 'step_size = 1e-3\nparameters = { g1 = 1.5 }\n[instances.actuator]')
    res = simulate(load_scenario(str(scenario(tmp_path, text))))
    s = res.summary
    assert s["status"] == "diverged" and s["stable"] is False and s["incomplete"] is True
    assert "max_abs = 50" in s["error"] and " at t = " in s["error"]
    assert 0 < s["simulated_until"] < 10


def _wait_for(path: Path, timeout=120):
    t0 = time.time()
    while not path.exists():
        if time.time() - t0 > timeout:
            raise AssertionError(f"{path} never appeared")
        time.sleep(0.1)


def test_sigterm_during_a_run_keeps_the_results(fmu_dir, tmp_path, private_tmp):
    before = temp_fmu_dirs()
    out = tmp_path / "o"
    code, _, err = interrupted_run(["mdof-experiment", "--out", str(out)], signal.SIGTERM)
    assert code == 130, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["incomplete"] is True
    assert 0 < summary["simulated_until"] < float(STOP_S)
    rows = (out / "results.csv").read_text().strip().splitlines()
    assert len(rows) > 100
    assert not list(out.glob("*.part"))
    assert temp_fmu_dirs() == before


def test_sigterm_during_a_sweep_keeps_finished_rows(fmu_dir, tmp_path):
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "orchestrator.cli", "sweep", "sdof-paper", "--grid", "controller.g1=0.05:0.3:8",
           "--stop-time", "2", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv_path = out / "sweep.csv"
    t0 = time.time()
    while time.time() - t0 < 120:
        if csv_path.exists() and len(csv_path.read_text().strip().splitlines()) >= 3:
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    done = len(csv_path.read_text().strip().splitlines()) - 1
    assert 2 <= done < 8
    rc, stdout, _ = cli("sweep", "sdof-paper", "--grid", "controller.g1=0.05:0.3:8", "--stop-time", "2",
                        "--workers", "1", "--out", out)
    assert rc == 0 and f"{done} already in" in stdout
    assert len(csv_path.read_text().strip().splitlines()) == 9


def test_sigterm_to_the_process_group_during_test_leaves_the_runs_not_finished_skipped(fmu_dir, tmp_path):
    """``timeout`` and a CI runner's cancel send SIGTERM to the whole process group: the
    workers ignore it as they ignore Ctrl-C (the parent stops them), so the scenario still
    running is reported as not run (skipped), not as a run whose worker died (an error)."""
    import xml.etree.ElementTree as ET
    expect = '[[expect]]\nname = "decays"\nwhat = "stable"\nequals = true\n'
    paths = [scenario(tmp_path, name="short.toml", stop=0.5)] + \
        [scenario(tmp_path, name=f"long{i}.toml", stop=300.0) for i in (1, 2, 3)]       # one running, two queued
    for path in paths:
        path.write_text(path.read_text() + expect)
    report = tmp_path / "r.xml"
    proc = subprocess.Popen([sys.executable, "-u", "-m", "orchestrator.cli", "test", *map(str, paths),
                             "--workers", "2", "--junit", str(report)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        head = []
        for line in proc.stdout:            # the short one's line: a long one is stepping in each worker
            head.append(line)
            if line.startswith("[1/4]"):
                break
        os.killpg(proc.pid, signal.SIGTERM)
        rest, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "worker died" not in "".join(head) + rest
    suites = {s.get("name"): s for s in ET.parse(report).getroot()}
    assert suites["short"].get("errors") == "0" and suites["short"].get("skipped") == "0"
    for name in ("long1", "long2", "long3"):
        assert suites[name].get("errors") == "0" and suites[name].get("skipped") == "1", name


# ------------------------------------------------------------------ fuzz

_leaf = st.one_of(st.none(), st.booleans(), st.integers(-10, 10 ** 6), st.floats(allow_nan=True, allow_infinity=True),
                  st.text(max_size=12), st.sampled_from(["1e-3", "1/700", "700 Hz", "Plant1DOF", "plant.x1",
                                                         "controller.x", "gauss-seidel", "mode:1", "-1"]))
_keys = st.sampled_from(sorted(set().union(*KEYS.values())) + ["plant", "controller", "x1", "bogus", ""])
_value = st.recursive(_leaf, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                     st.dictionaries(_keys, inner, max_size=5)), max_leaves=25)
_document = st.dictionaries(st.sampled_from(sorted(KEYS[""]) + ["bogus"]), _value, max_size=6)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_document)
def test_fuzzed_documents_get_a_system_or_a_clear_error(doc):
    try:
        scn = scenario_from_dict(doc, "fuzz")
    except InputError as exc:
        assert exc.problems and all(isinstance(p, str) and p for p in exc.problems)
        return
    assert scn.stop_time > 0 and scn.instances


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(st.dictionaries(st.sampled_from(["plant.m1", "plant.k1", "plant.c1", "plant.v1_start", "controller.g1",
                                        "controller.omega1", "controller.zeta_f", "controller.ma_window",
                                        "controller.discretization", "controller.enable", "actuator.nothing",
                                        "controller.omega2"]),
                       st.one_of(st.floats(-1e3, 1e3), st.integers(-5, 5), st.booleans(),
                                 st.sampled_from(["mode:1", "mode:2", "mode:0", "fast"])), max_size=4))
@example({"plant.m1": 1e-300})      # found by this test: the reference took every byte of memory
@example({"plant.m1": 1e-6})        # ... and the delayed roots minutes
@example({"plant.k1": 0.0})         # ... and the analysis divided by zero
def test_fuzzed_overrides_on_the_real_fmus(fmu_dir, overrides):
    """Random parameter overrides through the whole check (FMUs opened and, for what
    passes, initialised for a 10 ms run): a result or an InputError, nothing else."""
    try:
        res = simulate(load_scenario("sdof-paper", set=overrides, stop_time="0.01"))
    except InputError as exc:
        assert exc.problems
        return
    assert res.summary["status"] in ("complete", "diverged", "failed")
    assert not math.isnan(res.summary["simulated_until"])


@pytest.mark.parametrize("isolate", [False, True])
def test_a_fault_in_the_analysis_keeps_the_runs_recording(fmu_dir, tmp_path, capsys, monkeypatch, isolate):
    """A fault of the study's code after the loop (here the modal fit raising) is one line
    and exit status 1, and the run's results.csv (every row) and summary.json (the
    master's facts and ``analysis_error``) are written all the same, directly or isolated
    (where the parent summarises)."""
    from orchestrator.pipo import summary as pipo_summary

    def broken(*args, **kwargs):
        raise ValueError("a fault in the fit")
    monkeypatch.setattr(pipo_summary, "_fit", broken)
    out = tmp_path / "out"
    rc = main(["run", "sdof-paper", "--stop-time", "0.5", "--out", str(out), *(["--isolate"] if isolate else [])])
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("pipo-cosim:")]
    assert rc == 1
    assert err == [f"pipo-cosim: error: the analysis of the run failed: ValueError: a fault in the fit "
                   f"(the run's recording and the master's facts are in {out})"]
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "complete" and s["analysis_error"].endswith("ValueError: a fault in the fit")
    assert s["steps"]["plant"] == 5000 and "damping_ratio" not in s
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 501 and rows[-1].startswith("0.5,")


def test_an_analysis_fault_with_the_options_around_it(fmu_dir, tmp_path, capsys, monkeypatch):
    """--save-golden says why no golden was written; --verbose adds the traceback; with
    --compare-uncontrolled a fault in the second run's analysis keeps the first run's
    files (its own analysis whole) and names the second; the error pickles whole (a pool
    worker's)."""
    import pickle
    from orchestrator.pipo import study, summary as pipo_summary
    calls = []
    real = pipo_summary._fit

    def second_fails(*args, **kwargs):
        calls.append(1)
        if len(calls) > 1:
            raise ValueError("a fault in the second fit")
        return real(*args, **kwargs)
    monkeypatch.setattr(pipo_summary, "_fit", second_fails)
    out = tmp_path / "cmp"
    assert main(["run", "sdof-paper", "--stop-time", "0.5", "--out", str(out), "--compare-uncontrolled"]) == 1
    err = capsys.readouterr().err
    assert "the run without control (--compare-uncontrolled): the analysis of the run failed: ValueError" in err
    s = json.loads((out / "summary.json").read_text())
    assert "analysis_error" not in s and "damping_ratio" in s and s["modal_fit"] is not None

    def broken(*args, **kwargs):
        raise ValueError("a fault in the fit")
    monkeypatch.setattr(pipo_summary, "_fit", broken)
    golden = tmp_path / "g.csv"
    assert main(["--verbose", "run", "sdof-paper", "--stop-time", "0.2", "--out", str(tmp_path / "g"),
                 "--save-golden", str(golden)]) == 1
    captured = capsys.readouterr()
    assert "golden         not written: the run's analysis failed" in captured.out and not golden.exists()
    assert "Traceback" in captured.err and "ValueError: a fault in the fit" in captured.err
    exc = study.AnalysisError("words", study.Result(np.zeros(2), {"a.x": np.ones(2)}, None, {"status": "complete"}))
    again = pickle.loads(pickle.dumps(exc))
    assert str(again) == "words" and np.array_equal(again.result["a.x"], np.ones(2))


@pytest.mark.parametrize("args, option", [
    (["run", "sdof-paper", "--out", "{blocked}/run"], "--out"),
    (["frequency", "sdof-paper", "--out", "{blocked}/f"], "--out"),
    (["tune", "sdof-paper", "--write", "{blocked}/t.toml"], "--write"),
    (["test", "sdof-paper", "--junit", "{blocked}/j.xml"], "--junit"),
    (["sweep", "sdof-paper", "--grid", "controller.g1=0.1,0.2", "--out", "{blocked}/s"], "--out"),
])
def test_an_output_that_cannot_be_written_is_refused_before_the_work(fmu_dir, tmp_path, capsys, monkeypatch,
                                                                    args, option):
    """A folder under a file: one line naming the option, exit 2, before anything runs
    (no co-simulation, no search, no table)."""
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    from orchestrator.pipo import study
    monkeypatch.setattr(study, "cosim_run", lambda *a, **k: pytest.fail("a run started"))
    assert main([a.format(blocked=blocked) for a in args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"pipo-cosim: error: command line: {option} {blocked}/") and "cannot write there" in err[-1]
    assert "Traceback" not in "\n".join(err)


def test_a_file_output_in_a_new_folder_is_written_and_a_refused_run_leaves_no_folder(fmu_dir, tmp_path, capsys):
    """--junit into a folder not there yet: made and kept (the report's writer expects it);
    --out for a run refused on its input: the folders made for the check are gone again."""
    junit = tmp_path / "new" / "deeper" / "j.xml"
    assert main(["test", "sdof-paper", "--junit", str(junit)]) == 0
    assert junit.is_file()
    out = tmp_path / "runs" / "one"
    assert main(["run", "sdof-paper", "--set", "plant.m1=0", "--out", str(out)]) == 2
    assert not (tmp_path / "runs").exists()
    capsys.readouterr()


def test_a_refusal_is_named_by_the_override_the_fmus_words_name():
    """overrides.attributed_refusals: only the FMU's own words are searched (not the
    message's "refused its set-up in" around them), whole names only, array names too."""
    from orchestrator.cosim.overrides import attributed_refusals
    origins = {"instances.p.parameters.in": "--set p.in=1", "instances.p.parameters.k": "--set p.k=2",
               "instances.p.parameters.k[1]": "--set p.k[1]=-3", "instances.q.parameters.m": "--set q.m=0"}
    words = "k[1] = -3 must be >= 0"
    err = attributed_refusals([("instances.p", f"instances.p: X refused its set-up in fmi2Foo: {words}", words)],
                              origins, "file.toml")
    assert err.where == "command line"
    assert err.problems == [f"--set p.k[1]=-3 (instances.p): X refused its set-up in fmi2Foo: {words}"]
    other = attributed_refusals([("instances.q", "instances.q: Y refused it: mass too small", "mass too small")],
                                origins, "file.toml")
    assert other.where == "file.toml" and other.problems == ["instances.q: Y refused it: mass too small"]


def test_a_recording_too_large_for_the_memory_is_refused_before_anything_is_made(fmu_dir, monkeypatch, capsys):
    """1e6 s at the 1 ms output interval: a billion rows (the trial's run grew to 24 GB and
    was killed, its stop unheard); refused as bad input naming the override, with the size
    it would take (``system.run_bytes``) against the memory free, here 1 GiB."""
    from orchestrator.cosim import system
    monkeypatch.setattr(system, "free_memory_bytes", lambda: 2 ** 30)
    rows, signals = 10 ** 9 + 1, len(System(load_scenario("sdof-paper", stop_time="1")).record)
    need = system.run_bytes(rows, signals)
    assert main(["run", "sdof-paper", "--stop-time", "1e6"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"pipo-cosim: error: command line: --stop-time 1e6: 1e+06 s recorded every 0.001 s "
                   f"(simulation.output_interval) is {rows:,} rows of {signals} signals, {need / 2 ** 30:.3g} GiB to "
                   f"hold, more than half the 1 GiB of memory free here: a shorter stop time, a longer output "
                   f"interval or fewer signals (simulation.output_variables)")
    assert main(["show", "sdof-paper", "--stop-time", "100"]) == 0      # 100 001 rows: 60 MiB


def test_an_fmu_file_that_cannot_be_opened_hides_none_of_the_other_instances_problems(fmu_dir, tmp_path, capsys):
    """The actuator's file is missing: its problem is said with those of the instances whose
    files opened (a value that does not convert, a misspelt port), in the one line; what
    names the missing instance is not checked, nor a text value that the study's checks
    (which do not run then) would read: no problem made up."""
    path = scenario(tmp_path, actuator=str(tmp_path / "missing.fmu"), stop=0.05)
    text = path.read_text().replace('from = "plant.x1"', 'from = "plant.x9"')
    text = text.replace("{ v1_start = 1.0 }", '{ v1_start = 1.0, k1 = "3 Hz" }', 1)
    path.write_text(text.replace('fmu = "PIPOController"', 'fmu = "PIPOController"\nparameters = { omega1 = "mode:1" }'))
    assert main(["show", str(path)]) == 2
    line = one_error_line(capsys)
    assert "mode:1" not in line            # a text the study's checks read, which do not run then
    assert line.startswith(f"pipo-cosim: error: {path}: 3 problems: instances.actuator.fmu: FMU file ")
    assert "instances.plant.parameters.k1: '3 Hz' does not convert to N/m, the unit of plant.k1" in line
    assert "connections[1].from: 'plant' (Plant1DOF) has no variable 'x9' (did you mean 'x1'?)" in line


def test_a_connection_with_a_bad_delay_has_its_ports_checked_all_the_same(fmu_dir, tmp_path, capsys):
    """delay = -0.01 on the plant -> controller connection is said, and the second connection
    into the same input is said with it (the first was left out of the port checks), and so
    is the second's unit (m/s into m: the FMUs declare their units)."""
    path = scenario(tmp_path, stop=0.05)
    text = path.read_text().replace('from = "plant.x1"\nto = "controller.x"\n',
                                    'from = "plant.x1"\nto = "controller.x"\ndelay = -0.01\n'
                                    '[[connections]]\nfrom = "plant.v1"\nto = "controller.x"\n', 1)
    path.write_text(text)
    assert main(["show", str(path)]) == 2
    line = one_error_line(capsys)
    assert "3 problems: connections[1].delay: must be >= 0 s, got -0.01" in line
    assert "connections[2].to: input 'controller.x' is already connected by connections[1]" in line
    assert "'plant.v1' is in m/s and 'controller.x' in m" in line


def test_an_event_after_the_stop_time_says_both_times(fmu_dir, tmp_path, capsys):
    path = scenario(tmp_path, stop=0.1)
    path.write_text(path.read_text() + '[[events]]\ntime = "7 s"\nset = { "controller.g1" = 0.2 }\n')
    assert main(["show", str(path)]) == 2
    assert one_error_line(capsys).endswith("events[1].time: 7 s is after stop_time (100 ms)")


def test_a_cache_folder_with_unusual_characters_runs(fmu_dir, tmp_path):
    """FMUs extracted under a folder whose name has a non-ASCII letter and a '#' (a user's
    home such as /home/josé): pythonfmu's library reads fmuResourceLocation's path as it is,
    so the percent-encoded URI crashed the host (exit 139); the master gives it the path
    unencoded (``fmu_access.resource_uri``)."""
    from orchestrator.cosim.fmu_access import resource_uri
    cache = tmp_path / "jösé #1" / "cache"
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", "sdof-paper", "--stop-time", "0.05",
                           "--no-plot", "--out", str(tmp_path / "r")], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PIPO_COSIM_CACHE=str(cache)))
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["status"] == "complete"
    plain = tmp_path / "plain"
    (plain / "resources").mkdir(parents=True)
    assert resource_uri(plain) == (plain / "resources").as_uri()            # another tool's FMU: RFC 3986
    (plain / "resources" / "slavemodule.txt").write_text("m")
    assert resource_uri(plain) == "file://" + str(plain / "resources")


def test_a_port_hint_never_names_an_output_already_feeding_the_instance():
    """The only other output feeds the same instance already: no 'did you mean' it, the
    outputs there are (none) instead."""
    from types import SimpleNamespace as V
    from orchestrator.cosim.system import _port_hint
    variables = {"u": V(causality="output"), "u_cmd": V(causality="input")}
    assert _port_hint("du", variables, ("output",), {"u"}) == " (its other outputs: none)"
    assert _port_hint("du", variables, ("output",), set()) == " (did you mean 'u'?)"


def test_a_misspelt_fmu_name_hides_no_other_problem(fmu_dir, tmp_path, capsys):
    """The actuator's FMU misspelt and a plant stiffness below 0 on the command line: both,
    blamed on the file and the command line (before, the name alone: the FMUs' checks ran
    only once every file opened)."""
    path = scenario(tmp_path, actuator="IdealActuatr")
    assert main(["show", str(path), "--set", "plant.k1=-3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"pipo-cosim: error: {path} and the command line: 2 problems: ")
    assert "instances.actuator.fmu: fmu = 'IdealActuatr' is neither a built FMU (did you mean 'IdealActuator'?)" in err
    assert "--set plant.k1=-3: k1 = -3.0 N/m must be >= 0" in err

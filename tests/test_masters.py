"""SSP export/import and the FMUs in other masters: Ecos's C++ program, libcosim, fmpy."""
from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator import load_scenario, simulate
from orchestrator.api import System
from orchestrator.cli import main
from orchestrator.cosim.errors import InputError
from orchestrator.interop.ssp import export_ssp, read_ssp
from orchestrator.interop.ssv import NS, SSV_SOURCE
from orchestrator.pipo.builtin import builtin_names

DATA = Path(__file__).parent / "data"

REQUIRED = os.environ.get("PIPO_COSIM_REQUIRE_MASTERS") == "1"   # set by .ci/run: never skip in CI


def _need(module):
    """The module, or a skip outside CI when it (or a library it loads, such as Ecos's
    libtbb12) is missing."""
    if REQUIRED:
        return __import__(module)
    try:
        return __import__(module)
    except (ImportError, OSError) as exc:
        pytest.skip(f"{module} not usable here: {exc}")


def _export(tmp_path, name="sdof-paper", **overrides):
    scn = load_scenario(name, **overrides)
    with System(scn) as system:
        warnings = export_ssp(system, tmp_path / f"{scn.name}.ssp")
    return scn, tmp_path / f"{scn.name}.ssp", warnings


def test_ssp_round_trip_gives_the_same_run(fmu_dir, tmp_path):
    scn, ssp, warnings = _export(tmp_path, "sdof-switch-on", delays={"controller.x": 0.002}, stop_time=6)
    text = " ".join(warnings)
    assert "latencies" in text and "events" in text and "gauss-seidel" in text
    with zipfile.ZipFile(ssp) as zf:
        names = set(zf.namelist())
        ssd = zf.read("SystemStructure.ssd").decode()
    assert {"SystemStructure.ssd", "resources/Plant1DOF.fmu", "resources/PIPOController.fmu"} <= names
    assert 'osp:StepSizeHint value="0.001"' in ssd and 'osp:StepSizeHint value="0.0001"' in ssd
    assert '<ssv:Parameter name="v1_start">' in ssd
    direct = simulate(scn)
    again = simulate(load_scenario(str(ssp)))
    assert again.summary["loop_delay_s"] == direct.summary["loop_delay_s"]
    for name in ("plant.x1", "actuator.u", "controller.u_cmd"):
        assert np.array_equal(direct[name], again[name])


def test_two_fmu_files_of_one_name_stay_two_in_the_archive(fmu_dir, tmp_path):
    """A servo copied under the ideal actuator's file name, beside the built one: each
    keeps its own file in the archive, and the archive runs as the file does, bit for bit."""
    from orchestrator.pipo.builtin import SCENARIO_DIR
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "IdealActuator.fmu").write_bytes((Path(fmu_dir) / "ServoActuator.fmu").read_bytes())
    path = tmp_path / "two.toml"
    path.write_text((SCENARIO_DIR / "sdof-paper.toml").read_text().split("# Expectations")[0].replace(
        'fmu = "IdealActuator"', 'fmu = "sub/IdealActuator.fmu"\nparameters = { kp = 5.0 }').replace(
        "[[connections]]", '[instances.spare]\nfmu = "IdealActuator"\nstep_size = 1e-4\n\n[[connections]]\n'
        'from = "controller.u_cmd"\nto = "spare.u_cmd"\n\n[[connections]]', 1))
    scn = load_scenario(str(path), stop_time="0.2")
    with System(scn) as system:
        export_ssp(system, tmp_path / "two.ssp")
    with zipfile.ZipFile(tmp_path / "two.ssp") as zf:
        ssd = zf.read("SystemStructure.ssd").decode()
        assert zf.read("resources/IdealActuator.fmu") == (tmp_path / "sub" / "IdealActuator.fmu").read_bytes()
        assert zf.read("resources/IdealActuator-2.fmu") == (Path(fmu_dir) / "IdealActuator.fmu").read_bytes()
    assert 'name="actuator" source="resources/IdealActuator.fmu"' in ssd
    assert 'name="spare" source="resources/IdealActuator-2.fmu"' in ssd
    direct, again = simulate(scn), simulate(load_scenario(str(tmp_path / "two.ssp")))
    assert np.array_equal(direct["plant.x1"], again["plant.x1"])
    from orchestrator.interop.ssp import archive_names     # a file already named as the number would be keeps it
    assert archive_names({"a": "/x/a/A.fmu", "b": "/x/b/A.fmu", "c": "/x/c/A-2.fmu", "d": "/x/a/A.fmu"}) == {
        "a": "resources/A.fmu", "b": "resources/A-3.fmu", "c": "resources/A-2.fmu", "d": "resources/A.fmu"}


def _rewrite(ssp: Path, out: Path, edit_ssd=None, drop=(), replace=None) -> Path:
    """A copy of an archive with its SSD edited (``edit_ssd(root)``), members dropped and
    members replaced ({name: bytes})."""
    replace = replace or {}
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            if name in drop:
                continue
            data = replace.get(name, zin.read(name))
            if name == "SystemStructure.ssd" and edit_ssd:
                root = ET.fromstring(data)
                edit_ssd(root)
                data = ET.tostring(root, encoding="utf-8", xml_declaration=True)
            zout.writestr(name, data)
    return out


def _our_annotation(root):
    return next(a for a in root.findall("ssd:System/ssd:Annotations/ssc:Annotation", NS)
                if a.get("type") == "org.pipo-cosim.scenario")


def _to_the_old_form(root):
    """As export-ssp wrote archives before the pc:Scenario element: the TOML as the
    annotation's own text, parameters only inline (no .ssv file)."""
    ann = _our_annotation(root)
    element = ann.find("pc:Scenario", NS)
    ann.text = element.text
    ann.remove(element)
    system = root.find("ssd:System", NS)
    system.remove(system.find("ssd:ParameterBindings", NS))


def test_archive_in_the_old_annotation_form_still_gives_the_same_run(fmu_dir, tmp_path):
    scn, ssp, _ = _export(tmp_path, "sdof-switch-on", delays={"controller.x": 0.002}, stop_time=5)
    old = _rewrite(ssp, tmp_path / "old.ssp", _to_the_old_form, drop={SSV_SOURCE})
    with zipfile.ZipFile(old) as zf:
        assert SSV_SOURCE not in zf.namelist()
        assert '<ssc:Annotation type="org.pipo-cosim.scenario">stop_time = 5' in zf.read("SystemStructure.ssd").decode()
    direct, again = simulate(scn), simulate(load_scenario(str(old)))
    assert again.summary["loop_delay_s"] == direct.summary["loop_delay_s"]
    for name in ("plant.x1", "actuator.u", "controller.u_cmd"):
        assert np.array_equal(direct[name], again[name])


def _schema_cases():
    cases = [(name, {}) for name in builtin_names()]      # sdof-switch-on and the experiments have events
    cases += [("sdof-paper", {"delays": {"controller.x": 0.002, "plant.u": "1/1000"}}),
              ("sdof-paper", {"instance_keys": {"controller": {"offset": "1/2000"}}}),
              ("sdof-paper", {"instance_keys": {"controller": {"jitter": "1e-4", "jitter_seed": 7}}})]
    return cases


def test_every_archive_validates_against_the_ssp_schemas(fmu_dir, tmp_path):
    from fmpy.ssp.ssd import read_ssd, read_ssv
    checked = set()
    for k, (name, overrides) in enumerate(_schema_cases()):
        scn = load_scenario(name, **overrides)
        ssp = tmp_path / f"case{k}.ssp"
        with System(scn) as system:
            export_ssp(system, ssp)
            expected = {f"{n}.{p}": v for n, i in scn.instances.items() for p, v in i.parameters.items()}
        ssd = read_ssd(str(ssp), validate=True)           # the SSD, and the .ssv it binds, against the XSDs
        assert [b.source for b in ssd.system.parameterBindings] == [SSV_SOURCE]
        ssv = read_ssv(str(ssp), resource=SSV_SOURCE, validate=True)
        assert {p.name for p in ssv.parameters} == set(expected)
        checked |= {"events"} if scn.events else set()
        checked |= {"delays"} if any(c.delay for c in scn.connections) else set()
        checked |= {"offsets"} if any(i.offset for i in scn.instances.values()) else set()
        checked |= {"jitter"} if any(i.jitter for i in scn.instances.values()) else set()
    assert checked == {"events", "delays", "offsets", "jitter"}
    # refused: the scenario as the annotation's text (the old form), and a Real that is no number
    with pytest.raises(Exception, match="Character content other than whitespace"):
        read_ssd(str(_rewrite(ssp, tmp_path / "old.ssp", _to_the_old_form)), validate=True)
    with zipfile.ZipFile(ssp) as zf:
        bad_ssv = zf.read(SSV_SOURCE).replace(b'value="', b'value="x', 1)
    with pytest.raises(Exception, match="not a valid value of the atomic type 'xs:double'|xs:double"):
        read_ssd(str(_rewrite(ssp, tmp_path / "bad.ssp", replace={SSV_SOURCE: bad_ssv})), validate=True)


def test_ssp_from_another_tool_without_our_annotation(fmu_dir, tmp_path):
    """Only the standard parts: components, parameters (the system's .ssv file alone, no
    inline sets), step-size hints, connections."""
    _, ssp, _ = _export(tmp_path, stop_time=1)

    def standard_only(root):
        root.find("ssd:System/ssd:Annotations", NS).remove(_our_annotation(root))
        for comp in root.findall("ssd:System/ssd:Elements/ssd:Component", NS):
            for bindings in comp.findall("ssd:ParameterBindings", NS):
                comp.remove(bindings)
    folder = tmp_path / "plain"
    with zipfile.ZipFile(_rewrite(ssp, tmp_path / "plain.ssp", standard_only)) as zf:
        zf.extractall(folder)
    assert "pipo-cosim.scenario" not in (folder / "SystemStructure.ssd").read_text()
    assert "ssv:ParameterSet" not in (folder / "SystemStructure.ssd").read_text()
    doc = read_ssp(folder / "SystemStructure.ssd")
    assert doc["simulation"]["stop_time"] == 1.0 and "algorithm" not in doc["simulation"]
    assert doc["instances"]["controller"]["step_size"] == 1e-3
    assert doc["instances"]["plant"]["parameters"] == {"v1_start": 1.0}
    res = simulate(load_scenario(str(folder / "SystemStructure.ssd")))
    ref = simulate(load_scenario("sdof-paper", algorithm="jacobi", stop_time=1))
    assert np.array_equal(res["plant.x1"], ref["plant.x1"])


def test_bad_ssp_is_one_line(tmp_path, capsys):
    bad = tmp_path / "broken.ssp"
    bad.write_bytes(b"not a zip")
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an SSP archive" in err[0]


def test_ecos_program_runs_the_exported_ssp(fmu_dir, tmp_path):
    _need("ecospy")
    from orchestrator.interop.crosscheck import compare
    from orchestrator.interop.masters import run_ecos
    # one step size for every instance: Ecos and our Jacobi schedule then coincide
    scn, ssp, _ = _export(tmp_path, steps={"controller": 1e-4}, algorithm="jacobi", stop_time=1)
    theirs = run_ecos(ssp, 1e-4, 1.0, tmp_path / "ecos")
    ours = simulate(scn)
    diff, _, n = compare(ours.time, ours["plant.x1"], theirs["plant.x1"])
    assert n == 1001
    # Ecos prints six decimals: 5e-7 m is the rounding of its CSV, so the runs agree to it
    assert theirs["plant.x1"].resolution == 5e-7 and diff <= 5e-7 * (1 + 1e-9)
    assert np.max(np.abs(ours["plant.x1"])) > 0.04
    assert {"Real", "Integer", "Boolean"} <= {s.type for s in theirs.values()}   # every column read


def test_libcosim_ssp_loader_with_decimation(fmu_dir, tmp_path):
    _need("libcosimpy")
    from orchestrator.interop.crosscheck import compare
    from orchestrator.interop.masters import run_libcosim_ssp
    scn, ssp, _ = _export(tmp_path, algorithm="jacobi", stop_time=1)   # plant 0.1 ms, controller 1 ms
    theirs = run_libcosim_ssp(ssp, 1.0, ("plant.x1", "controller.u_cmd"), 1e-4)
    ours = simulate(scn)
    for sig in ("plant.x1", "controller.u_cmd"):
        diff, _, n = compare(ours.time, ours[sig], theirs[sig])
        assert n >= 999 and diff < 1e-12
    # against our Gauss-Seidel schedule the difference is the master's lag, not rounding
    gs = simulate(load_scenario("sdof-paper", stop_time=1))
    assert compare(gs.time, gs["plant.x1"], theirs["plant.x1"])[0] > 1e-5


def test_libcosim_api_assembly(fmu_dir):
    _need("libcosimpy")
    from orchestrator.interop.crosscheck import compare
    from orchestrator.interop.masters import run_libcosim_api
    scn = load_scenario("mdof-paper", steps={"controller": 5e-4}, algorithm="jacobi", stop_time=2)
    with System(scn) as system:
        theirs = run_libcosim_api(system, 5e-4, 2.0, ("plant.x1", "plant.x3"))
    ours = simulate(scn)
    for sig in ("plant.x1", "plant.x3"):
        diff, _, n = compare(ours.time, ours[sig], theirs[sig])
        assert n >= 1999 and diff < 1e-12


@pytest.mark.parametrize("name", ["Plant1DOF", "Plant3DOF", "PIPOController", "ServoActuator", "IdealActuator"])
def test_each_fmu_alone_in_fmpy(fmu_paths, name):
    from fmpy import read_model_description, simulate_fmu
    path = fmu_paths[name]
    md = read_model_description(str(path))
    res = simulate_fmu(str(path), output=[v.name for v in md.modelVariables if v.causality == "output"][:2])
    assert res["time"][-1] == pytest.approx(float(md.defaultExperiment.stopTime))
    assert len(res) > 10


def test_libpython_for_c_hosts():
    from orchestrator.interop.masters import host_environment, libpython_path
    lib = libpython_path()
    assert lib is not None and lib.is_file()
    assert str(lib) in host_environment({})["LD_PRELOAD"]


# ------------------------------------------------------------------ crosscheck


def _row(out: str, signal: str) -> list:
    """The fields of a signal's line in crosscheck's table."""
    return next(line.split() for line in out.splitlines() if line.split()[:1] == [signal])


def test_crosscheck_fmpy_ssp_agrees_on_every_output(fmu_dir, capsys):
    """FMPy's SSP master, with the archive's own .ssv, against our Jacobi run at one step."""
    code = main(["crosscheck", "sdof-paper", "--master", "fmpy-ssp", "--step", "controller=1e-4",
                 "--algorithm", "jacobi", "--stop-time", "1", "--tol", "1e-12"])
    out = capsys.readouterr().out
    assert code == 0, out
    x1 = _row(out, "plant.x1")
    # FMPy labels a row with its step's start: aligned, all 1000 instants after t = 0 agree
    assert float(x1[1]) <= 1e-12 and int(x1[3]) == 1000 and float(x1[4]) > 0.04
    for signal in ("plant.v1", "plant.a1", "controller.u_cmd", "controller.du_cmd", "actuator.u", "actuator.du"):
        assert _row(out, signal)[-1] == "ok"


def test_crosscheck_takes_a_relative_out_and_refuses_a_negative_tolerance(fmu_dir, tmp_path, monkeypatch, capsys):
    """--out as typed, relative: FMPy's SSP master wants a file URI of it (a ValueError
    before: "relative path can't be expressed as a file URI"); --tol below 0 marked every
    output over."""
    pytest.importorskip("fmpy")
    monkeypatch.chdir(tmp_path)
    assert main(["crosscheck", "sdof-paper", "--master", "fmpy-ssp", "--step", "controller=1e-4",
                 "--algorithm", "jacobi", "--stop-time", "0.1", "--out", "cc"]) == 0
    capsys.readouterr()
    assert main(["crosscheck", "sdof-paper", "--tol", "-1"]) == 2
    assert "--tol -1: a tolerance is >= 0" in capsys.readouterr().err


def test_crosscheck_refuses_what_is_not_like_for_like(fmu_dir, capsys):
    assert main(["crosscheck", "sdof-switch-on", "--master", "fmpy-ssp", "--stop-time", "4.2"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0]
    assert "controller.enable = True at 4 s" in err[0] and "one step size for every instance" in err[0]
    assert "algorithm gauss-seidel -> jacobi" in captured.out


def test_crosscheck_says_what_it_changed(fmu_dir, capsys):
    _need("libcosimpy")
    code = main(["crosscheck", "sdof-paper", "--delay", "controller.x=0.002", "--stop-time", "0.5"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "changed: algorithm gauss-seidel -> jacobi" in out
    assert "changed: dropped the delays of 1 connection(s) (controller.x 2 ms)" in out
    assert float(_row(out, "plant.x1")[1]) < 1e-12 and _row(out, "actuator.du")[-1] == "ok"


@pytest.fixture(scope="module")
def lag_fmu(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder
    out = tmp_path_factory.mktemp("lag")
    FmuBuilder.build_FMU(DATA / "LabelledLag.py", dest=out)
    return out / "LabelledLag.fmu"


LAG_RING = """
description = "two lags in a ring, each labelled by a String parameter"
[simulation]
stop_time = 1.0
algorithm = "jacobi"
output_interval = 0.01
[instances.a]
fmu = "{fmu}"
step_size = 0.01
parameters = {{ y0 = 1.0, tau = 0.3, label = 'first, "quoted", with commas' }}
[instances.b]
fmu = "{fmu}"
step_size = 0.01
parameters = {{ tau = 0.7, label = "second" }}
[[connections]]
from = "a.y"
to = "b.u"
[[connections]]
from = "b.y"
to = "a.u"
"""


@pytest.fixture
def lag_ring(lag_fmu, tmp_path, monkeypatch):
    """The scenario file, with every temporary file of this process and its children going
    to a folder of its own (which crosscheck must leave empty)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    path = tmp_path / "ring.toml"
    path.write_text(LAG_RING.format(fmu=lag_fmu.as_posix()))
    yield path
    assert list(tmp.iterdir()) == []


def test_lag_ring_against_its_recursion(lag_ring):
    """Jacobi with explicit Euler in each FMU: [a, b] <- [a + h (b - a)/0.3, b + h (a - b)/0.7]."""
    res = simulate(load_scenario(str(lag_ring)))
    a, b, h = 1.0, 0.0, 0.01
    expected = [(a, b)]
    for _ in range(100):
        a, b = a + h * (b - a) / 0.3, b + h * (a - b) / 0.7
        expected.append((a, b))
    expected = np.array(expected)
    assert np.max(np.abs(res["a.y"] - expected[:, 0])) < 1e-15
    assert np.max(np.abs(res["b.y"] - expected[:, 1])) < 1e-15


def test_string_parameter_fmu_through_crosscheck(lag_ring, capsys):
    _need("libcosimpy")
    assert main(["crosscheck", str(lag_ring), "--master", "libcosim"]) == 0
    out = capsys.readouterr().out
    assert _row(out, "a.y")[-1] == "ok" and _row(out, "b.y")[-1] == "ok"
    # FMPy's SSP master cannot set String parameters, and gives a.y's consumer 0 at first
    assert main(["crosscheck", str(lag_ring), "--master", "fmpy-ssp"]) == 2
    err = capsys.readouterr().err
    assert "String parameter(s) label" in err and "a.y = 1 at t = 0" in err


def test_crosscheck_exit_1_beyond_the_tolerance(lag_ring, capsys):
    _need("libcosimpy")
    # jitter libcosim does not apply: refused, and forced the runs differ by far more than 1e-9
    jitter = ["crosscheck", str(lag_ring), "--master", "libcosim", "--jitter", "a=0.002:3"]
    assert main(jitter) == 2
    assert "offsets or jitter on a" in capsys.readouterr().err
    assert main(jitter + ["--force"]) == 1
    out = capsys.readouterr().out
    a = _row(out, "a.y")
    assert a[-1] == "OVER" and float(a[1]) > 1e-6
    assert "differ beyond the tolerance: a.y" in out


def test_ecos_reads_string_columns_through_crosscheck(lag_ring, capsys):
    _need("ecospy")
    assert main(["crosscheck", str(lag_ring), "--master", "ecos"]) == 0
    out = capsys.readouterr().out
    assert "ecos wrote 10 column(s): 8 Real, 2 String" in out
    assert float(_row(out, "a.y")[5]) == pytest.approx(5e-7)   # its default tolerance: the CSV's rounding
    assert main(["crosscheck", str(lag_ring), "--master", "ecos", "--tol", "1e-9"]) == 1
    assert _row(capsys.readouterr().out, "a.y")[-1] == "OVER"


def test_ecos_csv_rows_whose_strings_hold_the_separator(tmp_path):
    from orchestrator.interop.ecos_csv import read_ecos_csv
    path = tmp_path / "r.csv"
    path.write_text("iterations, time, a::s[STR], a::x[REAL], a::n[INT], b::t[STR], b::on[BOOL]\n"
                    "0, 0, one, 2, 0.500000, 3, x, 1\n"
                    "1, 0.1, plain, 0.250000, 4, a, b, c, 0\n")
    cols = read_ecos_csv(path)
    assert list(cols["a.s"].values) == ["one, 2", "plain"] and list(cols["b.t"].values) == ["x", "a, b, c"]
    assert list(cols["a.x"].values) == [0.5, 0.25] and cols["a.x"].resolution == 5e-7
    assert list(cols["a.n"].values) == [3, 4] and list(cols["b.on"].values) == [True, False]


def test_fmpy_ssp_is_refused_a_folder_its_fmus_would_crash_in(fmu_dir, tmp_path, capsys):
    """FMPy hands a pythonfmu FMU the percent-encoded URI of its extraction folder, which
    pythonfmu takes for a path: a '+' in --out crashed the crosscheck (exit 139, after our
    own run). It is refused at once, naming the character; a plain folder runs."""
    from orchestrator.cli import main
    assert main(["crosscheck", "sdof-paper", "--master", "fmpy-ssp", "--step", "controller=1e-4", "--stop-time", "0.05",
                 "--out", str(tmp_path / "x+y")]) == 2
    said = capsys.readouterr().err
    assert "FMPy's SSP master would extract the FMUs there" in said and "'+'" in said
    assert not (tmp_path / "x+y").exists()

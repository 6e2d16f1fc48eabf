"""The command line as a new user meets it (issue 17, items 3-10 and 13-14): options in
either place, bad parameters found before a run, overrides named as typed and reported
with the file's problems, units, hints, help that matches the README, the run's echo,
the modal fit after an excitation, and an interrupted run that is not judged."""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from orchestrator import load_scenario, simulate
from orchestrator.api import read_document
from orchestrator.cli import main, make_parser
from orchestrator.cli_help import EXAMPLES
from orchestrator.cosim.scenario import closest
from orchestrator.pipo.analysis import dominant_damping, fit_window_end, modal_fit
from orchestrator.studies.sweep_grid import SWEEP_DIR
from new_python import last_line
from stepping import STOP_S, interrupted_run

README = Path(__file__).resolve().parents[1] / "README.md"


def _err_line(capsys) -> str:
    lines = [ln for ln in capsys.readouterr().err.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    return lines[0]


def _help_text(capsys, *args) -> str:
    with pytest.raises(SystemExit) as done:
        main([*args, "--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


# ------------------------------------------------------------------ items 4-6: found early, named as typed

@pytest.mark.parametrize("where", ["before", "after"])
def test_verbose_before_or_after_the_command(fmu_dir, tmp_path, capsys, where):
    args = ["run", "sdof-paper", "--set", "controler.g1=1", "--out", str(tmp_path / "o")]
    args = ["--verbose", *args] if where == "before" else [*args, "--verbose"]
    assert main(args) == 2
    err = capsys.readouterr().err.splitlines()
    assert "  - --set controler.g1=1: unknown instance 'controler' (did you mean 'controller'?)" in err


@pytest.mark.parametrize("command", ["show", "analyze", "run"])
def test_a_step_too_long_for_tustin_is_refused_before_anything_runs(fmu_dir, tmp_path, capsys, command):
    omega = load_scenario("sdof-paper").instances["controller"].parameters["omega1"]   # rad/s
    extra = ["--out", str(tmp_path / "o")] if command == "run" else []
    assert main([command, "sdof-paper", "--step", "controller=0.2", *extra]) == 2
    # components.pipo.discretise: Tustin pre-warped at omega needs omega T < pi
    assert _err_line(capsys) == (
        f"pipo-cosim: error: command line: --step controller=0.2: T = 0.2 s is too long for the controller's "
        f"Tustin discretisation: omega1 = {omega:.6g} rad/s needs omega1 T < pi, so T < {math.pi / omega:.6g} s "
        f"(or discretization = 2, exact with a held input)")
    assert not (tmp_path / "o").exists()


def test_file_and_override_problems_come_together_named_as_written(fmu_dir, tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text(open(load_scenario("sdof-paper").source).read().replace("[analysis]\n", "[analysis]\nsignl = 1\n"))
    assert main(["show", str(path), "--set", "controller.gain1=0.2", "--step", "controller=abc",
                 "--set", "controller.ma_window=abc"]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"pipo-cosim: error: {path} and the command line: 4 problems: ")
    for problem in ("[analysis]: unknown key 'signl' (did you mean 'signal'?)",
                    "--step controller=abc: expected seconds: a number, 'a/b', '10 ms', '250 us' or a rate such as "
                    "'700 Hz', got 'abc'",
                    "--set controller.gain1=0.2: 'controller' (PIPOController) has no parameter 'gain1' "
                    "(did you mean 'g1'?)",
                    "--set controller.ma_window=abc: expected an Integer, got 'abc'"):
        assert problem in line


@pytest.mark.parametrize("command", ["show", "run", "crosscheck"])
def test_a_misspelt_table_hides_none_of_the_problems_found_against_the_fmus(fmu_dir, tmp_path, capsys, command):
    """[simulaton] for [simulation] leaves no stop time: the parameter and the connection
    the FMUs do not have are still said, in the same line (crosscheck too, which plans its
    comparison from the file before it opens the FMUs: a bad step size was an internal error)."""
    path = tmp_path / "mine.toml"
    text = open(load_scenario("sdof-paper").source).read()
    for old, new in (("[simulation]", "[simulaton]"), ("g1 = 0.1", "g1 = 0.1, gain9 = 3"),
                     ('from = "plant.x1"', 'from = "plant.x9"'), ("step_size = 1e-3", 'step_size = "fast"')):
        text = text.replace(old, new, 1)
    path.write_text(text)
    assert main([command, str(path)]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"pipo-cosim: error: {path}: 5 problems: ")
    for problem in ("top level: unknown key 'simulaton' (did you mean 'simulation'?)",
                    "[simulation]: missing required key 'stop_time'",
                    "instances.controller.step_size: expected seconds",
                    "instances.controller.parameters.gain9: 'controller' (PIPOController) has no parameter 'gain9'",
                    "connections[1].from: 'plant' (Plant1DOF) has no variable 'x9' (did you mean 'x1'?)"):
        assert problem in line


def test_a_misspelt_required_key_is_said_once_and_nothing_follows_from_it(fmu_dir, tmp_path, capsys):
    """'fmuu' for 'fmu' leaves the controller out of what is checked against the FMUs: its
    connections are still made (the actuator's u_cmd is connected in the file), and the
    key is not also reported missing; likewise 'stop_tme'."""
    text = open(load_scenario("sdof-paper").source).read()
    for old, new, said in (('fmu = "PIPOController"', 'fmuu = "PIPOController"',
                            "instances.controller: unknown key 'fmuu' (did you mean 'fmu'?)"),
                           ("stop_time = 10.0", "stop_tme = 10.0",
                            "[simulation]: unknown key 'stop_tme' (did you mean 'stop_time'?)")):
        path = tmp_path / "mine.toml"
        path.write_text(text.replace(old, new, 1))
        assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
        assert _err_line(capsys) == f"pipo-cosim: error: {path}: {said}"
        assert not (tmp_path / "out").exists()


def test_an_option_value_not_among_its_choices_is_said_with_every_other_problem(fmu_dir, tmp_path, capsys):
    assert main(["run", "--algorithm", "gauss", "--record", "outptus", "--set", "controller.g1=abc",
                 "--out", str(tmp_path / "out")]) == 2
    assert _err_line(capsys) == (
        "pipo-cosim: error: command line: 3 problems: --algorithm gauss: 'gauss' is not one of 'jacobi', "
        "'gauss-seidel' (did you mean 'gauss-seidel'?); --record outptus: 'outptus' is not one of 'both', "
        "'outputs', 'inputs' (did you mean 'outputs'?); --set controller.g1=abc: expected a Real, got 'abc'")
    assert not (tmp_path / "out").exists()
    empty = tmp_path / "empty.toml"                  # a file that cannot even be checked: both still said
    empty.write_text("[simulation]\nstop_time = 1\n")
    assert main(["run", str(empty), "--record", "outptus", "--algorithm", "gauss"]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"pipo-cosim: error: {empty} and the command line: 3 problems: --record outptus: ")
    assert "--algorithm gauss: 'gauss' is not one of" in line and "[instances]: a scenario needs at least one instance" in line
    broken = tmp_path / "broken.toml"                # a file that cannot be read at all: the options still said
    broken.write_text("this is = not toml [\n")
    assert main(["run", str(broken), "--record", "outptus", "--algorithm", "gauss"]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"pipo-cosim: error: {broken} and the command line: 3 problems: --record outptus: ")
    assert "; --algorithm gauss: 'gauss' is not one of 'jacobi', 'gauss-seidel' (did you mean 'gauss-seidel'?); " \
           "not valid TOML" in line


def test_an_option_given_no_value_is_said_with_every_other_problem(fmu_dir, tmp_path, capsys):
    """An option last, or before another option, has no value: said in the one line with
    the file's problems and the other options' (argparse would stop at the first), and
    nothing runs; a negative number after an option is its value."""
    path = tmp_path / "mine.toml"
    path.write_text(open(load_scenario("sdof-paper").source).read().replace("stop_time = 10.0", "stop_tme = 10.0"))
    assert main(["run", str(path), "--set", "controller.g9=1", "--out", str(tmp_path / "out"),
                 "--output-variables", "--stop-time"]) == 2
    assert _err_line(capsys) == (
        f"pipo-cosim: error: {path} and the command line: 4 problems: --output-variables: expected a value, PATTERN; "
        "--stop-time: expected a value, SECONDS; [simulation]: unknown key 'stop_tme' (did you mean 'stop_time'?); "
        "--set controller.g9=1: 'controller' (PIPOController) has no parameter 'g9' (did you mean 'g1'?)")
    assert not (tmp_path / "out").exists()
    assert main(["sweep", "--grid", "controller.g1=0.1", "--workers"]) == 2        # nothing else wrong
    assert _err_line(capsys) == "pipo-cosim: error: command line: --workers: expected a value, WORKERS"
    said = "[simulation]: unknown key 'stop_tme' (did you mean 'stop_time'?)"
    assert main(["sweep", str(path), "--grid", "controller.g1=0.1", "--workers"]) == 2      # a sweep's file checked
    assert _err_line(capsys) == (f"pipo-cosim: error: {path} and the command line: 2 problems: --workers: expected "
                                 f"a value, WORKERS; {said}")
    assert main(["test", str(path), "--workers"]) == 2                   # and a test's, each named by its file
    assert _err_line(capsys) == (f"pipo-cosim: error: the scenarios tested and the command line: 2 problems: "
                                 f"--workers: expected a value, WORKERS; {path}: {said}")
    with pytest.raises(SystemExit):                              # beside a word not taken: in argparse's line
        main(["show", str(path), "--stop-time", "--bogus"])
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(
        "unrecognized arguments: --bogus; --stop-time: expected a value, SECONDS "
        "(`pipo-cosim show --help` lists the options)")
    assert main(["show", "--stop-time", "-1e-3"]) == 2          # argparse alone would take '-1e-3' for an option
    assert _err_line(capsys) == "pipo-cosim: error: command line: --stop-time -1e-3: must be > 0 s, got -0.001"
    assert main(["show", "--output-variables", "-", "--stop-time", "0.5"]) == 2     # '-' is a value, as to argparse
    assert _err_line(capsys).startswith("pipo-cosim: error: command line: --output-variables -: '-' matches no")


def test_items_not_key_value_and_options_given_twice_join_the_other_problems(fmu_dir, tmp_path, capsys):
    """Not one at a time: an item without '=', a key or an option given twice with two
    values (argparse would keep the last alone), the file's problem, and a connection a
    --delay names by the wrong output (said with the one it has), in one line."""
    path = tmp_path / "mine.toml"
    path.write_text(open(load_scenario("sdof-paper").source).read().replace("[analysis]\n", "[analysis]\nsignl = 1\n"))
    assert main(["show", str(path), "--set", "controller.g1", "--set", "controller.zeta_f=0.2", "--set",
                 "controller.zeta_f=0.3", "--stop-time", "1", "--stop-time", "2",
                 "--delay", "plant.x2->controller.x=10ms"]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"pipo-cosim: error: {path} and the command line: 5 problems: ")
    for problem in ("--stop-time: given more than once (1, 2): give it once",
                    "--set controller.g1: expected KEY=VALUE",
                    "--set controller.zeta_f: given twice (0.2, 0.3): give it once",
                    "[analysis]: unknown key 'signl' (did you mean 'signal'?)",
                    "--delay plant.x2->controller.x=10ms: no connection from 'plant.x2' to 'controller.x': "
                    "'controller.x' is connected from 'plant.x1'"):
        assert problem in line
    assert main(["show", "--set", "controller.g1", "=", "0.2", "--set", "controller.g2", "=0.1", "--set",
                 "controller.g3=", "0", "--set", "controller.g4", "=", "--stop-time=1", "--stop-time=2"]) == 2
    spaced = "KEY=VALUE is one word: no spaces around '='"
    assert _err_line(capsys) == (f"pipo-cosim: error: command line: 5 problems: --set controller.g1 = 0.2: {spaced}; "
                                 f"--set controller.g2 =0.1: {spaced}; --set controller.g3= 0: {spaced}; --set "
                                 f"controller.g4 =: {spaced}; --stop-time: given more than once (1, 2): give it once")
    assert main(["show", "--set", "controller.g2=0.5", "--set", "controller.omega2=abc"]) == 2    # no stand-in said
    assert _err_line(capsys) == "pipo-cosim: error: command line: --set controller.omega2=abc: expected a Real, got 'abc'"


def test_a_misspelt_order_or_a_value_of_the_wrong_type_hides_no_other_problem(fmu_dir, tmp_path, capsys):
    """A misspelt name in [simulation] order is said once (not also as a list that lacks
    an instance) and the connections are still checked; a parameter of the wrong type
    leaves the FMU's model to check the others (components.pipo: zeta_f > 0, discretization
    1 or 2)."""
    path = tmp_path / "mine.toml"
    text = open(load_scenario("sdof-paper").source).read()
    path.write_text(text.replace('algorithm = "gauss-seidel"', 'algorithm = "gauss-seidel"\norder = ["plant", '
                                 '"controler", "actuator"]').replace('to = "controller.x"', 'to = "controller.xx"'))
    assert main(["show", str(path), "--set", "controller.gain1=1"]) == 2
    assert _err_line(capsys) == (
        f"pipo-cosim: error: {path} and the command line: 3 problems: simulation.order: unknown instance 'controler' "
        "(did you mean 'controller'?); --set controller.gain1=1: 'controller' (PIPOController) has no parameter "
        "'gain1' (did you mean 'g1'?); connections[1].to: 'controller' (PIPOController) has no variable 'xx' (did "
        "you mean 'x'?)")
    assert main(["show", "--set", "controller.g1=true", "--set", "controller.zeta_f=0", "--set",
                 "controller.discretization=3"]) == 2
    line = _err_line(capsys)
    assert line.startswith("pipo-cosim: error: command line: 3 problems: ")
    for problem in ("--set controller.zeta_f=0: zeta_f = 0.0 must be > 0",
                    "--set controller.discretization=3: discretization = 3 must be one of 1 (tustin), 2 (zoh)",
                    "--set controller.g1=true: expected a Real, got True"):
        assert problem in line


def test_an_archive_after_an_options_values_is_the_archive_in_its_place(fmu_dir, tmp_path):
    """export-ssp's OUT.ssp after --output-variables would be one more pattern to argparse:
    it is the archive, after the scenario (never in its place: the scenario file is left
    as it is), and so is a scenario typed there before it."""
    path = tmp_path / "mine.toml"
    text = open(load_scenario("sdof-paper").source).read()
    path.write_text(text)
    assert main(["export-ssp", str(path), "--output-variables", "plant.*", str(tmp_path / "a.ssp")]) == 0
    assert main(["export-ssp", "--output-variables", "plant.*", str(path), str(tmp_path / "b.ssp")]) == 0
    assert path.read_text() == text
    assert all(zipfile.is_zipfile(tmp_path / f"{n}.ssp") for n in "ab")


def test_tunes_limits_are_said_with_the_files_problems(fmu_dir, tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text(open(load_scenario("sdof-paper").source).read().replace("stop_time = 10.0", "stop_tme = 10.0"))
    assert main(["tune", str(path), "--max-stroke", "abc", "--write"]) == 2
    assert _err_line(capsys) == (
        f"pipo-cosim: error: {path} and the command line: 3 problems: --write: expected a value, PATH; [simulation]: "
        "unknown key 'stop_tme' (did you mean 'stop_time'?); --max-stroke abc: expected a length above 0, in m or "
        "with its unit ('5 mm', '0.005 m')")


def test_a_problem_of_the_files_key_and_an_overrides_value_blames_both(fmu_dir, tmp_path, capsys):
    """A time to read from (the file's) at or past the stop time (--stop-time's)."""
    path = tmp_path / "mine.toml"
    path.write_text(open(load_scenario("sdof-paper").source).read().split("# Expectations")[0]
                    + '[[expect]]\nwhat = "peak(plant.x1, 0.8)"\nmax = 1\n')
    assert main(["show", str(path), "--stop-time", "0.5"]) == 2
    assert _err_line(capsys) == (f"pipo-cosim: error: {path} and the command line: expect[1].what: peak(plant.x1, "
                                 "0.8): 0.8 s is not before stop_time (0.5 s) (stop_time set by --stop-time 0.5)")


def test_an_output_file_that_is_a_folder_is_refused_before_the_run(fmu_dir, tmp_path, capsys):
    folder = tmp_path / "there"
    folder.mkdir()
    assert main(["run", "--stop-time", "0.05", "--save-golden", str(folder), "--out", str(tmp_path / "o")]) == 2
    assert _err_line(capsys) == f"pipo-cosim: error: command line: --save-golden {folder}: is a folder: give a file's name " \
                                f"({folder / 'NAME'})"
    assert not (tmp_path / "o").exists()
    assert main(["test", "sdof-paper", "--junit", str(folder)]) == 2
    assert _err_line(capsys) == f"pipo-cosim: error: command line: --junit {folder}: is a folder: give a file's name " \
                                f"({folder / 'NAME'})"


def test_a_scenario_after_an_options_several_values_is_the_scenario(fmu_dir, tmp_path, capsys):
    """argparse would take 'mine.toml' for one more signal to plot, and run sdof-paper."""
    path = tmp_path / "mine.toml"
    path.write_text(open(load_scenario("sdof-paper").source).read())
    assert main(["run", "--plot", "plant.x1", str(path), "--stop-time", "0.05", "--out", str(tmp_path / "o")]) == 0
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["scenario"] == "mine"
    assert "no recorded signal matches" not in capsys.readouterr().err
    assert main(["run", "--plot", "plant.x9", "actuator.*", "--set", "foo", "--out", str(tmp_path / "p")]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: 2 problems: --set foo: expected KEY=VALUE; --plot "
                                 "plant.x9: matches no recorded signal (did you mean 'plant.x1'?)")   # before the run
    assert not (tmp_path / "p").exists()
    assert main(["run", "--plot", "plant.v1", "--output-variables", "controller.*", "plant.x1"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --plot plant.v1: matches only signals that "
                                 "output_variables leaves out (plant.v1)")


def test_warn_damping_takes_a_ratio_or_a_percentage(fmu_dir, tmp_path, capsys):
    """sdof-paper's loop as scheduled: least damping 0.1105 (the sampled model; eq. 8 gives
    0.109 continuous), below 15 % and above 5 %."""
    assert main(["run", "--warn-damping", "15 %", "--stop-time", "0.05", "--out", str(tmp_path / "a")]) == 0
    assert "below --warn-damping 0.15; running it anyway" in capsys.readouterr().err
    assert main(["run", "--warn-damping", "0.05", "--stop-time", "0.05", "--out", str(tmp_path / "b")]) == 0
    assert "--warn-damping" not in capsys.readouterr().err
    assert main(["run", "--warn-damping", "2", "--record", "outptus"]) == 2
    line = _err_line(capsys)
    assert line.startswith("pipo-cosim: error: command line: 2 problems: --record outptus: ")
    assert line.endswith("--warn-damping 2: expected a damping ratio from 0 to 1: 0.05 or '5 %'")


def test_only_override_problems_blame_the_command_line(fmu_dir, capsys):
    assert main(["show", "--set", "controller.gain1=0.2"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --set controller.gain1=0.2: 'controller' "
                                 "(PIPOController) has no parameter 'gain1' (did you mean 'g1'?)")


# ------------------------------------------------------------------ items 7-8: units and hints

def test_units_wherever_a_time_is_given(fmu_dir, capsys):
    assert main(["show", "--delay", "controller.x=10 ms", "--step", "controller=1 kHz", "--stop-time", "500 ms"]) == 0
    out = capsys.readouterr().out
    assert "stop time 0.5 s" in out and "exactly 1/1000 s" in out
    assert re.search(r"plant\.x1 +-> controller\.x +delay 10 ms", out)
    assert main(["show", "--delay", "controller.x=100Hz"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --delay controller.x=100Hz: '100Hz' is a rate, "
                                 "not a time; write seconds, e.g. '10 ms' or '1/100'")
    assert main(["show", "--stop-time", "soon"]) == 2
    assert "Hz" not in _err_line(capsys)          # a stop time is not a period: no rate offered


def test_closest_names_prefer_extensions_then_the_same_length_then_the_earlier():
    assert closest("xl", ["x1", "x2"]) == " (did you mean 'x1'?)"
    assert closest("x1", ["m1", "x1_start", "v1_start"]) == " (did you mean 'x1_start'?)"
    assert closest("controler", ["plant", "controller"]) == " (did you mean 'controller'?)"


def test_hints_fit_what_was_asked_for(fmu_dir, tmp_path, capsys):
    assert main(["show", "--set", "plant.x1=0.01"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --set plant.x1=0.01: 'x1' is a continuous output; "
                                 "only parameters and inputs can be set (did you mean 'x1_start'?)")
    path = tmp_path / "signal.toml"
    path.write_text(open(load_scenario("mdof-paper").source).read().replace('signal = "plant.x1"', 'signal = "plant.xl"'))
    assert main(["show", str(path)]) == 2
    assert "analysis.signal: 'plant' (Plant3DOF) has no variable 'xl' (did you mean 'x1'?)" in _err_line(capsys)


# ------------------------------------------------------------------ item 9: help

def _subcommands() -> dict:
    parser = make_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return action.choices


def test_help_names_every_command_and_every_command_has_an_example(capsys):
    top = _help_text(capsys)
    for name, sub in _subcommands().items():
        assert re.search(rf"^\s+{re.escape(name)}\s", top, re.M), name
        text = _help_text(capsys, name)
        example = EXAMPLES.get(name, "")
        assert example.startswith(f"pipo-cosim {name}"), f"{name}: give it an example in cli_help.EXAMPLES"
        assert f"example:\n  {example}" in text
        assert "--verbose" in text


def _readme_commands() -> list:
    block = README.read_text(encoding="utf-8").split("## Commands", 1)[1].split("```", 2)[1]
    return [ln.split("#")[0].split() for ln in block.splitlines() if ln.startswith("pipo-cosim ")]


def test_help_names_every_command_and_option_the_readme_names(capsys):
    top = _help_text(capsys)
    commands = _readme_commands()
    missing = set(_subcommands()) - {c[1] for c in commands}
    assert not missing, f"README's Commands block does not list {sorted(missing)}"
    for words in commands:
        text = _help_text(capsys, words[1])
        assert words[1] in top
        for option in {w.strip("[]|.").split("=")[0] for w in words if w.strip("[").startswith("--")}:
            assert option in text, (words[1], option)
    overrides = README.read_text(encoding="utf-8").split("Overrides change the file without editing it:", 1)[1]
    run_help = _help_text(capsys, "run")
    for option in set(re.findall(r"`(--[a-z-]+)", overrides.split("\n\n", 1)[0])):
        assert option in run_help, option


def test_the_parser_for_the_words_typed_parses_them_as_the_whole_parser_does():
    """make_parser(words) adds the options of the commands named only: the same answer."""
    import shlex
    for line in list(EXAMPLES.values()) + ["pipo-cosim --verbose run mdof-paper --out list"]:
        argv = shlex.split(line)[1:]
        assert vars(make_parser(argv).parse_args(argv)) == vars(make_parser().parse_args(argv)), argv
    lean = make_parser(["run", "x"])
    choices = next(a for a in lean._actions if a.__class__.__name__ == "_SubParsersAction").choices
    assert set(choices) == set(_subcommands())                     # every command listed in the help
    assert not any(a.dest == "junit" for a in choices["test"]._actions)
    assert any(a.dest == "compare_uncontrolled" for a in choices["run"]._actions)


def test_list_cuts_descriptions_at_a_word(capsys):
    from orchestrator.pipo.builtin import builtin_names
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for name, line in zip(builtin_names(), lines):
        full = " ".join(str(read_document(name)[0].get("description", "")).split())
        shown = line[len(name):].strip()
        assert shown == full or (shown.endswith(" ...") and (full + " ").startswith(shown[:-4] + " ")), line


def test_crosscheck_and_sweep_help_say_what_the_readme_says(capsys):
    from orchestrator.interop.masters import DEFAULT_MASTER
    assert f"(default: {DEFAULT_MASTER})" in " ".join(_help_text(capsys, "crosscheck").split())
    sweep = " ".join(_help_text(capsys, "sweep").split())
    for axis in ("INSTANCE.step_size", "delay(TO)", "INSTANCE.jitter,", "INSTANCE.jitter_seed", "stop_time"):
        assert axis in sweep


def test_a_missing_sweep_file_lists_the_built_in_ones(capsys):
    builtin = ", ".join(sorted(p.stem for p in SWEEP_DIR.glob("*.toml")))
    assert main(["sweep", "--file", "nosuch"]) == 2
    assert _err_line(capsys) == (f"pipo-cosim: error: command line: --file nosuch: no such file, and no built-in sweep of "
                                 f"that name; built-in sweeps: {builtin}")


# ------------------------------------------------------------------ items 10, 13, 14, 15: a run

def test_run_echoes_the_overrides_it_applied(fmu_dir, tmp_path, capsys):
    doc = read_document("sdof-paper")[0]
    assert main(["run", "sdof-paper", "--set", "controller.g1=0.2", "--stop-time", "0.5",
                 "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert (f"overrides      --set controller.g1=0.2 (file: {doc['instances']['controller']['parameters']['g1']}), "
            f"--stop-time 0.5 (file: {doc['simulation']['stop_time']})") in out


def test_record_chooses_the_columns_of_results_csv(fmu_dir, tmp_path):
    inputs = {c.dst for c in load_scenario("sdof-paper").connections}
    header = {}
    for record in ("outputs", "inputs", "both"):
        assert main(["run", "sdof-paper", "--stop-time", "0.05", "--record", record, "--out", str(tmp_path / record)]) == 0
        header[record] = (tmp_path / record / "results.csv").read_text().splitlines()[0].split(",")[1:]
    signal = load_scenario("sdof-paper").analysis_signal       # the summary's numbers are read from it
    assert signal not in inputs and set(header["inputs"]) == inputs | {signal} and not inputs & set(header["outputs"])
    assert set(header["both"]) == set(header["inputs"]) | set(header["outputs"])


def test_modal_fit_starts_after_the_last_excitation_event(fmu_dir, tmp_path):
    text = open(load_scenario("sdof-paper").source).read().replace("parameters = { v1_start = 1.0 }", "")
    text = text.replace("[analysis]", '[[events]]\ntime = 0.5\nset = { "plant.d1" = 100.0 }\nduration = 0.01\n\n'
                                      "[analysis]")
    path = tmp_path / "pulse.toml"
    path.write_text(text)
    scn = load_scenario(str(path), stop_time="4")
    pulse = scn.events[-1]
    res = simulate(scn)
    fit = res.summary["modal_fit"]
    assert fit["start"] == float(pulse.time + pulse.duration)
    assert fit["method"].endswith(f"the fit starts at {fit['start']:g} s, after the last excitation event "
                                  f"(plant.d1 = 100.0 at 0.5 s for 0.01 s), not at analysis.start = 0 s")
    # the sampled-loop theory is exact for this loop (sampled.py); a fit across the pulse is not
    predicted = res.summary["theory"]["sampled"]["least_damping"]
    assert fit["dominant_damping"] == pytest.approx(predicted, rel=2e-3)
    x = res["plant.x1"]
    across = dominant_damping(modal_fit(res.time, x, 0.0, stop=fit_window_end(res.time, x, 0.0, 0.01)))
    assert across is None or abs(across - predicted) > 0.01


def test_an_interrupted_run_is_not_judged(fmu_dir, tmp_path):
    out = tmp_path / "o"
    code, stdout, err = interrupted_run(["sdof-paper", "--out", str(out)], signal.SIGINT)
    assert code == 130, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["stable"] is None
    cut = f"interrupted at {summary['simulated_until']:.3g} s of {STOP_S} s"
    lines = stdout.splitlines()
    assert any(ln.startswith(f"stable         not judged ({cut});") for ln in lines), stdout
    assert any(ln.endswith(f"max |error| vs reference not computed ({cut})") for ln in lines), stdout


def test_a_reader_that_leaves_ends_the_command_silently():
    """`pipo-cosim list | head -1`: the pipe closes before the listing is written; the
    command ends with the status of a tool ended by SIGPIPE (141) and says nothing."""
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "list"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141 and err == ""


def test_the_command_leaves_without_the_teardown_yet_loses_nothing(tmp_path):
    """The ``pipo-cosim`` entry point ends its process through ``os._exit`` once the command
    is done (``cli._leave``): the exit handlers ran, and what the command and a handler
    printed is all in a pipe (a buffered one: PYTHONUNBUFFERED is not set); the status is
    the command's. A program that calls ``main`` itself goes on after it."""
    script = ("import atexit, sys\n"
              "from orchestrator import cli\n"
              "atexit.register(lambda: print('the exit handler ran'))\n"
              "sys.argv = ['pipo-cosim', *sys.argv[1:]]\n"
              "if sys.argv[1] == 'main':\n"
              "    print('main returned', cli.main(['list']) == 0)\n"
              "else:\n"
              "    cli.entry()\n"
              "print('after the entry point')\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}

    def command(*args):
        return subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=120,
                              env=env)
    done = command("list")
    lines = done.stdout.splitlines()
    assert done.returncode == 0 and lines[-1] == "the exit handler ran", done.stdout + done.stderr
    assert any(line.startswith("sdof-switch-on ") for line in lines) and "after the entry point" not in done.stdout
    bad = command("run", "no-such-scenario")
    assert bad.returncode == 2 and "no built-in scenario 'no-such-scenario'" in bad.stderr
    assert bad.stdout.splitlines()[-1] == "the exit handler ran"
    own = command("main")
    assert own.returncode == 0 and own.stdout.splitlines()[-3:] == ["main returned True", "after the entry point",
                                                                    "the exit handler ran"]


def test_another_thread_gets_the_normal_exit(monkeypatch):
    """While a thread of the command still runs, ``_leave`` returns, so the interpreter's
    exit waits for it as usual; alone, it runs the exit handlers and ends the process."""
    import atexit
    import threading
    from orchestrator import cli
    left = []
    monkeypatch.setattr(cli.os, "_exit", left.append)
    monkeypatch.setattr(atexit, "_run_exitfuncs", lambda: left.append("handlers"))   # keep pytest's own
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)
    worker.start()
    try:
        cli._leave(0)
    finally:
        stop.set()
        worker.join()
    assert left == []
    monkeypatch.setattr(threading, "active_count", lambda: 1)       # pytest's own threads aside
    cli._leave(3)
    assert left == ["handlers", 3]


def test_run_loads_no_module_it_has_no_use_for(fmu_dir, tmp_path):
    """The command's own process, through a whole ``run``, never imports numpy.ma (numpy's
    ``unique`` and ``median`` would: 15-20 ms), numpy.random (10 ms) or threadpoolctl
    (BLAS is on one thread from the start), nor any drawing module (the helper draws), nor
    fmpy, attrs or lxml (the master reads model descriptions and calls FMUs itself: 0.06 s),
    nor hashlib's OpenSSL (the FMUs check their bundle with the interpreter's own SHA-256,
    and golden digests are made only for a golden expectation: 3-4 ms)."""
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one usable core: no helper process, the plot is drawn in the command's own")
    code = (
        "import atexit, sys\n"
        "def left():\n"
        "    names = ('numpy.ma', 'numpy.random', 'threadpoolctl', 'PIL', 'matplotlib', 'orchestrator.cosim.raster',\n"
        "             'fmpy', 'attrs', 'lxml', '_hashlib')\n"
        "    print(sorted(n for n in names if n in sys.modules))\n"
        "atexit.register(left)\n"
        "import orchestrator.cli as cli\n"
        f"sys.argv = ['pipo-cosim', 'run', 'sdof-paper', '--stop-time', '1', '--out', {str(tmp_path / 'o')!r}]\n"
        "cli.entry()\n")
    assert last_line(code) == "[]"
    assert (tmp_path / "o" / "plot.png").is_file()


def test_the_helpers_work_during_the_loop_loads_no_numpy_ma(fmu_dir):
    """What the helper works out while the loop steps (``pipo.ahead``: the theory and the
    references, controlled and not) imports no numpy.ma either: its 15 ms would be taken
    from the loop on the other core (``np.median``, ``np.union1d`` and a plain
    ``np.unique`` import it; ``np.unique(..., return_inverse=True)`` does not). A ground
    motion's reference is integrated by scipy, whose import brings numpy.ma with it: not
    these scenarios."""
    code = (
        "import sys\n"
        "from orchestrator.api import load_scenario, System\n"
        "from orchestrator.pipo.summary import reference_signals, theory_of\n"
        "for name in ('sdof-paper', 'mdof-paper', 'sdof-switch-on'):\n"
        "    with System(load_scenario(name), build=False) as s:\n"
        "        grid = s.tb.seconds_of(s.record_ticks)\n"
        "        assert reference_signals(s, grid, None, True) and reference_signals(s, grid, None, False)\n"
        "        assert theory_of(s)\n"
        "print(sorted(m for m in sys.modules if m == 'numpy.ma' or m.startswith('numpy.ma.')))\n")
    assert last_line(code) == "[]"


def _python_with_blas_threads(code: str, preset):
    """``code`` in a new interpreter whose environment sets no BLAS thread variable, or
    OPENBLAS_NUM_THREADS to ``preset``."""
    from orchestrator.cosim.blas import THREAD_VARS
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)


@pytest.mark.parametrize("preset, loaded, pinned", [(None, False, True), ("2", False, False), (None, True, False)])
def test_blas_is_known_to_be_on_one_thread_only_when_set_before_it_loads(preset, loaded, pinned):
    """``blas.one_thread_throughout``: the variables set to 1 before numpy loads make
    ``on_one_thread`` true, and ``summary.small_problems`` then does nothing (no
    threadpoolctl import); a value of 2 in the environment, or numpy already loaded, keep
    it false and threadpoolctl in charge of each block; a second call after numpy loads
    keeps what the first found."""
    code = (
        "import sys\n"
        + ("import numpy\n" if loaded else "")
        + "from orchestrator.cosim import blas\n"
        "first = blas.one_thread_throughout()\n"
        "import numpy\n"
        "from orchestrator.pipo import summary\n"
        "again = blas.one_thread_throughout()\n"
        "with summary.small_problems():\n"
        "    pass\n"
        "print(first, again, blas.on_one_thread(), 'threadpoolctl' in sys.modules)\n")
    proc = _python_with_blas_threads(code, preset)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(pinned)] * 3 + [str(not pinned)]


@pytest.mark.parametrize("preset, expected", [(None, 1), ("2", 2)])
def test_the_command_runs_blas_on_one_thread_unless_told_otherwise(preset, expected):
    """The command (``cli.entry``) sets the BLAS thread variables to 1 before numpy loads
    (OpenBLAS's spinning workers took the helper's core); a value in the environment wins.
    Seen through threadpoolctl inside the command's own process."""
    code = (
        "import sys\n"
        "import orchestrator.cli as cli\n"
        "def main():\n"
        "    import numpy\n"
        "    from threadpoolctl import threadpool_info\n"
        "    print(sorted({i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas'}))\n"
        "    return 0\n"
        "cli.main = main\n"
        "cli.entry()\n")
    if len(os.sched_getaffinity(0)) < 2 and expected == 2:
        pytest.skip("one core: OpenBLAS caps its threads at the cores")
    proc = _python_with_blas_threads(code, preset)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"[{expected}]"


def test_a_folder_named_as_a_built_in_scenario_does_not_hide_it(fmu_dir, tmp_path, monkeypatch, capsys):
    """A run's output folder named after its scenario (``--out sdof-paper``) in the working
    directory: ``list`` and ``run sdof-paper`` still find the built-in scenario; the folder
    given as a path is refused in one line that says it is a folder."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sdof-paper").mkdir()
    assert main(["list"]) == 0
    assert "sdof-paper" in capsys.readouterr().out
    assert main(["show", "sdof-paper"]) == 0
    capsys.readouterr()
    assert main(["show", "./sdof-paper"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'./sdof-paper' is a folder, not a scenario file" in err[0]


def test_an_unknown_option_gets_one_line_and_the_closest_option(capsys):
    """No abbreviations (``--stop`` is not ``--stop-time``); an unknown word, or a value its
    option refuses, is one line (argparse's own print its usage block first) naming the
    command and where its options are listed, exit 2, with the option meant when one is close."""
    with pytest.raises(SystemExit) as stop:
        main(["run", "sdof-paper", "--stop", "3"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "pipo-cosim run: error: unrecognized arguments: --stop 3 (--stop: did you mean --stop-time?) "
        "(`pipo-cosim run --help` lists the options)"]
    with pytest.raises(SystemExit):
        main(["sweep", "sdof-paper", "--worker", "2"])
    assert "(--worker: did you mean --workers?)" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(["test", "sdof-paper", "--workers", "0"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "pipo-cosim test: error: argument --workers: 0 worker processes: at least 1 (leave it out for one per core) "
        "(`pipo-cosim test --help` lists the options)"]


def test_two_signals_at_once_are_one_request(monkeypatch):
    """``interrupts``: a second signal within SAME_REQUEST_S of the first (``timeout -s INT``
    signals the command and its group: one stop, delivered twice) is the same request; a
    later one exits at once (status 130)."""
    from orchestrator.cosim import interrupts
    clock = [100.0]
    monkeypatch.setattr(interrupts.time, "monotonic", lambda: clock[0])
    exits = []
    monkeypatch.setattr(interrupts.os, "_exit", lambda code: exits.append(code))
    previous = interrupts.install()
    try:
        interrupts._handler(signal.SIGINT, None)
        clock[0] += 0.01
        interrupts._handler(signal.SIGINT, None)
        assert interrupts.requested and exits == []
        clock[0] += 1.0
        interrupts._handler(signal.SIGINT, None)
        assert exits == [130]
    finally:
        interrupts.restore(previous)


def test_the_wrong_kind_of_file_is_named(fmu_dir, tmp_path, capsys):
    """An FMU given where a scenario is expected, a scenario given to ``info``, and an
    export that leaves out [[expect]]: each said in one line that names the right command."""
    assert main(["show", str(fmu_dir / "Plant1DOF.fmu")]) == 2
    assert "an FMU, not a scenario: `pipo-cosim info` describes an FMU" in capsys.readouterr().err
    assert main(["info", "sdof-paper"]) == 2
    assert "'sdof-paper' is a scenario, not an FMU: `pipo-cosim show sdof-paper`" in capsys.readouterr().err
    assert main(["export-ssp", "sdof-paper", str(tmp_path / "s.ssp")]) == 0
    assert "[[expect]] entries have no SSP form and are not in the archive" in capsys.readouterr().err


def test_a_loop_delay_as_long_as_the_run_is_measured_whole_and_warned_of(fmu_dir, tmp_path, capsys):
    """1.9999 s of latency on x in a 2 s run: the loop delay is the schedule's own, 1.9999 s and
    the 0.45 ms of sampling and master, past the run's end (a probe cut at the stop time
    measured 7500 ms for 20 s in a 10 s run); a warning says no command reaches the plant, naming the
    override (a connection's delay of the run's length or more is refused); the
    gain outside eq. 9's range is named by its override too; the stable line says the
    window is too short for the delayed loop's slow mode."""
    from orchestrator.api import System
    from orchestrator.pipo.roles import loop_delay_of
    with System(load_scenario("sdof-paper")) as system:
        base = loop_delay_of(system)           # s: sampling and master alone, 0.45 ms
    with System(load_scenario("sdof-paper", delays={"controller.x": 1.9999}, stop_time="2")) as system:
        whole = loop_delay_of(system)
    assert whole == pytest.approx(1.9999 + base, abs=1e-12) and base == pytest.approx(0.45e-3)
    assert main(["show", "sdof-paper", "--delay", "controller.x=1.9999", "--stop-time", "2"]) == 0
    assert "loop delay: 2000 ms effective = configured latency 2000 ms + sampling and master 0.45 ms" \
        in capsys.readouterr().out
    assert main(["run", "sdof-paper", "--delay", "controller.x=1.9999", "--stop-time", "2", "--set", "controller.g1=1.2",
                 "--out", str(tmp_path / "o"), "--no-plot"]) == 0
    captured = capsys.readouterr()
    assert (f"warning: --stop-time 2: 2 s is not past the loop delay {whole:.6g} s: nothing fed back round the "
            "loop arrives before the run ends") in captured.err
    assert "warning: --set controller.g1=1.2: 1.2 is outside the PIPO stability range 0 < g < 1" in captured.err
    line = next(ln for ln in captured.out.splitlines() if ln.startswith("stable "))
    assert line.startswith("stable         not judged (the analysis window of 2 s is shorter than 2.5 periods of "
                           "the slowest mode")     # the delayed loop's 0.5 Hz mode


def test_events_are_named_by_their_table_and_an_output_interval_past_the_stop_is_refused(fmu_dir, tmp_path, capsys):
    """Two [[events]] tables, the second setting two variables: each problem names its own
    table (the first table's was called events[2] when events were counted per variable);
    an output interval longer than the run is refused with them."""
    text = open(load_scenario("sdof-paper").source).read().replace("output_interval = 1e-3", "output_interval = 20")
    text += ('\n[[events]]\ntime = 0.5\nset = { "controller.omega9" = 1.0 }\n\n[[events]]\ntime = 0.6\n'
             'set = { "plant.d1" = 1.0, "plant.d9" = 2.0 }\nduration = 0.01\n')
    path = tmp_path / "e.toml"
    path.write_text(text)
    assert main(["show", str(path)]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"pipo-cosim: error: {path}: 3 problems: ")
    for problem in ("simulation.output_interval: 20 s is longer than stop_time (10 s)",
                    "events[1].set.controller.omega9: 'controller' (PIPOController) has no variable 'omega9'",
                    "events[2].set.plant.d9: 'plant' (Plant1DOF) has no variable 'd9'"):
        assert problem in line


def _held(tmp_path) -> Path:
    """sdof-paper with an output interval its plant's step does not divide: a warning."""
    path = tmp_path / "held.toml"
    path.write_text(open(load_scenario("sdof-paper").source).read()
                    .replace("stop_time = 10.0", "stop_time = 0.05").replace("output_interval = 1e-3",
                                                                             "output_interval = 1.5e-4"))
    return path


@pytest.mark.parametrize("command", [["run", "--out", "o"], ["show"], ["export-ssp", "x.ssp"],
                                     ["crosscheck", "--master", "ecos"]])
def test_a_refusal_comes_without_the_warnings_of_the_file_it_does_not_run(fmu_dir, tmp_path, capsys, monkeypatch,
                                                                          command):
    """A scenario with a warning and a bad --set: the refusal alone, no warning printed
    before it; without the bad --set the warnings are said, once each."""
    from orchestrator.cli import main
    monkeypatch.chdir(tmp_path)
    path = _held(tmp_path)
    args = [command[0], str(path), *command[1:]]
    assert main(args + ["--set", "plant.nope=1"]) == 2
    err = capsys.readouterr().err
    assert "warning:" not in err and "has no parameter 'nope'" in err
    if command[0] in ("show", "export-ssp", "run"):
        assert main(args) == 0
        said = [ln for ln in capsys.readouterr().err.splitlines() if "does not divide output_interval" in ln]
        assert len(said) == 2 and len(set(said)) == 2          # the plant's and the actuator's, once each


def test_where_a_command_writes_is_checked_with_the_scenario(fmu_dir, tmp_path, capsys, monkeypatch):
    """An output that cannot be written is said with the scenario's other problems, named
    as typed (export-ssp's OUT.ssp is a positional argument); crosscheck's --out naming a
    file is one line, not a fault."""
    from orchestrator.cli import main
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("")
    assert main(["run", "sdof-paper", "--out", "a_file/o", "--set", "plant.nope=1"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: 2 problems: --out a_file/o: cannot write there "
                                 "(a_file is a file, not a folder); --set plant.nope=1: 'plant' (Plant1DOF) has no "
                                 "parameter 'nope'")
    assert main(["export-ssp", "sdof-paper", str(tmp_path)]) == 2
    assert _err_line(capsys) == (f"pipo-cosim: error: command line: OUT.ssp {tmp_path}: is a folder: give a file's "
                                 f"name ({tmp_path / 'NAME'})")
    assert main(["crosscheck", "sdof-paper", "--master", "ecos", "--out", "a_file"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --out a_file: cannot write there (a_file is a "
                                 "file, not a folder)")
    assert main(["run", "sdof-paper", "--save-golden", str(tmp_path), "--stop-time", "0.01"]) == 2
    assert "--save-golden" in _err_line(capsys)
    assert main(["frequency", "sdof-paper", "--out", "a_file", "--set", "controller.zz=1"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: 2 problems: --out a_file: cannot write there "
                                 "(a_file is a file, not a folder); --set controller.zz=1: 'controller' "
                                 "(PIPOController) has no parameter 'zz'")
    for command in (["tune", "sdof-paper", "--write", "new1/g.toml"], ["export-ssp", "sdof-paper", "new2/a.ssp"],
                    ["run", "sdof-paper", "--save-golden", "new3/g.csv", "--out", "new3/o"]):
        assert main(command + ["--set", "controller.zz=1"]) == 2          # refused: no folder left made
        assert "has no parameter 'zz'" in _err_line(capsys)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith("new")]


def test_a_jitter_item_is_named_whole_and_said_once(fmu_dir, capsys):
    """--jitter INSTANCE=SECONDS:SEED sets two keys: a problem of either names the item as
    given, an unknown instance is said once (by a sweep too), and the echo of a run names it
    once."""
    from orchestrator.cli import main
    assert main(["show", "sdof-paper", "--jitter", "plant=abc:5"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --jitter plant=abc:5: expected seconds: a number, "
                                 "'a/b', '10 ms' or '250 us', got 'abc'")
    assert main(["show", "sdof-paper", "--jitter", "plant=1e-5:x"]) == 2
    assert _err_line(capsys) == "pipo-cosim: error: command line: --jitter plant=1e-5:x: expected an integer, got 'x'"
    assert main(["show", "sdof-paper", "--jitter", "plnt=1e-5:3"]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --jitter plnt=1e-5:3: unknown instance 'plnt' "
                                 "(did you mean 'plant'?)")
    assert main(["sweep", "sdof-paper", "--grid", "controller.g1=0.1,0.2", "--stop-time", "0.05",
                 "--jitter", "plnt=1e-5:3"]) == 2                       # a sweep's fixed --jitter too
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --jitter plnt=1e-5:3: unknown instance 'plnt' "
                                 "(did you mean 'plant'?)")
    from orchestrator.cosim.overrides import Applied, echo
    assert echo([Applied("--jitter plant=1e-5:3", "a", None, 1e-5), Applied("--jitter plant=1e-5:3", "b", None, 3),
                 Applied("--stop-time 2", "c", 10.0, 2)]) == \
        "--jitter plant=1e-5:3 (not in the file), --stop-time 2 (file: 10.0)"


def test_a_tune_limit_as_a_bare_number_past_plausible_is_warned_of():
    """--min-delay-margin 20 is 20 s (a bare number is in seconds) and --max-stroke 5 is 5 m:
    each warned of with the unit likely meant; 0.02, '20 ms' and '5 mm' are not."""
    from types import SimpleNamespace
    from orchestrator.cli import _bare_limits
    assert _bare_limits(SimpleNamespace(min_delay_margin="20", max_stroke="5")) == [
        "--min-delay-margin 20: a bare number is in s, so this is 20 s; for ms give '20 ms'",
        "--max-stroke 5: a bare number is in m, so this is 5 m; for mm give '5 mm'"]
    assert _bare_limits(SimpleNamespace(min_delay_margin="0.02", max_stroke=None)) == []
    assert _bare_limits(SimpleNamespace(min_delay_margin="20 ms", max_stroke="5 mm")) == []


def test_a_misspelt_command_gets_the_closest(capsys):
    from orchestrator.cli import main
    with pytest.raises(SystemExit) as stop:
        main(["rn", "sdof-paper"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith(
        "pipo-cosim: error: 'rn' is not a command (did you mean 'run'?); the commands: build, list,")


def test_messages_say_values_as_typed_and_what_a_file_or_folder_is(fmu_dir, tmp_path, capsys, monkeypatch):
    """A dimensionless variable 'has no unit' (not 'the unit -'); a TOML true is said as true;
    a file that is not UTF-8 says so; a folder named like a scenario is told apart; tune's
    bounds take a percentage."""
    from orchestrator.cli import main
    from orchestrator.pipo.tune import parse_bounds
    monkeypatch.chdir(tmp_path)
    assert main(["show", "sdof-paper", "--set", "controller.zeta_f=3 mm"]) == 2
    assert _err_line(capsys).endswith("'3 mm' does not convert: controller.zeta_f has no unit (give a plain number, "
                                      "or a percentage)")
    assert main(["show", "sdof-paper", "--step", "controller=true"]) == 2
    assert _err_line(capsys).endswith("got true")
    (tmp_path / "latin.toml").write_bytes(b"description = \"caf\xe9\"\n")
    assert main(["show", "latin.toml"]) == 2
    assert _err_line(capsys).endswith("cannot read scenario: not UTF-8 text (byte 0xe9 at position 18); TOML files "
                                      "are UTF-8")
    (tmp_path / "freq").mkdir()
    assert main(["show", "freq"]) == 2
    assert "no built-in scenario 'freq' ('freq' here is a folder; a scenario is a .toml, .ssp or .ssd file)" \
        in _err_line(capsys)
    assert parse_bounds(["zeta_f=5 %:80 %", "g1=1 %:0.5"]) == {"zeta_f": (0.05, 0.8), "g1": (0.01, 0.5)}


def test_a_scenario_typed_without_its_command_is_told_so(capsys):
    from orchestrator.cli import main
    with pytest.raises(SystemExit):
        main(["sdof-paper"])
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith(
        "pipo-cosim: error: 'sdof-paper' is a scenario, not a command: name the command first, as in "
        "`pipo-cosim run sdof-paper`")


def test_options_that_contradict_each_other_or_are_no_address_are_refused_first(fmu_dir, tmp_path, capsys):
    """--plot beside --no-plot would draw nothing; --scheduler takes tcp://HOST:PORT (dask's
    own reading of 'foo' was an internal error after the sweep's set-up): each one line,
    exit 2, nothing written."""
    assert main(["run", "sdof-paper", "--no-plot", "--plot", "plant.x1", "--out", str(tmp_path / "r")]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: command line: --plot plant.x1: with --no-plot no plot is "
                                 "drawn: leave out one of the two")
    pytest.importorskip("distributed")
    assert main(["sweep", "sdof-paper", "--grid", "controller.g1=0.1", "--scheduler", "foo",
                 "--out", str(tmp_path / "s")]) == 2
    assert _err_line(capsys) == ("pipo-cosim: error: --scheduler foo: not a scheduler's address, tcp://HOST:PORT "
                                 "(missing port number in address 'foo')")
    assert not (tmp_path / "r").exists() and not (tmp_path / "s").exists()


def test_a_full_disk_is_one_line_naming_the_file_and_leaves_no_part(fmu_dir, tmp_path, capsys, monkeypatch):
    """No space left while a file is written: its part removed, the error names the file
    (the write itself does not), and the command says so in one line, exit 1 (an internal
    error before)."""
    import errno
    from orchestrator.cosim import results

    def full(fh):
        fh.write("t,x\n")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    target = tmp_path / "results.csv"
    with pytest.raises(OSError) as err:
        results.atomic_write(target, full)
    assert err.value.filename == str(target) and list(tmp_path.iterdir()) == []

    def no_space(path, write, binary=False):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    monkeypatch.setattr(results, "atomic_write", no_space)
    assert main(["run", "sdof-paper", "--stop-time", "0.01", "--no-plot", "--out", str(tmp_path / "r")]) == 1
    line = _err_line(capsys)
    assert line.startswith(f"pipo-cosim: error: cannot write {tmp_path / 'r'}") and "No space left on device" in line


def test_the_apis_interrupt_guard_replaces_only_pythons_own_handler():
    """simulate() from a script takes Ctrl-C as a request (interrupts.guarded) only where
    Python's own raising handler is in place: not in a pool's worker, which ignores Ctrl-C
    (its parent decides: a worker that raised mid-result hung the parent's pool at exit),
    nor under the command line's handler or a user's."""
    import signal
    from orchestrator.cosim import interrupts
    before = signal.getsignal(signal.SIGINT)
    try:
        for handler, installs in ((signal.default_int_handler, True), (signal.SIG_IGN, False),
                                  (lambda *a: None, False), (interrupts._handler, False)):
            signal.signal(signal.SIGINT, handler)
            with interrupts.guarded() as ours:
                assert ours is installs and (signal.getsignal(signal.SIGINT) is interrupts._handler) is (
                    installs or handler is interrupts._handler)
            assert signal.getsignal(signal.SIGINT) is handler
    finally:
        signal.signal(signal.SIGINT, before)


def test_a_run_into_a_folder_with_an_earlier_plot_leaves_no_plot_not_its_own(fmu_dir, tmp_path, capsys):
    """``--no-plot`` into the folder of an earlier run: that run's plot.png would be read as
    this one's (and "written" listed it); it is removed and the note says so."""
    out = tmp_path / "r"
    assert main(["run", "sdof-paper", "--stop-time", "1", "--out", str(out)]) == 0
    assert (out / "plot.png").is_file()
    capsys.readouterr()
    assert main(["run", "sdof-paper", "--stop-time", "1", "--no-plot", "--out", str(out)]) == 0
    written = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("written"))
    assert not (out / "plot.png").exists()
    assert written.endswith("results.csv, summary.json  (no plot: --no-plot; the folder's earlier plot.png removed)")


def test_summary_json_of_a_run_whose_reference_overflows_is_strict_json(fmu_dir, tmp_path, capsys):
    """g1 = 1.5, past eq. (9)'s bound, over 80 s: the linear reference grows past the floats
    (nan against the co-simulation, which the command limit holds). summary.json had NaN
    in it, which RFC 8259 does not allow (JavaScript and jq refuse it): now null, the
    expectation on it "not computable" (it read "nan m is above the maximum"), the line
    "not meaningful"."""
    out = tmp_path / "r"
    assert main(["run", "sdof-paper", "--set", "controller.g1=1.5", "--stop-time", "80", "--no-plot",
                 "--out", str(out)]) == 0
    said = capsys.readouterr().out

    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")
    s = json.loads((out / "summary.json").read_text(), parse_constant=refuse)
    assert s["reference"]["max_abs_error"] is None
    close = next(e for e in s["expectations"] if e["name"] == "close to the continuous reference")
    assert close["value"] is None and "not computable: not a number" in close["message"]
    assert "max |error| vs reference not meaningful (the reference grows past the largest float" in said


def test_sizes_that_would_take_hours_and_gigabytes_are_refused_at_once(fmu_dir, capsys):
    """A delay of 1e9 s on a 10 s run (its buffer and the loop-delay probe were sized by it:
    17.8 GB before it was stopped), a sweep of 1e9 points (each point made and checked
    first: 18.8 GB), 1e6 co-simulated frequencies: one line each, exit 2, before any work."""
    cases = [(["analyze", "sdof-paper", "--delay", "controller.x=1e9"],
              "--delay controller.x=1e9: 1000000000 s is not shorter than the run (stop_time 10 s)"),
             (["sweep", "sdof-paper", "--grid", "controller.g1=0.1:0.2:1000000000"],
              "--grid controller.g1: COUNT 1000000000 is more points than a sweep runs (at most 100000)"),
             (["sweep", "sdof-paper", "--grid", "controller.g1=0.1:0.2:1000", "--grid", "controller.zeta_f=0.1:0.9:1000"],
              "1000 (controller.g1) x 1000 (controller.zeta_f) = 1000000 points: more than a sweep runs"),
             (["frequency", "sdof-paper", "--cosim", "1000000"], "--cosim 1000000: at most 1000 points")]
    for argv, said in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert said in err and len(err.splitlines()) == 1, err


def test_a_value_no_fmu_takes_is_one_problem_not_two(fmu_dir, capsys):
    """nan, inf and a list as a parameter: the document's check says it; the FMU's own check
    (``must be finite``, ``expected a Real``) said it again."""
    for value, said in (("nan", "nan is not a finite number"), ("inf", "inf is not a finite number"),
                        ("[0.1]", "expected a number, boolean or string, got [0.1]")):
        assert main(["show", "sdof-paper", "--set", f"controller.g1={value}"]) == 2
        assert capsys.readouterr().err.strip() == f"pipo-cosim: error: command line: --set controller.g1={value}: {said}"


def test_a_byte_order_mark_is_read_past_and_text_not_utf8_is_said_so_everywhere(fmu_dir, tmp_path, capsys):
    """A scenario saved with a byte-order mark (Windows editors write one) was "not valid
    TOML: Invalid statement (at line 1, column 1)"; now read. A file not UTF-8 was the codec's
    own words under `test` and `sweep --file` (`show` said it well): now one line each."""
    from orchestrator.pipo.builtin import scenario_source
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + scenario_source("sdof-paper").read_bytes())
    assert main(["show", str(bom)]) == 0
    capsys.readouterr()
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff[[expect]]\n")
    sweep = tmp_path / "sweep.toml"
    sweep.write_bytes(b'scenario = "sdof-paper"\n\xff')
    for argv, said in ((["test", str(bad)], f"{bad}: cannot read scenario: not UTF-8 text (byte 0xff at position 0)"),
                       (["sweep", "--file", str(sweep)],
                        f"{sweep}: cannot read sweep file: not UTF-8 text (byte 0xff at position 24)")):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert said in err and len(err.splitlines()) == 1, err


def test_a_run_too_short_to_judge_does_not_call_its_reference_growing(fmu_dir, tmp_path, capsys):
    """10.5 ms of sdof-paper: the window is too short to judge (2.5 periods of 2.85 Hz need
    0.88 s), and the reference's first swing (rising from x1 = 0) read as growth: "grows
    (the continuous loop is unstable)" two lines above a stable theory. Not judged either."""
    assert main(["run", "sdof-paper", "--stop-time", "0.0105", "--no-plot", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "grows" not in out and "stable         not judged (the analysis window of 0.0105 s" in out
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["reference"]["grows"] is None and s["stable"] is None


def test_build_refuses_a_plant_size_it_has_no_model_for_as_bad_input(tmp_path, capsys):
    """--dofs 11 0: one line, exit 2, before anything is built (it was an "internal error",
    exit 1: the builder's own check)."""
    assert main(["build", "--out", str(tmp_path / "f"), "--dofs", "11", "0"]) == 2
    assert capsys.readouterr().err.strip() == ("pipo-cosim: error: --dofs 11 0: a plant has 1 to 10 degrees of "
                                               "freedom")
    assert not (tmp_path / "f").exists()


def test_a_loop_without_delay_has_a_loop_delay_of_0_not_a_rounding_residue(fmu_dir, capsys):
    """The controller stepping with the plant (1e-4 s) under Gauss-Seidel: the probe's mean
    age of x was -4.3e-20 s (float differences of tick times), printed as such."""
    from orchestrator.api import System
    from orchestrator.pipo.roles import loop_delay_of
    with System(load_scenario("sdof-paper", steps={"controller": 1e-4})) as system:
        assert loop_delay_of(system) == 0.0
    assert main(["show", "sdof-paper", "--step", "controller=1e-4"]) == 0
    assert "loop delay: 0 ms effective = configured latency 0 ms + sampling and master 0 ms" in capsys.readouterr().out


def test_show_says_a_delay_applied_on_the_steps_beside_the_one_typed(fmu_dir, capsys):
    """10.3 ms on controller.x with a plant at 0.5 ms steps applies as 10.5 ms (taken up at the
    receiver's next step): 'configured latency 10.5 ms' read as if 10.5 had been typed."""
    from orchestrator.cli import main
    assert main(["show", "sdof-paper", "--step", "plant=5e-4", "--step", "actuator=5e-4",
                 "--delay", "controller.x=0.0103"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("loop delay:"))
    assert "configured latency 10.5 ms" in line and "(as typed: 10.3 ms, applied at the receivers' steps)" in line
    assert main(["show", "sdof-paper", "--delay", "controller.x=0.0103"]) == 0
    assert "as typed" not in capsys.readouterr().out


def test_a_refused_plant_value_does_not_make_a_mode_target_a_second_problem(fmu_dir, capsys):
    """mdof-paper's omega_i are 'mode:N' of its plant: k2 = -5 N/m (refused by the plant's
    model) gave mode 1 at 0 rad/s, and 'omega1 = 0.0 rad/s must be > 0', blamed on the file,
    came with it. The plant's own problem alone is said."""
    from orchestrator.cli import main
    assert main(["show", "mdof-paper", "--set", "plant.k2=-5"]) == 2
    err = capsys.readouterr().err
    assert err.strip().endswith("--set plant.k2=-5: k2 = -5.0 N/m must be >= 0") and "omega1" not in err

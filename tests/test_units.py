"""Quantities typed by hand (``cosim.units``): an SI prefix on the unit converts, nothing else."""
from __future__ import annotations

import pytest

from fractions import Fraction

from orchestrator.cosim.units import factor, in_unit, prefix_hint, prefixed, quantity


@pytest.mark.parametrize("text, expected", [
    ("5 mm", (5.0, "mm")), ("5mm", (5.0, "mm")), (" 0.005 ", (0.005, "")), ("-2.5e-3 m/s", (-2.5e-3, "m/s")),
    (".5 µm", (0.5, "µm")), ("10 %", (10.0, "%")), ("1e3 Hz", (1000.0, "Hz"))])
def test_a_number_and_its_unit_are_read(text, expected):
    number, unit = quantity(text)
    assert (float(number), unit) == expected and isinstance(number, Fraction)


@pytest.mark.parametrize("text", ["", "mm", "inf m", "nan", "1.2.3 m", "5 - m", "0.1 0.2", "5 m  m"])
def test_what_is_no_quantity_is_none(text):
    assert quantity(text) is None


def test_a_number_beyond_a_float_is_said_so():
    with pytest.raises(ValueError, match="beyond the range of a float"):
        quantity("1e400 mm")
    assert in_unit("1e400 mm", "m") is None


def test_a_prefix_scales_by_its_power_of_ten_and_other_units_do_not_convert():
    milli, micro = Fraction(1, 1000), Fraction(1, 10 ** 6)
    assert [factor(u, "m") for u in ("m", "mm", "um", "µm", "μm", "nm", "cm", "km")] == \
        [1, milli, micro, micro, micro, Fraction(1, 10 ** 9), Fraction(1, 100), 1000]      # µ: micro sign; μ: Greek mu
    assert factor("mm/s", "m/s") == milli and factor("mm/s^2", "m/s^2") == milli and factor("ms", "s") == milli
    assert factor("%", "-") == Fraction(1, 100) and factor("%", "") == Fraction(1, 100)
    for given, unit in (("s", "m"), ("mm", "m/s"), ("m/s", "m"), ("xm", "m"), ("%", "m"), ("mm", "-"), ("Mm", "m")):
        assert factor(given, unit) is None, (given, unit)


def test_a_unit_with_a_prefix_converts_through_its_base_and_prefixes_never_stack():
    """'kg' is a prefixed 'g' (SI): 'g' and 'mg' convert to it, 'mkg' does not; a unit an FMU
    declares with a prefix ('mm') takes 'm' and 'um', not 'mmm'; 'm/s' is no prefixed '/s'."""
    milli = Fraction(1, 1000)
    assert factor("g", "kg") == milli and factor("mg", "kg") == milli * milli and factor("kg", "kg") == 1
    assert factor("m", "mm") == 1000 and factor("um", "mm") == milli and factor("km", "mm") == 10 ** 6
    for given, unit in (("mkg", "kg"), ("kkg", "kg"), ("mmm", "mm"), ("mmm", "m"), ("mms", "ms"), ("g", "m")):
        assert factor(given, unit) is None, (given, unit)
    assert factor("mm/s", "m/s") == milli and factor("m/s", "mm/s") == 1000
    assert in_unit("250 g", "kg") == 0.25 and in_unit("5 mkg", "kg") is None
    assert prefix_hint("kg") == "give kg, or g with an SI prefix such as mg or ug"
    assert prefix_hint("m/s") == "give m/s, or m/s with an SI prefix such as mm/s or um/s"
    assert prefixed("kg")[:3] == ["kg", "g", "ng"] and "mkg" not in prefixed("kg")


def test_a_unit_of_words_is_typed_with_its_spaces_and_a_prefix_goes_before_si_symbols_only():
    """'400 mN s/m' is 0.4 N s/m (the words of a unit joined by one space); the volt and the
    ampere take prefixes as the metre does, never two ('kmV'); a unit that is no SI symbol
    ('1/s', 'degC', 'samples') takes none, and its hint offers none."""
    assert quantity("400 mN s/m") == (Fraction(400), "mN s/m") and in_unit("400 mN s/m", "N s/m") == 0.4
    assert quantity("5 m m") == (Fraction(5), "m m") and in_unit("5 m m", "m") is None
    assert factor("V", "mV") == 1000 and factor("uV", "mV") == Fraction(1, 1000) and factor("kmV", "mV") is None
    assert factor("mA", "A") == Fraction(1, 1000) and factor("mmA", "mA") is None and factor("kHz", "Hz") == 1000
    for given, unit in (("mdegC", "degC"), ("m1/s", "1/s"), ("ksamples", "samples"), ("min", "m"), ("cd", "d")):
        assert factor(given, unit) is None, (given, unit)
    assert prefix_hint("1/s") == "give 1/s" and prefix_hint("samples") == "give samples"
    assert quantity("150 1/s") == (Fraction(150), "1/s") and in_unit("5 1/s^2", "1/s^2") == 5.0   # a rate's unit
    assert quantity("150 1/2") is None and quantity("1/2 1/s") == (Fraction(1, 2), "1/s")
    assert prefix_hint("mm") == "give mm, or m with an SI prefix such as um or km"
    assert prefix_hint("N s/m") == "give N s/m, or N s/m with an SI prefix such as mN s/m or uN s/m"


def test_a_bare_number_is_in_the_unit_asked_for():
    assert in_unit("0.005", "m") == 0.005 and in_unit("5 ms", "m") is None and in_unit("five", "m") is None


def test_a_prefixed_value_is_the_float_nearest_its_decimal():
    """Converted exactly (the typed digits times the prefix), then rounded once: every
    'N.N mm' from 0.1 to 999.9 is float('0.000N...') in m; a float product is not always."""
    for tenths in range(1, 10000):
        text = f"{tenths // 10}.{tenths % 10}"
        assert in_unit(f"{text} mm", "m") == float(Fraction(text) / 1000), text
    assert 1.55 * 0.001 != 0.00155 and in_unit("1.55 ms", "s") == 0.00155


def test_a_ratio_is_a_number_and_an_exponent_past_a_float_is_not_built():
    """'1/2' and '1/2 m/s' are ratios ('/' in the unit stays the unit's); '1/0' is refused;
    an exponent of 10**8 is refused at once rather than built (it took minutes)."""
    assert quantity("1/2") == (Fraction(1, 2), "") and quantity("3/4 m/s") == (Fraction(3, 4), "m/s")
    assert quantity("5 m/s") == (Fraction(5), "m/s")
    with pytest.raises(ValueError, match="divides by zero"):
        quantity("1/0")
    for text in ("1e100000000 mm", "1e-100000000"):
        with pytest.raises(ValueError, match="beyond the range of a float"):
            quantity(text)


def test_a_golden_comparisons_rtol_may_be_a_percentage(tmp_path):
    from orchestrator.cosim.scenario import scenario_from_dict
    doc = {"simulation": {"stop_time": 1.0}, "instances": {"a": {"fmu": "a.fmu", "step_size": 0.01}},
           "expect": [{"what": "golden", "file": "g.csv", "rtol": "1 %"}]}
    assert scenario_from_dict(doc, "g", tmp_path / "g.toml").expectations[0].rtol == 0.01


# ------------------------------------------------------------------ values typed with their unit

def test_parameters_and_events_typed_with_a_unit_are_in_the_fmus_units(fmu_dir, tmp_path):
    """'5 mm' of x1_start (m, as Plant1DOF states it) is 0.005 m, the float nearest to the
    digits typed; '404.01 N/m' of k1 as typed; '1/2' a ratio; '20 %' of g1 (unit "-") 0.2, in an
    event. The run starts from the converted value (results.csv's first row)."""
    from orchestrator import load_scenario, simulate
    from orchestrator.api import System
    from orchestrator.pipo.builtin import SCENARIO_DIR
    path = tmp_path / "typed.toml"
    path.write_text((SCENARIO_DIR / "sdof-paper.toml").read_text().replace(
        "parameters = { v1_start = 1.0 }", 'parameters = { v1_start = 0.0, x1_start = "5 mm", k1 = "404.01 N/m" }')
        .replace("[analysis]", '[[events]]\ntime = 0.1\nset = { "controller.g1" = "20 %" }\n\n[analysis]', 1))
    scn = load_scenario(str(path), stop_time="0.2", set={"controller.zeta_f": "1/2"})
    with System(scn) as system:
        plant, controller = system.scn.instances["plant"].parameters, system.scn.instances["controller"].parameters
        assert plant["x1_start"] == 0.005 and plant["k1"] == 404.01 and controller["zeta_f"] == 0.5
        assert system.scn.events[0].value == 0.2
        result = simulate(system.scn, system=system)
    assert result["plant.x1"][0] == 0.005


def test_a_typed_value_that_does_not_convert_is_said_once_with_what_its_variable_takes(fmu_dir, capsys):
    """The Excitation's amplitude states no unit (it is y's, whatever that is): a unit typed
    for it, a percentage too, is refused; the gains state "-", so '10 %' is 0.1."""
    from orchestrator.cli import main
    assert main(["show", "sdof-ground-sine", "--set", "plant.x1_start=5 kg", "--set", "controller.omega1=3 Hz",
                 "--set", "floor.amplitude=5 %", "--set", "plant.k1=4 kN/m", "--set", "controller.g1=10 %"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line == (
        "pipo-cosim: error: command line: 3 problems: --set plant.x1_start=5 kg: '5 kg' does not convert to m, the "
        "unit of plant.x1_start (give m, or m with an SI prefix such as mm or um); --set controller.omega1=3 Hz: '3 Hz' "
        "does not convert to rad/s, the unit of controller.omega1 (a frequency in Hz is not one in rad/s: omega = "
        "2 pi f); --set floor.amplitude=5 %: '5 %' has a unit, but its FMU states none for floor.amplitude: "
        "give a plain number")


def test_a_unit_typed_for_an_integer_is_refused_with_what_it_takes(fmu_dir, capsys):
    """The controller's ma_window is an Integer (a count of samples, as ``show`` prints it):
    '2 samples' says to give 2 alone; a value without a unit keeps the plain type message."""
    from orchestrator.cli import main
    assert main(["show", "sdof-paper", "--set", "controller.ma_window=2 samples"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "pipo-cosim: error: command line: --set controller.ma_window=2 samples: expected an Integer, got "
        "'2 samples' (give 2 alone: an Integer takes its number without the unit)")
    assert main(["show", "sdof-paper", "--set", "controller.ma_window=abc"]) == 2
    assert capsys.readouterr().err.strip().endswith("expected an Integer, got 'abc'")

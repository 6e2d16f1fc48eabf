"""Quantities typed by hand (``cosim.units``): an SI prefix on the unit converts, nothing else."""
from __future__ import annotations

import pytest

from orchestrator.cosim.units import factor, in_unit, quantity


@pytest.mark.parametrize("text, expected", [
    ("5 mm", (5.0, "mm")), ("5mm", (5.0, "mm")), (" 0.005 ", (0.005, "")), ("-2.5e-3 m/s", (-2.5e-3, "m/s")),
    (".5 µm", (0.5, "µm")), ("10 %", (10.0, "%")), ("1e3 Hz", (1000.0, "Hz"))])
def test_a_number_and_its_unit_are_read(text, expected):
    assert quantity(text) == expected


@pytest.mark.parametrize("text", ["", "mm", "5 m m", "inf m", "nan", "1.2.3 m", "5 - m"])
def test_what_is_no_quantity_is_none(text):
    assert quantity(text) is None


def test_a_prefix_scales_by_its_power_of_ten_and_other_units_do_not_convert():
    assert [factor(u, "m") for u in ("m", "mm", "um", "µm", "nm", "cm", "km")] == [1, 1e-3, 1e-6, 1e-6, 1e-9, 1e-2, 1e3]
    assert factor("mm/s", "m/s") == 1e-3 and factor("mm/s^2", "m/s^2") == 1e-3 and factor("ms", "s") == 1e-3
    assert factor("%", "-") == 0.01 and factor("%", "") == 0.01
    for given, unit in (("s", "m"), ("mm", "m/s"), ("m/s", "m"), ("xm", "m"), ("%", "m"), ("mm", "-"), ("Mm", "m")):
        assert factor(given, unit) is None, (given, unit)


def test_a_bare_number_is_in_the_unit_asked_for():
    assert in_unit("0.005", "m") == 0.005 and in_unit("5 mm", "m") == pytest.approx(0.005)
    assert in_unit("5 ms", "m") is None and in_unit("five", "m") is None

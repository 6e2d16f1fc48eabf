"""Quantities as a user types them ("5 mm", "40 ms", "10 %") and their value in a given unit.

A unit here is a variable's or a measure's unit as the FMU or the registry writes it ("m",
"m/s", "m/s^2", "s", "-" for none). A quantity typed in that unit, or in the unit with one
SI prefix before it ("mm" for "m", "mm/s" for "m/s", "ms" for "s"), converts by the
prefix; "%" converts to a dimensionless unit ("-" or none) as 0.01. Nothing else converts:
this is no unit algebra, only what a bound or a limit typed by hand needs.
"""
from __future__ import annotations

import math
import re

PREFIXES = {"n": 1e-9, "u": 1e-6, "µ": 1e-6, "m": 1e-3, "c": 1e-2, "k": 1e3}
DIMENSIONLESS = ("-", "")
_QUANTITY = re.compile(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([^\s\d.+\-][^\s]*)?\s*")


def quantity(text: str) -> tuple | None:
    """(number, unit or "") of text such as '5 mm', '5mm', '0.005', '10 %'; None if the
    text is not a number with an optional unit, or the number is not finite."""
    m = _QUANTITY.fullmatch(str(text))
    if not m:
        return None
    value = float(m.group(1))
    return (value, m.group(2) or "") if math.isfinite(value) else None


def factor(given: str, unit: str) -> float | None:
    """How much of ``unit`` one ``given`` is ('mm' in 'm': 1e-3; '%' in '-': 0.01), None
    where the two do not convert (other dimensions, a unit not known)."""
    if given == unit:
        return 1.0
    if unit in DIMENSIONLESS:
        return 0.01 if given == "%" else None
    if len(given) > len(unit) and given.endswith(unit):
        return PREFIXES.get(given[:-len(unit)])
    return None


def in_unit(text: str, unit: str) -> float | None:
    """The value in ``unit`` of a quantity typed as ``text`` (a bare number is in ``unit``
    already); None if it is no quantity or its unit does not convert."""
    q = quantity(text)
    if q is None:
        return None
    f = factor(q[1] or unit, unit)
    return None if f is None else q[0] * f

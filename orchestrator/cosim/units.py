"""Quantities as a user types them ("5 mm", "40 ms", "10 %") and their value in a given unit.

A unit here is a variable's or a measure's unit as the FMU or the registry writes it ("m",
"m/s", "m/s^2", "s", "-" for none). A quantity typed in that unit, or in the unit with one
SI prefix before it ("mm" for "m", "mm/s" for "m/s", "ms" for "s"), converts by the
prefix; "%" converts to a dimensionless unit ("-" or none) as 0.01. A unit that has a prefix
already ("kg", or "mm" as an FMU may declare it) converts through its base ("g", "m"), so
that prefixes never stack ("mkg", "mmm" do not convert). Nothing else converts:
this is no unit algebra, only what a bound or a limit typed by hand needs. The number is
kept as typed (a ``Fraction``) and converted exactly, so that "1.55 ms" is the float
nearest to 0.00155 s, as "0.00155" is.
"""
from __future__ import annotations

import math
import re
from fractions import Fraction

PREFIXES = {"n": Fraction(1, 10 ** 9), "u": Fraction(1, 10 ** 6), "µ": Fraction(1, 10 ** 6),
            "μ": Fraction(1, 10 ** 6), "m": Fraction(1, 1000), "c": Fraction(1, 100), "k": Fraction(1000)}
PERCENT = Fraction(1, 100)
DIMENSIONLESS = ("-", "")
_DECIMAL = r"(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_SYMBOL = r"[^\s\d.+\-/][^\s]*"          # a unit's word: "m/s", "N", "s/m"; words joined by one space ("N s/m")
_QUANTITY = re.compile(rf"\s*([-+]?{_DECIMAL}(?:\s*/\s*{_DECIMAL})?)\s*((?:1/)?{_SYMBOL}(?: {_SYMBOL})*)?\s*")
# a unit may start with "1/" ("150 1/s", as an FMU declares a rate)
MAX_EXPONENT = 400          # past a float's range either way; 10 ** (10 ** 8) would take minutes to build
KNOWN = ("m", "s", "m/s", "m/s^2", "N", "N/m", "N s/m", "kg", "rad", "rad/s", "Hz", "%")   # for suggestions only
# SI symbols an SI prefix goes before (the units of KNOWN among them, "g" for "kg")
SYMBOLS = ("m", "s", "g", "N", "rad", "Hz", "V", "A", "W", "J", "Pa", "K", "C", "F", "H", "T", "Wb", "Ohm", "S",
           "mol", "cd", "lm", "lx")
BASES = tuple(u for u in KNOWN if u not in ("kg", "%")) + SYMBOLS


def quantity(text: str) -> tuple | None:
    """(number as typed, a Fraction; unit or "") of text such as '5 mm', '5mm', '0.005',
    '1/2', '10 %'; None if the text is not a number with an optional unit. Raises
    ValueError for a number no float holds ('1e400 mm') or a division by zero."""
    m = _QUANTITY.fullmatch(str(text))
    if not m:
        return None
    top, _, bottom = m.group(1).partition("/")
    number = exact(top.strip())
    if bottom:
        below = exact(bottom.strip())
        if not below:
            raise ValueError(f"{m.group(1)} divides by zero")
        number /= below
    if not math.isfinite(_float(number)):
        raise ValueError(f"{m.group(1)} is beyond the range of a float")
    return number, m.group(2) or ""


def exact(text: str) -> Fraction:
    """A decimal number as typed, exactly; ValueError for one whose exponent is past a
    float's range either way (not built: see ``MAX_EXPONENT``)."""
    e = re.search(r"[eE]([-+]?\d+)$", text)
    if e and abs(int(e.group(1))) > MAX_EXPONENT:
        raise ValueError(f"{text} is beyond the range of a float")
    return Fraction(text)


def is_known(unit: str) -> bool:
    """Whether ``unit`` is one of the usual units or an SI symbol (``KNOWN``, ``SYMBOLS``, with
    or without an SI prefix): one that is not is likely misspelt (suggestions are made)."""
    return any(factor(unit, base) is not None for base in KNOWN + SYMBOLS)


def _float(number: Fraction) -> float:
    try:
        return float(number)
    except OverflowError:
        return math.inf


def base(unit: str) -> tuple:
    """(the unit without its SI prefix, how much of that one ``unit`` is): ('m', 1/1000) for
    'mm', ('g', 1000) for 'kg', ('V', 1/1000) for 'mV'; (``unit``, 1) for a unit with no
    prefix."""
    if len(unit) > 1 and unit[0] in PREFIXES and (unit[1:] in BASES or _first_symbol(unit[1:]) in SYMBOLS):
        return unit[1:], PREFIXES[unit[0]]
    return unit, Fraction(1)


def _first_symbol(unit: str) -> str:
    """The symbol a prefix applies to: "m" of "m/s^2", "N" of "N s/m"."""
    return re.split(r"[ */^]", unit, maxsplit=1)[0]


def takes_prefix(stem: str) -> bool:
    """Whether an SI prefix may go before ``stem`` (a unit without one): its first symbol is
    an SI one ("m/s", "N s/m", "V"), not "1/s", "degC" or "samples"."""
    return _first_symbol(stem) in SYMBOLS


def factor(given: str, unit: str) -> Fraction | None:
    """How much of ``unit`` one ``given`` is ('mm' in 'm': 1/1000; 'g' in 'kg': 1/1000; '%'
    in '-': 1/100), None where the two do not convert (other dimensions, a unit not known,
    two prefixes)."""
    if given == unit:
        return Fraction(1)
    if unit in DIMENSIONLESS:
        return PERCENT if given == "%" else None
    stem, scale = base(unit)
    if given == stem:
        return 1 / scale
    if len(given) > len(stem) and given.endswith(stem) and takes_prefix(stem):
        prefix = PREFIXES.get(given[:-len(stem)])
        return None if prefix is None else prefix / scale
    return None


def prefixed(unit: str) -> list:
    """``unit`` and the others it converts from by an SI prefix: what a quantity may be
    typed in (for suggestions)."""
    stem, _ = base(unit)
    return list(dict.fromkeys([unit, stem] + [p + stem for p in PREFIXES]))


def prefix_hint(unit: str) -> str:
    """What a quantity in ``unit`` may be typed in, said once for every check: "give m, or
    m with an SI prefix such as mm or um"; "give kg, or g with an SI prefix such as mg or
    ug"; "give 1/s" for a unit no prefix goes before."""
    stem, _ = base(unit)
    if not takes_prefix(stem):
        return f"give {unit}"
    examples = [p + stem for p in ("m", "u", "k") if p + stem != unit][:2]
    return f"give {unit}, or {stem} with an SI prefix such as {examples[0]} or {examples[1]}"


def converted(number: Fraction, given: str, unit: str) -> float | None:
    """``number`` ``given`` in ``unit``, the float nearest to the exact value (a bare number,
    ``given`` "", is in ``unit`` already); None where the units do not convert or the value
    is beyond a float."""
    f = factor(given or unit, unit)
    if f is None:
        return None
    value = _float(number * f)
    return value if math.isfinite(value) else None


def in_unit(text: str, unit: str) -> float | None:
    """The value in ``unit`` of a quantity typed as ``text``; None if it is no quantity, its
    unit does not convert or it is beyond a float."""
    try:
        q = quantity(text)
    except ValueError:
        return None
    return None if q is None else converted(q[0], q[1], unit)

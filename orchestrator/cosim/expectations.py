"""Expectations of a scenario file: ``[[expect]]`` entries, checked after the run.

An entry names what is measured and the bound it must meet::

    [[expect]]
    what = "damping_ratio"          # a measure by name (``measures`` and a study's registry)
    approx = 0.107                  # passes iff |value - approx| <= atol + rtol |approx|
    atol = 0.005

    [[expect]]
    what = "peak(actuator.u)"       # a measure with arguments: signals, numbers
    max = 0.008                     # min and/or max, inclusive

    [[expect]]
    what = "stable"
    equals = true                   # equals: a literal (boolean, number, text)

    [[expect]]
    what = "golden"                 # every recorded signal against a stored result
    file = "golden/sdof-paper.csv"  # relative to the scenario file
    atol = 1e-9                     # |run - golden| <= atol + rtol |golden|, per signal;
    tolerances = { "controller.*" = { rtol = 1e-6 } }   # first matching glob wins

A ``min``, ``max`` or ``approx`` given as text is a quantity with its unit (``max = "5 mm"``,
``min = "10 %"``: ``Quantity``, converted to the measure's unit when the run is assessed,
``cosim.units``) or else itself a measure (``min = "loop_delay_s"``), evaluated on the same
run. ``name`` labels the entry in reports (default: ``what``);
``tags`` are extra labels (pytest markers). This module checks the entries' form; the names
of measures and signals are checked against the system before the run (``assess``).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from enum import Enum

from .names import closest
from .units import in_unit, quantity

ENTRY_KEYS = {"what", "min", "max", "equals", "approx", "rtol", "atol", "file", "tolerances", "name", "tags"}
GOLDEN = "golden"
_CALL = re.compile(r"\s*([A-Za-z_]\w*)\s*(?:\((.*)\))?\s*")
_TAG = re.compile(r"[A-Za-z_]\w*")


class Bound(str, Enum):
    RANGE = "range"       # min and/or max
    EQUALS = "equals"
    APPROX = "approx"
    GOLDEN = "golden"


@dataclass(frozen=True)
class Call:
    """A measure as written: ``name`` and its arguments (numbers as floats, names as text)."""

    name: str
    args: tuple = ()
    text: str = ""

    def __str__(self) -> str:
        return self.text or self.name


@dataclass(frozen=True)
class Quantity:
    """A bound typed with its unit: ``value`` (exact, as typed) in ``unit``, as ``text``."""

    value: object                    # Fraction
    unit: str
    text: str

    def __str__(self) -> str:
        return self.text


@dataclass
class Expectation:
    index: int                       # 1-based position among the file's [[expect]]
    what: Call
    bound: Bound
    minimum: object = None           # float, Quantity or Call (RANGE)
    maximum: object = None
    equals: object = None            # a literal (EQUALS)
    approx: object = None            # float, Quantity or Call (APPROX)
    rtol: float = 0.0
    atol: object = 0.0               # float, or a Quantity (APPROX)
    file: str | None = None          # GOLDEN: path relative to the scenario
    tolerances: tuple = ()           # GOLDEN: ((glob, rtol, atol), ...)
    name: str = ""
    tags: tuple = field(default_factory=tuple)

    @property
    def where(self) -> str:
        return f"expect[{self.index}]"

    def calls(self) -> list:
        """(key, Call) of every measure the entry evaluates: ``what`` and measured bounds."""
        out = [("what", self.what)] if self.bound is not Bound.GOLDEN else []
        return out + [(key, value) for key, value in self.bounds() if isinstance(value, Call)]

    def bounds(self) -> list:
        """(key, bound) of the numeric bounds given: min, max, approx (float, Quantity or
        Call), and approx's atol where it carries a unit."""
        return [(key, value) for key, value in (("min", self.minimum), ("max", self.maximum), ("approx", self.approx),
                                                ("atol", self.atol if isinstance(self.atol, Quantity) else None))
                if value is not None]


def parse_call(text, where: str, problems: list) -> Call | None:
    """``name`` or ``name(arg, ...)``; numbers become floats. None after a problem."""
    if not isinstance(text, str) or not text.strip():
        problems.append(f"{where}: expected a measure such as 'damping_ratio' or 'peak(plant.x1)', got {text!r}")
        return None
    m = _CALL.fullmatch(text)
    if not m:
        problems.append(f"{where}: {text!r} is not a measure: write NAME or NAME(ARG, ...)")
        return None
    args = []
    if m.group(2) is not None and m.group(2).strip():
        for raw in m.group(2).split(","):
            arg = raw.strip()
            if not arg:
                problems.append(f"{where}: {text!r} has an empty argument")
                return None
            try:
                args.append(float(arg))
            except ValueError:
                args.append(arg)
    return Call(m.group(1), tuple(args), " ".join(text.split()))


def _number(value, where: str, problems: list, measures: bool):
    if isinstance(value, str) and measures:
        try:
            q = quantity(value)
        except ValueError as exc:
            problems.append(f"{where}: {value!r}: {exc}")
            return None
        if q is not None:
            return Quantity(q[0], q[1], " ".join(value.split())) if q[1] else float(q[0])
        return parse_call(value, where, problems)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        kind = "a finite number, a quantity such as '5 mm' or a measure" if measures else "a finite number"
        problems.append(f"{where}: expected {kind}, got {value!r}")
        return None
    return float(value)


def _tolerance(value, where: str, problems: list, unit: str = "") -> float:
    """A tolerance >= 0: a number, or (``unit``: "%" allowed, as rtol takes it) a percentage."""
    if isinstance(value, str) and unit:
        v = in_unit(value, "-")
        if v is not None and v >= 0:
            return v
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0 or not math.isfinite(value):
        kind = "a number >= 0 or a percentage ('1 %')" if unit else "a number >= 0"
        problems.append(f"{where}: expected {kind}, got {value!r}")
        return 0.0
    return float(value)


def _absolute(value, where: str, problems: list):
    """An approx's atol: a number >= 0 in the measure's unit, or a Quantity >= 0 with its own."""
    if isinstance(value, str):
        try:
            q = quantity(value)
        except ValueError as exc:
            problems.append(f"{where}: {value!r}: {exc}")
            return 0.0
        if q is not None and q[0] >= 0:
            return Quantity(q[0], q[1], " ".join(value.split())) if q[1] else float(q[0])
        problems.append(f"{where}: expected a number >= 0, with its unit or without ('0.5 mm'), got {value!r}")
        return 0.0
    return _tolerance(value, where, problems)


def _tolerance_table(raw, where: str, problems: list) -> tuple:
    if not isinstance(raw, dict):
        problems.append(f"{where}: expected a table of SIGNAL_GLOB = {{ rtol = ..., atol = ... }}, got {raw!r}")
        return ()
    out = []
    for glob, tol in raw.items():
        w = f"{where}.{glob}"
        if isinstance(tol, dict) and tol and set(tol) - {"rtol", "atol"}:
            problems += [f"{w}: unknown key '{k}'{closest(k, ['rtol', 'atol'])}: expected {{ rtol = ..., atol = ... }}"
                         for k in tol if k not in ("rtol", "atol")]
            continue
        if not isinstance(tol, dict) or not tol:
            problems.append(f"{w}: expected {{ rtol = ..., atol = ... }}, got {tol!r}")
            continue
        out.append((glob, _tolerance(tol.get("rtol", 0.0), f"{w}.rtol", problems),
                    _tolerance(tol.get("atol", 0.0), f"{w}.atol", problems)))
    return tuple(out)


def _tags(raw, where: str, problems: list) -> tuple:
    if not isinstance(raw, list) or not all(isinstance(t, str) and _TAG.fullmatch(t) for t in raw):
        problems.append(f"{where}: expected a list of identifiers such as ['slow', 'servo'], got {raw!r}")
        return ()
    return tuple(raw)


def parse_entry(index: int, raw: dict, problems: list, meant=frozenset()) -> Expectation | None:
    """One ``[[expect]]`` table (its keys already checked against ENTRY_KEYS); None after
    a problem, which is appended to ``problems``. ``meant``: (where, key) of the keys a
    misspelt key was taken to mean, said already (a missing 'what' among them is not said
    again)."""
    where = f"expect[{index}]"
    before = len(problems)
    if "what" not in raw:
        if (where, "what") not in meant:
            problems.append(f"{where}: missing required key 'what'")
        return None
    name = raw.get("name", raw["what"] if isinstance(raw["what"], str) else "")
    if not isinstance(name, str) or not name.strip():
        problems.append(f"{where}.name: expected a non-empty string, got {name!r}")
    tags = _tags(raw["tags"], f"{where}.tags", problems) if "tags" in raw else ()
    given = [k for k in ("min", "max", "equals", "approx") if k in raw]
    if raw["what"] == GOLDEN:
        for key in given:
            problems.append(f"{where}.{key}: a golden comparison takes file, rtol, atol and tolerances, not {key}")
        if not isinstance(raw.get("file"), str) or not raw.get("file"):
            problems.append(f"{where}.file: a golden comparison needs file = \"PATH\" (a results file written by "
                            "`pipo-cosim run --save-golden PATH`)")
        exp = Expectation(index, Call(GOLDEN, (), GOLDEN), Bound.GOLDEN, file=raw.get("file"),
                          rtol=_tolerance(raw.get("rtol", 0.0), f"{where}.rtol", problems, unit="%"),
                          atol=_tolerance(raw.get("atol", 0.0), f"{where}.atol", problems),
                          tolerances=_tolerance_table(raw.get("tolerances", {}), f"{where}.tolerances", problems),
                          name=str(name), tags=tags)
        return exp if len(problems) == before else None
    what = parse_call(raw["what"], f"{where}.what", problems)
    for key in ("file", "tolerances"):
        if key in raw:
            problems.append(f"{where}.{key}: only a golden comparison (what = \"golden\") takes {key}")
    exp = None
    if not given:
        problems.append(f"{where}: no bound: give min and/or max, equals, or approx (with rtol/atol)")
    elif "equals" in raw and len(given) > 1 or "approx" in raw and len(given) > 1:
        problems.append(f"{where}: give one kind of bound: min and/or max, equals, or approx (got {', '.join(given)})")
    elif "equals" in raw:
        value = raw["equals"]
        if not isinstance(value, (bool, int, float, str)):
            problems.append(f"{where}.equals: expected a boolean, number or text, got {value!r}")
        exp = Expectation(index, what, Bound.EQUALS, equals=value)
    elif "approx" in raw:
        exp = Expectation(index, what, Bound.APPROX, approx=_number(raw["approx"], f"{where}.approx", problems, True),
                          rtol=_tolerance(raw.get("rtol", 0.0), f"{where}.rtol", problems, unit="%"),
                          atol=_absolute(raw.get("atol", 0.0), f"{where}.atol", problems))
    else:
        exp = Expectation(index, what, Bound.RANGE,
                          minimum=_number(raw["min"], f"{where}.min", problems, True) if "min" in raw else None,
                          maximum=_number(raw["max"], f"{where}.max", problems, True) if "max" in raw else None)
    if exp is not None and exp.bound is not Bound.APPROX:
        for key in ("rtol", "atol"):
            if key in raw:
                problems.append(f"{where}.{key}: tolerances go with approx or a golden comparison")
    if exp is None or what is None or len(problems) != before:
        return None
    exp.name, exp.tags = str(name), tags
    if exp.bound is Bound.APPROX and "rtol" not in raw and "atol" not in raw:
        # said, and the entry kept for the checks against the FMUs (its unit), so that their
        # problems are said with this one; the file is refused with them
        problems.append(f"{where}: approx needs a tolerance: rtol and/or atol")
    return exp


def uses_reference(expectations) -> bool:
    """Whether any entry compares a signal with the run's reference (``reference`` argument)."""
    return any("reference" in call.args for e in expectations for _, call in e.calls())


def distinct_name(name: str, index: int, names) -> str:
    """An expectation's name as reports show it: with its entry number (``[[expect]]``'s
    1-based ``index``) where another entry of the scenario has the same name, so that each
    is its own test case (``names``: every entry's name)."""
    return name if list(names).count(name) == 1 else f"{name} [{index}]"


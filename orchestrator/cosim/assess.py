"""A run against its scenario's expectations: names checked before the run, values after.

``expectation_check(measures)`` is a ``System`` check: every measure, argument and signal
an expectation names is looked up in the registry and among the signals the run will
record, each unknown name reported with the closest known one, all problems at once.
``evaluate`` gives one outcome per expectation (JSON-ready, for summary.json): ``name``,
``what``, ``bound`` (as text), ``value``, ``unit`` (the value's: the measure's own, or that
of the signal it is of, as its FMU declares it; null where the signal declares none),
``passed``, ``message``. A bound typed with its unit ("5 mm") is checked before the run to
convert to the value's unit and converted when the run is judged. A value that cannot be
computed fails its expectation with the reason; nothing here raises for a run.
"""
from __future__ import annotations

import math
import time as _time
from pathlib import Path

from . import golden as _golden
from .expectations import Bound, Call, Quantity
from .measures import Arg, NotComputable, Value
from .results import signal_units
from .scenario import closest, match_signals
from .system import recordable_signals, recorded_signals
from .timebase import read_time
from .units import DIMENSIONLESS, converted, factor, in_unit, is_known, prefix_hint, prefixed


# ------------------------------------------------------------------ before the run

def arg_value(value, kind: Arg, what: str = "argument"):
    """A measure's argument as the measure takes it: a time typed with its unit or as a
    fraction ('2 s', '500 ms', '1/2') in s, a fraction typed as a percentage or a ratio
    ('5 %', '1/20') as a number; else as written. Raises ValueError, its message naming
    ``what``, for text that is neither."""
    try:
        if isinstance(value, str) and kind is Arg.SECONDS:
            return float(read_time(value, what, period=False).value)
        if isinstance(value, str) and kind is Arg.FRACTION:
            v = in_unit(value, "-")
            if v is not None:
                return v
            raise ValueError(f"{what}: expected a number (fraction: '0.05', '5 %'), got {value!r}")
    except OverflowError:
        raise ValueError(f"{what}: {value!r} is beyond the range of a float") from None
    return value


def _check_arg(value, kind: Arg, signals: list, where: str, call: Call, stop=None, left_out=()) -> str | None:
    if kind in (Arg.SIGNAL, Arg.SIGNAL_OR_REFERENCE):
        if kind is Arg.SIGNAL_OR_REFERENCE and value == "reference":
            return None
        if isinstance(value, str) and value in left_out:
            return (f"{where}: {call}: {value!r} is not recorded: output_variables leaves it out (add it there, or a "
                    "pattern that matches it)")
        if not isinstance(value, str) or value not in signals:
            extra = ["reference"] if kind is Arg.SIGNAL_OR_REFERENCE else []
            return (f"{where}: {call}: {value!r} is not a recorded signal{closest(value, signals + extra)}"
                    if isinstance(value, str) else f"{where}: {call}: expected a signal name, got {value!r}")
        return None
    if isinstance(value, str) and kind in (Arg.SECONDS, Arg.FRACTION):
        try:
            value = arg_value(value, kind, f"{where}: {call}")
        except ValueError as exc:
            return str(exc)
    if isinstance(value, str):
        return f"{where}: {call}: expected a number ({kind.value}), got {value!r}"
    if kind is Arg.FRACTION and not 0.0 < value < 1.0:
        return f"{where}: {call}: {value:g} must be a fraction between 0 and 1"
    if kind is Arg.SECONDS and not value >= 0.0:
        return f"{where}: {call}: {value:g} s must be >= 0"
    if kind is Arg.SECONDS and stop is not None and value >= stop:     # a time from which the run is read
        return f"{where}: {call}: {value:g} s is not before stop_time ({float(stop):g} s)"
    if kind is Arg.MODE and (value < 1 or value != int(value)):
        return f"{where}: {call}: {value:g} is not a mode number (1, 2, ...)"
    return None


def check_call(call: Call, measures: dict, signals: list, where: str, stop=None, left_out=()) -> list:
    """Problems of one measure as written (unknown name, arguments, signals, a time from
    which to read at or past the run's ``stop`` s; ``left_out``: signals the scenario's
    output_variables do not record)."""
    m = measures.get(call.name)
    if m is None:
        hint = closest(call.name, measures) or f"; known: {', '.join(sorted(measures))}"
        return [f"{where}: unknown measure '{call.name}'{hint}"]
    lo, hi = len(m.params) - m.optional, len(m.params)
    if not lo <= len(call.args) <= hi:
        count = f"{lo}" if lo == hi else f"{lo} to {hi}"
        return [f"{where}: {call} takes {count} argument(s): {m.signature()}"]
    return [p for p, (_, kind) in zip(call.args, m.params)
            for p in [_check_arg(p, kind, signals, where, call, stop, left_out)] if p]


def _bound_kinds(e, measures: dict) -> list:
    """Problems of a bound that does not fit the measure's kind of value."""
    m = measures.get(e.what.name)
    if m is None or e.bound is Bound.GOLDEN:
        return []
    where = f"{e.where}"
    if e.bound is Bound.EQUALS:
        v = e.equals
        fits = {Value.BOOLEAN: isinstance(v, bool), Value.TEXT: isinstance(v, str),
                Value.NUMBER: isinstance(v, (int, float)) and not isinstance(v, bool)}[m.value]
        if fits and m.values and v not in m.values:
            return [f"{where}.equals: {e.what} is one of {', '.join(repr(k) for k in m.values)}, got {v!r}"
                    f"{closest(v, m.values)}"]
        return [] if fits else [f"{where}.equals: {e.what} is a {m.value.value}, got {v!r}"]
    if m.value is not Value.NUMBER:
        return [f"{where}: {e.what} is a {m.value.value}: compare it with equals"]
    for key, call in e.calls()[1:]:
        bm = measures.get(call.name)
        if bm is not None and bm.value is not Value.NUMBER:
            return [f"{where}.{key}: {call} is a {bm.value.value}, not a number"]
    return []


def _unit_name(unit: str) -> str:
    return "no unit" if unit in DIMENSIONLESS else unit


def _bound_units(e, measures: dict, units: dict, analysis_signal: str) -> list:
    """Problems of a bound whose unit is not the value's: typed with a unit (``Quantity``)
    that does not convert to it, or a measure in another unit (``units``: the recorded
    signals'; a unit not known, of a signal that declares none, is not compared)."""
    m = measures.get(e.what.name)
    if m is None or m.value is not Value.NUMBER or e.bound in (Bound.GOLDEN, Bound.EQUALS):
        return []
    unit = m.unit_of(e.what.args, units, analysis_signal)
    out = []
    for key, b in e.bounds():
        where = f"{e.where}.{key}"
        if isinstance(b, Quantity) and unit is None:
            out.append(f"{where}: '{b}' has a unit, but {e.what} has none to convert it to (its signal declares "
                       "no unit): give a plain number")
        elif isinstance(b, Quantity) and factor(b.unit, unit) is None:
            out.append(f"{where}: '{b}' does not convert: {e.what} has no unit (give a plain number or a "
                       "percentage, '10 %')" if unit in DIMENSIONLESS else
                       f"{where}: '{b}' does not convert to {unit}, the unit of {e.what} ({prefix_hint(unit)})"
                       + ("" if is_known(b.unit) else closest(b.unit, prefixed(unit))))
        elif isinstance(b, Call) and b.name in measures and measures[b.name].value is Value.NUMBER:
            other = measures[b.name].unit_of(b.args, units, analysis_signal)
            if unit is not None and other is not None and _unit_name(unit) != _unit_name(other):
                out.append(f"{where}: {b} is in {_unit_name(other)} and {e.what} in {_unit_name(unit)}: "
                           "the two do not compare")
    return out


def _bound_range(e, measures: dict, units: dict, analysis_signal: str) -> list:
    """Problems of bounds typed as numbers that decide nothing: below 0 on a measure that is
    never negative (``Measure.nonnegative``: a max there, or an approx's whole band, never
    passes; a min there, the only bound, always does), or a min above the max (none
    passes). A bound that is a measure's value, or does not convert, is not compared here."""
    m = measures.get(e.what.name)
    if m is None or m.value is not Value.NUMBER or e.bound not in (Bound.RANGE, Bound.APPROX):
        return []
    unit = m.unit_of(e.what.args, units, analysis_signal)

    def number(b):          # a typed bound in the value's unit; None for a measure's value
        if isinstance(b, Quantity):
            return converted(b.value, b.unit, unit) if unit is not None else None
        return b if isinstance(b, float) else None

    lo, hi, target, atol = number(e.minimum), number(e.maximum), number(e.approx), number(e.atol)
    out = []
    if m.nonnegative and hi is not None and hi < 0:
        out.append(f"{e.where}.max: {_bound(e.maximum)} can never pass: {e.what} is never negative")
    if m.nonnegative and lo is not None and lo < 0 and e.maximum is None:     # with a max, the max decides
        out.append(f"{e.where}.min: {_bound(e.minimum)} always passes: {e.what} is never negative (a test that "
                   "cannot fail)")
    if lo is not None and hi is not None and lo > hi:
        out.append(f"{e.where}: min {_bound(e.minimum)} is above max {_bound(e.maximum)}: no value passes")
    if m.nonnegative and target is not None and atol is not None and target + atol + e.rtol * abs(target) < 0:
        out.append(f"{e.where}.approx: {_bound(e.approx)} can never pass: its whole band is below 0, and {e.what} "
                   "is never negative")
    return out


def _bound(b) -> str:
    return str(b) if isinstance(b, Quantity) else f"{b:g}"


def _signals_known(e, measures: dict, signals: list) -> bool:
    """Whether every measure an entry names is known, and every signal it reads recorded."""
    for _, call in e.calls():
        m = measures.get(call.name)
        if m is None or any(kind is Arg.SIGNAL and a not in signals for a, (_, kind) in zip(call.args, m.params)):
            return False
    return True


def check_expectations(scn, loaded: dict, measures: dict, golden_must_exist: bool = False) -> list:
    """Every problem of the scenario's expectations against its FMUs and the registry (the
    units of an entry compared once its measures and signals are known)."""
    signals = recorded_signals(scn, loaded)
    left_out = set(recordable_signals(scn, loaded)) - set(signals)
    units = signal_units(loaded, signals)
    problems = []
    for e in scn.expectations:
        problems += [p for key, call in e.calls() for p in check_call(call, measures, signals, f"{e.where}.{key}",
                                                                       scn.stop_time, left_out)]
        problems += _bound_kinds(e, measures) + _unused_tolerances(e, signals, left_out)
        if _signals_known(e, measures, signals):      # else the unit of a value is not known: said as unknown
            in_units = _bound_units(e, measures, units, scn.analysis_signal)
            problems += in_units or _bound_range(e, measures, units, scn.analysis_signal)
    return problems + (missing_goldens(scn) if golden_must_exist else [])


def _unused_tolerances(e, signals: list, left_out: set) -> list:
    """A golden comparison's ``tolerances`` globs that no signal is compared under: one that
    matches no recorded signal (or only signals output_variables leaves out), or whose every
    signal an earlier glob takes (the first matching glob wins)."""
    out, taken = [], {}
    for glob, _, _ in e.tolerances:
        where = f"{e.where}.tolerances.{glob}"
        matched = match_signals(signals, [glob])[0]
        own = [s for s in matched if s not in taken]
        if not matched:
            hidden = match_signals(sorted(left_out), [glob])[0]
            out.append(f"{where}: matches only signals that output_variables leaves out ({', '.join(hidden)})"
                       if hidden else f"{where}: matches no recorded signal{closest(glob, signals)}")
        elif not own:
            earlier = list(dict.fromkeys(taken[s] for s in matched))
            out.append(f"{where}: every signal it matches is compared under the earlier "
                       f"{' and '.join(repr(g) for g in earlier)} (the first matching glob wins)")
        taken.update((s, glob) for s in own)
    return out


GOLDEN_WRITERS = "`pipo-cosim test --update-golden` or `pipo-cosim run --save-golden FILE`"


def missing_goldens(scn, writers: str = GOLDEN_WRITERS) -> list:
    """A problem for each golden comparison whose file does not exist; ``writers``: the
    commands that write it, for the caller's users (the pytest plugin's option)."""
    return [f"{e.where}.file: {golden_path(scn, e)} does not exist (write it with {writers})"
            for e in scn.expectations if e.bound is Bound.GOLDEN and not golden_path(scn, e).is_file()]


def expectation_check(measures: dict, golden_must_exist: bool = False):
    """A ``System`` check ``(scn, loaded) -> problems`` with this registry of measures."""
    def check(scn, loaded):
        return check_expectations(scn, loaded, measures, golden_must_exist)
    return check


def golden_path(scn, e) -> Path:
    path = Path(e.file)
    return path if path.is_absolute() else scn.base_dir() / path


# ------------------------------------------------------------------ after the run

def _value(call: Call, measures: dict, view):
    m = measures[call.name]
    status = view.summary.get("status")
    if status != "complete" and not m.any_run:
        error = view.summary.get("error")
        raise NotComputable(f"the run did not complete ({status}{': ' + error if error else ''})")
    v = m.compute(view, *[int(a) if kind is Arg.MODE else arg_value(a, kind) for a, (_, kind) in zip(call.args, m.params)])
    if v is None:
        raise NotComputable("no value")
    if m.value is Value.NUMBER:
        v = float(v)
        if math.isnan(v):           # a signal that overflowed: no number to compare (inf still is one)
            raise NotComputable("not a number (nan: a signal it reads overflowed or is undefined)")
    elif m.value is Value.BOOLEAN:
        v = bool(v)
    return v


def unit_on(call: Call, measures: dict, view) -> str | None:
    """The unit of ``call``'s value on this run ("-" for none; None: its signal declares none)."""
    analysis = view.scenario.analysis_signal if view.scenario is not None else ""
    return measures[call.name].unit_of(call.args, view.summary.get("units") or {}, analysis)


def _with_unit(value: float, unit: str | None, digits: int = 6) -> str:
    return f"{value:.{digits}g}" + (f" {unit}" if unit and unit not in DIMENSIONLESS else "")


def _operand(bound, measures, view, unit: str | None):
    """(number, text) of a bound: a number as given (said in the measure's ``unit``, which it
    is taken in), a quantity in the measure's ``unit``, or a measure's value on this run."""
    if isinstance(bound, Call):
        v = _value(bound, measures, view)
        return v, f"{bound} (= {_with_unit(v, unit)})"
    if isinstance(bound, Quantity):
        v = _in(bound, unit)
        return v, str(bound) if bound.unit == unit else f"{bound} (= {_with_unit(v, unit)})"
    return bound, f"{bound:g}" + (f" {unit}" if unit and unit not in DIMENSIONLESS else "")   # taken in its unit


def _in(q: Quantity, unit: str | None) -> float:
    """A typed quantity in the value's ``unit`` (NotComputable where it does not convert)."""
    v = converted(q.value, q.unit, unit) if unit is not None else None
    if v is None:
        raise NotComputable(f"'{q}' does not convert to {unit or 'a signal without a unit'}")
    return v


def _judge(e, measures, view) -> tuple:
    """(value, bound text, passed, message) of a non-golden expectation."""
    value = _value(e.what, measures, view)
    unit = unit_on(e.what, measures, view)
    shown = f"{e.what} = " + (_with_unit(value, unit) if isinstance(value, float) else _show(value))
    if e.bound is Bound.EQUALS:
        ok = value == e.equals
        exact = isinstance(value, float) and not isinstance(e.equals, bool)    # a number compared to the last bit
        return value, f"== {_show(e.equals)}", ok, shown + ("" if ok else f", expected {_show(e.equals)}" + (
            f" exactly (off by {_with_unit(abs(value - e.equals), unit, 3)}; approx takes a tolerance)"
            if exact and math.isfinite(value) else ""))
    if e.bound is Bound.APPROX:
        target, text = _operand(e.approx, measures, view, unit)
        atol = _in(e.atol, unit) if isinstance(e.atol, Quantity) else e.atol
        allowed = atol + e.rtol * abs(target)
        ok = math.isfinite(value) and abs(value - target) <= allowed
        bound = f"{text} +- {_with_unit(allowed, unit, 3)}" + (f" (atol {_show_tol(e.atol)}, rtol {e.rtol:g})"
                                                                if e.atol and e.rtol else "")
        return value, bound, ok, shown + (f", within {bound}" if ok else
                                          f", not within {bound}: off by {_with_unit(abs(value - target), unit, 3)}")
    parts, fails = [], []
    if e.minimum is not None:
        lo, text = _operand(e.minimum, measures, view, unit)
        parts.append(f">= {text}")
        if not value >= lo:
            fails.append(f"below the minimum {text}")
    if e.maximum is not None:
        hi, text = _operand(e.maximum, measures, view, unit)
        parts.append(f"<= {text}")
        if not value <= hi:
            fails.append(f"above the maximum {text}")
    bound = " and ".join(parts)
    return value, bound, not fails, shown + (f", {bound}" if not fails else f" is {' and '.join(fails)}")


def _show_tol(atol) -> str:
    return str(atol) if isinstance(atol, Quantity) else f"{atol:g}"


def _show(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _judge_golden(e, view) -> tuple:
    path = golden_path(view.scenario, e)
    bound = f"matches {e.file} (atol {e.atol:g}, rtol {e.rtol:g}" + \
            (f", {len(e.tolerances)} per-signal glob(s))" if e.tolerances else ")")
    if view.summary.get("status") != "complete":
        raise NotComputable(f"the run did not complete ({view.summary.get('status')})")
    try:
        stored = _golden.read_golden(path)
    except OSError as exc:
        raise NotComputable(f"cannot read the golden {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise NotComputable(f"{path} is not a results file: {exc}") from None
    notes = _golden.provenance_notes(stored, view.scenario, view.fmu_paths)
    cmp = _golden.compare(stored, view.time, view.signals, e.rtol, e.atol, e.tolerances)
    return cmp.largest, bound, cmp.passed, "; ".join(notes + [f"golden: {cmp.message}"])


def evaluate_one(e, measures: dict, view) -> dict:
    t0 = _time.perf_counter()
    unit = "-" if e.bound is Bound.GOLDEN else unit_on(e.what, measures, view)
    out = {"index": e.index, "name": e.name, "what": str(e.what), "tags": list(e.tags), "unit": unit}
    try:
        value, bound, passed, message = _judge_golden(e, view) if e.bound is Bound.GOLDEN else _judge(e, measures, view)
    except NotComputable as exc:
        value, bound, passed, message = None, _bound_text(e), False, f"{e.what}: not computable: {exc}"
    except Exception as exc:     # a measure's own bug: a failed expectation, the other results still stand
        value, bound, passed, message = None, _bound_text(e), False, \
            f"{e.what}: error while computing it: {type(exc).__name__}: {exc}"
    out.update(value=value, bound=bound, passed=bool(passed), message=message,
               time_s=_time.perf_counter() - t0)
    return out


def _bound_text(e) -> str:
    if e.bound is Bound.GOLDEN:
        return f"matches {e.file}"
    if e.bound is Bound.EQUALS:
        return f"== {_show(e.equals)}"
    if e.bound is Bound.APPROX:
        return f"{e.approx} (atol {_show_tol(e.atol)}, rtol {e.rtol:g})"
    return " and ".join(([f">= {e.minimum}"] if e.minimum is not None else []) +
                        ([f"<= {e.maximum}"] if e.maximum is not None else []))


def evaluate(expectations, measures: dict, view) -> list:
    """One outcome per expectation, in file order (see the module docstring)."""
    return [evaluate_one(e, measures, view) for e in expectations]

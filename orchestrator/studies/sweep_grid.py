"""A sweep's grid: axes, their values (exact where they are times), points and their keys.

Axes (command line ``--grid AXIS=VALUES`` or a sweep TOML file's ``[axes]`` table):

- ``INSTANCE.step_size``: an instance's step size (s; also "1/700", "700 Hz", "2 ms");
- ``delay(TO)`` or ``delay(FROM->TO)``: a connection's latency (s), named by its input;
- ``INSTANCE.jitter`` (s), ``INSTANCE.jitter_seed``, ``INSTANCE.offset`` (s);
- ``INSTANCE.VARIABLE``: a parameter or start value;
- ``stop_time`` (s), ``algorithm``.

VALUES: a comma list (``1e-3,5e-3,1e-2``) or ``START:STOP:COUNT`` (COUNT evenly spaced
values, both ends included), computed in exact fractions from the decimals as typed
(``0:0.05:8`` gives k * 0.05 / 7 exactly), so every time of the grid is representable on
the exact clock. The grid is the Cartesian product, in axis order. A time value is exact
in ``sweep.json`` (``json_value``) and rounded for reading in ``sweep.csv`` (``display``).
"""
from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import math
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from ..cosim.errors import COMMAND_LINE, InputError
from ..cosim.scenario import closest, parse_toml, read_toml_file
from ..cosim.timebase import read_time
from ..pipo.builtin import builtin_hint

TIME_KINDS = {"step", "delay", "stop_time"}
TIME_KEYS = {"jitter", "offset"}          # instance keys that are times
SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"
MAX_POINTS = 100_000      # a sweep's grid: at 0.2 s a run, more than five hours on two cores
FILE_KEYS = ["scenario", "axes", "stop_time", "description"]


@dataclass(frozen=True)
class Axis:
    name: str       # as written
    kind: str       # "step", "delay", "set", "instance", "stop_time", "algorithm"
    target: str     # instance, connection key or "instance.variable"
    values: tuple
    origin: str = field(default=COMMAND_LINE, compare=False)    # where it was given: a sweep file's path

    @property
    def column(self) -> str:
        return self.name

    @property
    def is_time(self) -> bool:
        return self.kind in TIME_KINDS or (self.kind == "instance" and self.target.split(".", 1)[1] in TIME_KEYS)


def _exact(text: str, where: str, time: bool, period: bool) -> Fraction:
    try:
        return read_time(text, where, period).value if time else Fraction(text)
    except (ValueError, ZeroDivisionError):
        raise InputError(f"{where}: {text!r} is not a number" + (" of seconds" if time else "")) from None


def _range(text: str, where: str, time: bool, period: bool) -> tuple:
    """START:STOP:COUNT in exact fractions: times stay Fractions; other values become ints
    where START and STOP are integers, else floats (the nearest to the exact value)."""
    a, b, n = (p.strip() for p in text.split(":"))
    try:
        count = int(n)
    except ValueError:
        raise InputError(f"{where}: {text!r} is not START:STOP:COUNT (COUNT a whole number)") from None
    if count < 1:
        raise InputError(f"{where}: COUNT must be >= 1, got {count}")
    if count > MAX_POINTS:
        raise InputError(f"{where}: COUNT {count} is more points than a sweep runs (at most {MAX_POINTS})")
    start, stop = _exact(a, where, time, period), _exact(b, where, time, period)
    if count == 1 and start != stop:
        raise InputError(f"{where}: {text!r} has COUNT 1, which is START alone: give COUNT >= 2 to reach STOP, "
                         "or a single value")
    values = [start + (stop - start) * k / (count - 1) for k in range(count)] if count > 1 else [start]
    if time:
        return tuple(values)
    if all(v.denominator == 1 for v in (start, stop)) and all(v.denominator == 1 for v in values):
        return tuple(int(v) for v in values)
    return tuple(float(v) for v in values)


def parse_values(text, where: str, time: bool = False, period: bool = False) -> tuple:
    """A comma list (numbers parsed as TOML, other words kept) or START:STOP:COUNT."""
    if isinstance(text, (list, tuple)):
        if not text:
            raise InputError(f"{where}: no values")
        ranges = [v for v in text if isinstance(v, str) and v.count(":") == 2 and not v.startswith(("mode:", "delay("))]
        if ranges:
            raise InputError(f"{where}: {ranges[0]!r} in a list is one value, not a range: write the range alone, "
                             f"as a string (= {ranges[0]!r}, without the brackets)")
        return tuple(text)
    text = str(text).strip()
    colons = 0 if text.startswith(("mode:", "delay(")) else text.count(":")
    if colons == 2:
        return _range(text, where, time, period)
    if colons in (1, 3) and "," not in text:
        raise InputError(f"{where}: {text!r} is neither a comma list nor a range: a range is START:STOP:COUNT "
                         "(three parts), such as 0.1:0.2:5")
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            raise InputError(f"{where}: empty value in {text!r}")
        try:
            out.append(parse_toml(f"v = {part}", where)["v"])
        except InputError:
            out.append(part)
    return tuple(out)


def _kind(name: str, where: str) -> tuple:
    if name.startswith("delay(") and name.endswith(")"):
        return "delay", name[6:-1].strip()
    if name in ("stop_time", "algorithm"):
        return name, name
    inst, dot, var = name.partition(".")
    if not dot or not var:
        raise InputError(f"{where}: axis {name!r} must be INSTANCE.step_size, INSTANCE.VARIABLE, INSTANCE.jitter, "
                         "INSTANCE.jitter_seed, delay(TO), delay(FROM->TO), stop_time or algorithm")
    if var == "step_size":
        return "step", inst
    if var in ("jitter", "jitter_seed", "offset"):
        return "instance", name
    return "set", name


def parse_axis(name: str, values, where: str, origin: str = COMMAND_LINE) -> Axis:
    """An axis and its values (each once: a value given twice would run its points twice)."""
    name = str(name).strip()
    kind, target = _kind(name, where)
    probe = Axis(name, kind, target, ())
    parsed = parse_values(values, where, probe.is_time, kind == "step")
    twice = [display(v) for i, v in enumerate(parsed) if v in parsed[:i]]
    if twice:
        raise InputError(f"{where}: {', '.join(dict.fromkeys(twice))} given more than once: each point would run "
                         "twice")
    if probe.is_time:
        _one_time_twice(parsed, where, kind == "step")
    return Axis(name, kind, target, parsed, origin)


def seconds_of(value, period: bool):
    """A time axis's value as exact seconds (a Fraction), None where it is no time (for
    the checks to name)."""
    try:
        return read_time(value, "", period).value
    except ValueError:
        return None


def _one_time_twice(values: tuple, where: str, period: bool) -> None:
    """Refuse a time axis that gives one time in two ways ('1 ms' and 0.001, '700 Hz' and
    1/700): its points would run twice. A value that is no time is left for the checks."""
    seen: dict = {}
    for v in values:
        t = seconds_of(v, period)
        if t is not None:
            seen.setdefault(t, []).append(v)
    same = [" and ".join(repr(v) if isinstance(v, str) else display(v) for v in typed)
            for typed in seen.values() if len(typed) > 1]
    if same:
        each = " each" if len(same) > 1 else ""
        raise InputError(f"{where}: {'; '.join(same)} are one time{each}: each point would run twice")


def json_value(v):
    """A value for JSON, exact: a number where a decimal is exact, else "a/b"."""
    if isinstance(v, Fraction):
        if v.denominator == 1:
            return v.numerator
        f = float(v)
        return f if Fraction(repr(f)) == v else str(v)
    return v


def display(v) -> str:
    """A value for reading (sweep.csv, sweep.md, messages): an exact fraction rounded to 6
    digits, any other value as typed."""
    return f"{float(v):.6g}" if isinstance(v, Fraction) else str(v)


def point_key(axes, values) -> str:
    """The point's identity in sweep.csv (its ``point`` column): JSON of the exact values."""
    return json.dumps({a.name: json_value(v) for a, v in zip(axes, values)}, sort_keys=True)


FIXED_KEY = {"step": "steps", "delay": "delays", "set": "set", "instance": "instance_keys"}   # axis kind -> override


@dataclass
class SweepSpec:
    scenario: str
    axes: list
    stop_time: object = None
    fixed: dict = field(default_factory=dict)    # overrides for every point: set, steps, delays, instance_keys
    stop_origin: str = COMMAND_LINE              # where the stop time was given: a sweep file's path
    file_problems: tuple = ()                    # a sweep file's own ("FILE: problem"), said with the checks'
    numbers: dict = field(default_factory=dict, compare=False)   # {axis: {value typed with a unit: number}}

    def points(self) -> list:
        return list(itertools.product(*[a.values for a in self.axes]))

    def size_problem(self) -> str | None:
        """Why the grid is too large to sweep (more than ``MAX_POINTS`` points), or None."""
        count = math.prod(len(a.values) for a in self.axes)
        if count <= MAX_POINTS:
            return None
        return (f"{' x '.join(f'{len(a.values)} ({a.name})' for a in self.axes)} = {count} points: more than a sweep "
                f"runs (at most {MAX_POINTS})")

    def shown(self, axis: Axis, value) -> str:
        """An axis value as sweep.csv and sweep.md write it: a value typed with its unit as
        the number its FMU is given (``numbers``, from ``sweep.check_spec``: '20 %' as 0.2,
        '500 Hz' as 0.002 s), so that the table and its figures hold numbers; any other
        rounded for reading (``display``)."""
        return display(self.numbers.get(axis.name, {}).get(value, value))

    def base_overrides(self) -> dict:
        """The fixed overrides and the stop time, before any axis."""
        out = copy.deepcopy(self.fixed)
        if self.stop_time is not None:
            out["stop_time"] = self.stop_time
        return out

    def overrides_for(self, values) -> dict:
        """The ``load_scenario`` overrides of one grid point (an axis wins over a fixed override)."""
        out = self.base_overrides()
        for axis, value in zip(self.axes, values):
            if axis.kind == "instance":
                inst, key = axis.target.split(".", 1)
                out.setdefault("instance_keys", {}).setdefault(inst, {})[key] = value
            elif axis.kind in ("step", "delay", "set"):
                out.setdefault(FIXED_KEY[axis.kind], {})[axis.target] = value
            else:
                out[axis.kind] = value
        return out

    def clashes(self) -> list:
        """Problems: a sweep file's own (``file_problems``), an axis given twice, or an axis
        that a fixed override also sets."""
        names = [a.name for a in self.axes]
        problems = list(self.file_problems)       # a sweep file's own keys: with every other problem
        problems += [f"axis {dup!r} appears more than once" for dup in sorted({n for n in names if names.count(n) > 1})]
        fixed = {("steps", k) for k in self.fixed.get("steps", {})} | {("delays", k) for k in self.fixed.get("delays", {})}
        fixed |= {("set", k) for k in self.fixed.get("set", {})}
        fixed |= {("instance_keys", f"{inst}.{key}") for inst, keys in self.fixed.get("instance_keys", {}).items()
                  for key in keys}
        if self.stop_time is not None and any(a.kind == "stop_time" for a in self.axes):
            problems.append("axis stop_time and --stop-time both set the stop time" if self.stop_origin == COMMAND_LINE
                            else f"stop_time = {self.stop_time!r} in {self.stop_origin}: the axis stop_time sets "
                                 "the stop time too")
        if self.fixed.get("algorithm") and any(a.kind == "algorithm" for a in self.axes):
            problems.append("axis algorithm and --algorithm both set the algorithm")
        for a in self.axes:
            kind = FIXED_KEY.get(a.kind)
            if (kind, a.target) in fixed:
                problems.append(f"axis {a.name} is also given as a fixed override ({kind} {a.target})")
        return problems

    def without_clashes(self) -> "SweepSpec":
        """This sweep without the fixed overrides that an axis also sets (``clashes`` says
        them), so that a problem of the name they share is said once, by the axis."""
        fixed = copy.deepcopy(self.fixed)
        for a in self.axes:
            kind = FIXED_KEY.get(a.kind)
            if kind == "instance_keys":
                inst, key = a.target.split(".", 1)
                fixed.get(kind, {}).get(inst, {}).pop(key, None)
            elif kind is not None:
                (fixed.get(kind) or {}).pop(a.target, None)
            elif a.kind == "algorithm":
                fixed.pop("algorithm", None)
        stop = None if any(a.kind == "stop_time" for a in self.axes) else self.stop_time
        return dataclasses.replace(self, fixed=fixed, stop_time=stop)


def read_sweep_file(path, scenario_given: bool = False) -> SweepSpec:
    """``scenario = "..."``, ``[axes]`` {axis: [values] or "a:b:n"}, optional ``stop_time``.
    ``path`` may also name a built-in sweep (``orchestrator/studies/sweeps/NAME.toml``).
    ``scenario_given``: the command line names the scenario, so the file's is not looked for."""
    p = Path(path)
    builtin = sorted(f.stem for f in SWEEP_DIR.glob("*.toml"))
    if not p.exists() and (SWEEP_DIR / f"{path}.toml").is_file():
        p = SWEEP_DIR / f"{path}.toml"
    if not p.is_file():
        raise InputError(f"--file {path}: no such file, and no built-in sweep of that name{closest(path, builtin)}; "
                         f"built-in sweeps: {', '.join(builtin)}")
    doc = read_toml_file(p, "sweep file")
    unknown = tuple(f"{p}: unknown key '{key}'{closest(key, FILE_KEYS)}" for key in doc if key not in FILE_KEYS)
    problems, axes = [], []
    raw = doc.get("axes", {})
    if not isinstance(raw, dict) or not raw:
        problems.append("[axes]: expected a table of AXIS = [values] (at least one)")
        raw = {}
    for name, values in raw.items():
        try:
            axes.append(parse_axis(name, values, f"axes.{name}", str(p)))
        except InputError as exc:
            problems.extend(exc.problems)
    scenario = doc.get("scenario", "sdof-paper")
    if not isinstance(scenario, str):
        problems.append(f"scenario: expected a name or path, got {scenario!r}")
    elif _is_path(scenario) and not scenario_given:      # read from the sweep file's folder
        scenario = str(p.parent / scenario)
        if not Path(scenario).is_file():
            hint = builtin_hint(Path(scenario))
            problems.append(f"scenario: {doc['scenario']!r} is not in {p.parent}/ (a path is read from the sweep "
                            f"file's folder{'; ' + hint if hint else ''})")
    if problems:
        raise InputError([u.split(": ", 1)[1] for u in unknown] + problems, str(p))
    stop = doc.get("stop_time")       # an unknown key is said with the points' checks (``clashes``)
    return SweepSpec(scenario, axes, stop, stop_origin=str(p) if stop is not None else COMMAND_LINE,
                     file_problems=unknown)


def _is_path(scenario: str) -> bool:
    """Whether a sweep file's ``scenario`` names a file (a built-in scenario is a bare name)."""
    return Path(scenario).suffix.lower() in (".toml", ".ssp", ".ssd") or "/" in scenario

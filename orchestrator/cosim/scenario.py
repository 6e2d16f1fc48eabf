"""The system description: a TOML scenario file, checked as a whole before anything runs.

Every problem of a file is gathered and reported together (``InputError.problems``), each
naming the key and, for a misspelt one, the closest valid name. Port-level checks against
the FMUs' model descriptions live in ``system``. ``to_toml`` writes a scenario document
back (the SSP export and ``tune --write`` use it); ``parse_toml`` reads one.

The ``[analysis]`` table names a signal and a start time for whoever analyses the run; the
master itself only uses the signal's instance to start the derived Gauss-Seidel order. It
has no default: a scenario without it has no analysis signal.
"""
from __future__ import annotations

import fnmatch
import json
import math
import re
from dataclasses import dataclass, field
from enum import Enum
from fractions import Fraction
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from .errors import InputError
from .expectations import ENTRY_KEYS, parse_entry
from .names import closest  # noqa: F401  (where the scenario's readers have long found it)
from .timebase import (DEFAULT_RESOLUTION, clock_for, describe, off_grid, read_time,
                       simple_fraction)
from .units import quantity

class Algorithm(str, Enum):
    JACOBI = "jacobi"
    GAUSS_SEIDEL = "gauss-seidel"


@dataclass
class Instance:
    name: str
    fmu: str
    step_size: Fraction          # s
    offset: Fraction = Fraction(0)  # s, phase of the first regular communication point
    parameters: dict = field(default_factory=dict)
    jitter: Fraction = Fraction(0)  # s, largest deviation of a communication point (seeded, uniform)
    jitter_seed: int = 0


@dataclass
class Connection:
    src: str   # "instance.variable" (an output)
    dst: str   # "instance.variable" (an input)
    delay: Fraction = Fraction(0)  # s
    index: int = 0                 # position in the file's [[connections]] (1-based), for messages

    @property
    def src_instance(self):
        return self.src.split(".", 1)[0]

    @property
    def dst_instance(self):
        return self.dst.split(".", 1)[0]


@dataclass
class Event:
    time: Fraction              # s
    target: str                 # "instance.variable"
    value: object
    duration: Fraction | None = None  # s, for a pulse: the value is set back afterwards
    index: int = 0                 # position in the file's [[events]] (1-based), for messages


@dataclass
class Scenario:
    name: str
    source: Path | None
    stop_time: Fraction | None          # None only with deferred_problems (a file that cannot run)
    output_interval: Fraction | None    # likewise
    algorithm: Algorithm
    order: list
    instances: dict
    connections: list
    events: list
    analysis_signal: str
    analysis_start: Fraction | None     # likewise
    description: str = ""
    max_abs: float | None = None
    output_variables: list = field(default_factory=list)   # glob patterns on "instance.variable"; [] = all
    analysis_peak_floor: float = 0.01   # decrement uses peaks down to this fraction of the largest
    # "instance.parameter" -> (text such as "mode:1", value in rad/s, plant instance)
    resolved_targets: dict = field(default_factory=dict)
    # problems found by scenario_from_dict(collect=True), reported by api.System with the rest
    deferred_problems: list = field(default_factory=list)
    # with deferred_problems: connections the file makes to or from an instance left out of
    # the skeleton (its own problems said), for checks that would otherwise miss them
    left_out_connections: list = field(default_factory=list)
    expectations: list = field(default_factory=list)   # expectations.Expectation, checked after the run
    time_resolution: Fraction | None = None   # s, [simulation] time_resolution as given
    warnings: list = field(default_factory=list)   # times snapped or worth a second look
    origins: dict = field(default_factory=dict)    # document key -> the override that set it
    applied: list = field(default_factory=list)    # overrides.Applied, for the command line's echo

    def base_dir(self) -> Path:
        return self.source.parent if self.source else Path.cwd()


KEYS = {
    "": {"description", "simulation", "instances", "connections", "events", "analysis", "expect"},
    "simulation": {"stop_time", "algorithm", "order", "output_interval", "max_abs", "time_resolution",
                   "output_variables"},
    "instance": {"fmu", "step_size", "offset", "parameters", "jitter", "jitter_seed"},
    "connection": {"from", "to", "delay"},
    "event": {"time", "set", "duration"},
    "analysis": {"signal", "start", "peak_floor"},
    "expect": ENTRY_KEYS,
}


def match_signals(names, patterns) -> tuple:
    """(names matching any glob pattern on "instance.variable", in ``names``' order;
    the patterns that match none)."""
    names = list(names)
    unmatched = [p for p in patterns if not fnmatch.filter(names, p)]
    return [n for n in names if any(fnmatch.fnmatchcase(n, p) for p in patterns)], unmatched


class _Checker:
    def __init__(self, strict_times: bool = False):
        self.problems: list = []
        self.warnings: list = []
        self.strict = strict_times
        self.resolution = None        # [simulation] time_resolution, when given
        self.meant: set = set()       # (where, key) an unknown key was taken to mean

    def keys(self, table: dict, kind: str, where: str) -> None:
        for key in table:
            if key not in KEYS[kind]:
                hint = closest(key, KEYS[kind])
                self.problems.append(f"{where}: unknown key '{key}'{hint}")
                if hint:
                    self.meant.add((where, hint.split("'")[1]))

    def require(self, table: dict, key: str, where: str) -> bool:
        """Whether ``key`` is in ``table``; a problem if not, unless a misspelt key was
        taken to mean it (said once, as that unknown key)."""
        if key not in table:
            if (where, key) not in self.meant:
                self.problems.append(f"{where}: missing required key '{key}'")
            return False
        return True

    def time(self, value, where: str, positive=False, period=False, snap=False):
        """Seconds as a Fraction (> 0 if ``positive``, else >= 0), or None after a problem.

        ``period``: a rate ("700 Hz") is accepted. A typed decimal off the time resolution
        (``[simulation] time_resolution`` for every time, else 1 us where ``snap``) is
        snapped to it with a warning, or refused under ``strict_times``."""
        try:
            typed = read_time(value, where, period)
        except ValueError as exc:
            self.problems.append(str(exc))
            return None
        t = typed.value
        resolution = self.resolution or (DEFAULT_RESOLUTION if snap else None)
        snapped = off_grid(typed, resolution) if resolution else None
        if snapped is not None:
            t = self._snap(typed, snapped, resolution, where)
            if t is None:
                return None
        if positive and t <= 0:
            self.problems.append(f"{where}: {describe(typed.value)} is shorter than half the time resolution "
                                 f"{describe(resolution)}, so it would be 0 on that clock" if typed.value > 0 else
                                 f"{where}: must be > 0 s, got {value!r}")
            return None
        if t < 0:
            self.problems.append(f"{where}: must be >= 0 s, got {value!r}")
            return None
        return t

    def _snap(self, typed, snapped, resolution, where: str):
        exact = simple_fraction(typed)
        hint = f'; for exactly {exact} s write "{exact}"' if exact is not None else ""
        text = f"{where}: {typed.text} s is not a whole number of the time resolution {describe(resolution)}"
        if self.strict:
            self.problems.append(f"{text} (--strict-times: not snapped to {describe(snapped)}){hint}")
            return None
        self.warnings.append(f"{text}: snapped to {describe(snapped)}{hint}")
        return snapped

    def step(self, value, where: str, stop):
        """A step size (s): as ``time``; a long decimal close to a simple fraction, or one
        that leaves a last step far shorter than the others, gets one warning."""
        t = self.time(value, where, positive=True, period=True)
        if t is None or self.resolution is not None:
            return t
        typed = read_time(value, where)
        exact = simple_fraction(typed)
        last = stop % t if stop is not None else 0
        short = f"leaves a last step of {float(last):.3g} s before stop_time" if 0 < last < t / 10 ** 6 else ""
        if exact is not None:
            text = (f"{where}: {typed.text} s is taken exactly, as {t} s" + (f", which {short}" if short else "")
                    + f'; for {exact} s write "{exact}"')
            (self.problems if self.strict else self.warnings).append(text + (" (--strict-times)" if self.strict else ""))
        elif short:
            self.warnings.append(f"{where}: {typed.text} s {short}")
        return t

    def table(self, value, where: str) -> dict:
        if not isinstance(value, dict):
            self.problems.append(f"{where}: expected a table, got {type(value).__name__} {value!r}")
            return {}
        return value

    def entries(self, doc: dict, key: str, kind: str):
        """(where, table) for each entry of an array of tables such as [[connections]]."""
        items = doc.get(key, [])
        if not isinstance(items, list):
            self.problems.append(f"{key}: expected an array of tables ([[{key}]])")
            return
        for i, raw in enumerate(items, start=1):
            where = f"{key}[{i}]"
            raw = self.table(raw, where)
            self.keys(raw, kind, where)
            yield where, raw

    def port(self, value, where: str, instances) -> str | None:
        if not isinstance(value, str) or not re.fullmatch(r"[A-Za-z_][\w-]*\.[^\s.][^\s]*", value):
            self.problems.append(f"{where}: expected 'instance.variable', got {value!r}")
            return None
        inst = value.split(".", 1)[0]
        if inst not in instances:
            self.problems.append(f"{where}: unknown instance '{inst}'{closest(inst, instances)}")
            return None
        return value


def _skipped(where: str, kept: list) -> int:
    """Entries before ``where`` ("connections[i]") that were not kept."""
    return int(where.rsplit("[", 1)[1].rstrip("]")) - 1 - len(kept)


def parse_toml(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", where) from None


IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")      # instance names


def scenario_from_dict(doc: dict, name: str, source: Path | None = None, collect: bool = False,
                       strict_times: bool = False) -> Scenario:
    """Check a parsed scenario document; raise one InputError listing every problem.

    ``collect``: when the problems leave a usable skeleton (at least one instance and a
    valid order), return the scenario without the bad entries (an instance whose times are
    bad is kept, with ``step_size`` None; a bad or missing stop time, output interval or
    analysis start is None) and keep the problems in ``deferred_problems``;
    ``api.System`` reports them together with the problems found against the FMUs, so a
    file's problems come in one message. Times are read by ``timebase.read_time``; typed decimals off the
    time resolution are snapped with a warning in ``warnings``, or refused under
    ``strict_times``; a set of times needing too fine a clock is refused (``clock_for``)."""
    where = str(source) if source else name
    ck = _Checker(strict_times)
    if not isinstance(doc, dict):
        raise InputError("a scenario must be a TOML table", where)
    ck.keys(doc, "", "top level")
    description = doc.get("description", "")
    if not isinstance(description, str):
        ck.problems.append(f"description: expected a string, got {description!r}")
        description = ""
    sim_table = ck.table(doc.get("simulation", {}), "[simulation]")
    sim = _simulation(ck, sim_table)
    if "output_interval" in sim_table and sim["stop_time"] is not None and sim["output_interval"] is not None \
            and sim["output_interval"] > sim["stop_time"]:       # given so: the default's 1 ms bounds no short run
        ck.problems.append(f"simulation.output_interval: {float(sim['output_interval']):g} s is longer than "
                           f"stop_time ({float(sim['stop_time']):g} s): results.csv would hold its first and last "
                           "rows only")
    raw_instances = ck.table(doc.get("instances", {}), "[instances]")
    instances = _instances(ck, raw_instances, sim["stop_time"])
    _held_rows(ck, sim["output_interval"], instances)
    order = _order(ck, sim_table, raw_instances)
    connections = _connections(ck, doc, raw_instances, sim["stop_time"])
    events = _events(ck, doc, raw_instances, sim["stop_time"])
    expectations = [parse_entry(i, raw, ck.problems, ck.meant)
                    for i, (_, raw) in enumerate(ck.entries(doc, "expect", "expect"), start=1)]
    expectations = [e for e in expectations if e is not None]
    analysis = _analysis(ck, doc, raw_instances, sim["stop_time"])
    try:
        clock_for(_named_times(sim["stop_time"], sim["output_interval"], analysis["analysis_start"],
                               instances.values(), connections, events))
    except ValueError as exc:
        ck.problems.append(str(exc))
    left_out = []
    if ck.problems:
        # a skeleton to check against the FMUs, so that their problems are said with these:
        # its bad or missing times stay None (``api.System`` refuses it before reading one)
        usable = collect and instances
        if not usable:
            raise InputError(ck.problems, where)
        left_out = [c for c in connections if c.src_instance not in instances or c.dst_instance not in instances]
        connections = [c for c in connections if c.src_instance in instances and c.dst_instance in instances]
        events = [e for e in events if e.target.split(".", 1)[0] in instances]
        if analysis["analysis_signal"].split(".", 1)[0] not in instances:
            analysis["analysis_signal"] = ""
    scn = Scenario(name=name, source=source, order=order, instances=instances, connections=connections,
                   events=events, description=description, time_resolution=ck.resolution,
                   warnings=list(ck.warnings), **sim, **analysis)
    scn.deferred_problems = list(ck.problems)
    scn.left_out_connections = left_out
    scn.expectations = expectations
    return scn


def algorithm_problem(text) -> str | None:
    """What is wrong with an algorithm's name, None if it is one."""
    names = [a.value for a in Algorithm]
    if text in names:
        return None
    return f"{text!r} is not one of {', '.join(repr(n) for n in names)}{closest(text, names)}"


def _simulation(ck: _Checker, sim: dict) -> dict:
    """The [simulation] table's values (Scenario's keyword arguments); problems to ``ck``."""
    ck.keys(sim, "simulation", "[simulation]")
    if "time_resolution" in sim:
        ck.resolution = ck.time(sim["time_resolution"], "simulation.time_resolution", positive=True)
    stop = ck.time(sim["stop_time"], "simulation.stop_time", positive=True) if ck.require(sim, "stop_time", "[simulation]") else None
    out_dt = ck.time(sim.get("output_interval", 1e-3), "simulation.output_interval", positive=True, period=True)
    algo_text = sim.get("algorithm", "jacobi")
    refused = algorithm_problem(algo_text)
    if refused:
        ck.problems.append(f"simulation.algorithm: {refused}")
    algorithm = Algorithm.JACOBI if refused else Algorithm(algo_text)
    max_abs = sim.get("max_abs")
    if max_abs is not None and (isinstance(max_abs, bool) or not isinstance(max_abs, (int, float)) or not max_abs > 0):
        ck.problems.append(f"simulation.max_abs: expected a positive number (divergence bound), got {max_abs!r}")
        max_abs = None
    output_variables = sim.get("output_variables", [])
    if isinstance(output_variables, str):
        output_variables = [output_variables]
    if not isinstance(output_variables, list) or not all(isinstance(p, str) and p for p in output_variables):
        ck.problems.append(f"simulation.output_variables: expected a list of glob patterns on 'instance.variable', "
                           f"got {output_variables!r}")
        output_variables = []
    return dict(stop_time=stop, output_interval=out_dt, algorithm=algorithm, max_abs=max_abs,
                output_variables=list(output_variables))


def _instances(ck: _Checker, raw_instances: dict, stop) -> dict:
    """{name: Instance} of the [instances] tables; an instance with bad times is kept (for
    ``collect``: the problems stop the run)."""
    instances: dict = {}
    if not raw_instances:
        ck.problems.append("[instances]: a scenario needs at least one instance")
    for iname, raw in raw_instances.items():
        w = f"instances.{iname}"
        if not IDENTIFIER.fullmatch(iname):
            ck.problems.append(f"{w}: instance name {iname!r} is not an identifier: use letters, digits and '_', "
                               "not starting with a digit (it is referred to as 'instance.variable')")
        raw = ck.table(raw, w)
        ck.keys(raw, "instance", w)
        fmu = raw.get("fmu") if ck.require(raw, "fmu", w) else None
        if fmu is not None and not isinstance(fmu, str):
            ck.problems.append(f"{w}.fmu: expected an FMU name or path, got {fmu!r}")
        step = ck.step(raw["step_size"], f"{w}.step_size", stop) if ck.require(raw, "step_size", w) else None
        offset = ck.time(raw.get("offset", 0), f"{w}.offset", snap=True)
        if step is not None and offset is not None and offset >= step:
            ck.problems.append(f"{w}.offset: {float(offset):g} s must be smaller than the step size {float(step):g} s")
        params = dict(ck.table(raw.get("parameters", {}), f"{w}.parameters"))     # a copy: the bad ones are left out
        _check_parameters(ck, params, w)
        jitter = ck.time(raw.get("jitter", 0), f"{w}.jitter", snap=True)
        seed = raw.get("jitter_seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            ck.problems.append(f"{w}.jitter_seed: expected an integer, got {seed!r}")
            seed = 0
        if jitter and step is not None and not jitter < step / 2:
            ck.problems.append(f"{w}.jitter: {float(jitter):g} s must be below half the step size, "
                               f"{float(step / 2):g} s")
        if jitter and offset:
            ck.problems.append(f"{w}.jitter: cannot be combined with an offset")
        if isinstance(fmu, str):
            instances[iname] = Instance(iname, fmu, step, offset or Fraction(0), dict(params), jitter or Fraction(0), seed)
    return instances


def _held_rows(ck: _Checker, output_interval, instances: dict) -> None:
    """A warning for each instance that steps at least as often as rows are written but
    not on their grid (no offset or jitter): a row between its communication points holds
    its output of the point before (the recorder reads the newest output, ``reads``), so
    the row's time is not the output's; by up to its step less the greatest common
    divisor of the two. Said of the step size, naming the output interval (an override of
    either is named for it: ``overrides.attribute``), with the intervals that would not."""
    for inst in instances.values() if output_interval is not None else ():
        step = inst.step_size
        if step is None or inst.offset or inst.jitter or step > output_interval or not output_interval % step:
            continue
        lag = step - _fraction_gcd(step, output_interval)
        below = (output_interval // step) * step
        ck.warnings.append(f"instances.{inst.name}.step_size: {describe(step)} does not divide output_interval "
                           f"({describe(output_interval)}): a row between its steps holds its output of the step "
                           f"before, up to {describe(lag)} older than the row's time; an output interval of "
                           f"{describe(below)} or {describe(below + step)} would not")


def _fraction_gcd(a: Fraction, b: Fraction) -> Fraction:
    """The greatest Fraction of which both are whole multiples."""
    d = math.lcm(a.denominator, b.denominator)
    return Fraction(math.gcd(int(a * d), int(b * d)), d)


def _check_parameters(ck: _Checker, params: dict, where: str) -> None:
    """Problems of values no FMU takes; those are left out of ``params``, so that the FMUs'
    own checks do not say them a second time ("g1 = nan must be finite")."""
    for pname, value in list(params.items()):
        if not isinstance(value, (bool, int, float, str)):
            ck.problems.append(f"{where}.parameters.{pname}: expected a number, boolean or string, got {value!r}")
            del params[pname]
        elif isinstance(value, float) and not math.isfinite(value):
            ck.problems.append(f"{where}.parameters.{pname}: {value!r} is not a finite number")
            del params[pname]


def _typed_quantity(value) -> bool:
    """Whether ``value`` is text of a number with its unit ('5 mm', '20 %'): read against
    the variable's unit once the FMUs are open (``typed_values``)."""
    try:
        return isinstance(value, str) and quantity(value) is not None
    except ValueError:
        return True             # past a float's range: said by typed_values, with its place


def _order(ck: _Checker, sim: dict, raw_instances: dict) -> list:
    """[simulation] order: every instance exactly once, or empty."""
    names, before = list(raw_instances), len(ck.problems)
    order = sim.get("order", [])
    if not isinstance(order, list) or not all(isinstance(o, str) for o in order):
        ck.problems.append(f"simulation.order: expected a list of instance names, got {order!r}")
        order = []
    unknown = [o for o in order if o not in raw_instances]
    for o in unknown:
        ck.problems.append(f"simulation.order: unknown instance '{o}'{closest(o, names)}")
    if order and (len(order) != len(set(order)) or len(order) != len(names)
                  or not unknown and set(order) != set(raw_instances)):    # a misspelt name alone: said above
        ck.problems.append(f"simulation.order: must list every instance exactly once ({', '.join(names)})")
    # a bad order leaves the order to be derived: the rest is still checked against the FMUs
    return [] if len(ck.problems) > before else order


def _connections(ck: _Checker, doc: dict, raw_instances: dict, stop=None) -> list:
    connections = []
    for w, raw in ck.entries(doc, "connections", "connection"):
        src = ck.port(raw["from"], f"{w}.from", raw_instances) if ck.require(raw, "from", w) else None
        dst = ck.port(raw["to"], f"{w}.to", raw_instances) if ck.require(raw, "to", w) else None
        delay = ck.time(raw.get("delay", 0), f"{w}.delay", snap=True)
        if delay is not None and stop is not None and delay >= stop:      # its buffer and probes would be of the delay
            ck.problems.append(f"{w}.delay: {describe(delay)} is not shorter than the run (stop_time "
                               f"{describe(stop)}): nothing it carries would arrive before the end")
            delay = None
        if src and dst:        # a bad delay (its problem said) stood in by 0: its ports are checked all the same
            connections.append(Connection(src, dst, Fraction(0) if delay is None else delay,
                                          len(connections) + 1 + _skipped(w, connections)))
    return connections


def _events(ck: _Checker, doc: dict, raw_instances: dict, stop) -> list:
    events = []
    for number, (w, raw) in enumerate(ck.entries(doc, "events", "event"), start=1):
        t = ck.time(raw["time"], f"{w}.time") if ck.require(raw, "time", w) else None
        duration = ck.time(raw["duration"], f"{w}.duration", positive=True) if "duration" in raw else None
        sets = ck.table(raw["set"], f"{w}.set") if ck.require(raw, "set", w) else {}
        if "set" in raw and not sets:
            ck.problems.append(f"{w}.set: sets nothing")
        for target, value in sets.items():
            port = ck.port(target, f"{w}.set", raw_instances)
            if not isinstance(value, (bool, int, float)) and not _typed_quantity(value):
                ck.problems.append(f"{w}.set.{target}: expected a number, a quantity such as '5 mm', or a boolean, "
                                   f"got {value!r}")
            elif port and t is not None:
                events.append(Event(t, port, value, duration, number))
        if stop is not None and t is not None and t > stop:
            ck.problems.append(f"{w}.time: {describe(t)} is after stop_time ({describe(stop)})")
    return events


def _analysis(ck: _Checker, doc: dict, raw_instances: dict, stop) -> dict:
    """The [analysis] table's values (Scenario's keyword arguments); no default signal."""
    analysis = ck.table(doc.get("analysis", {}), "[analysis]")
    ck.keys(analysis, "analysis", "[analysis]")
    signal = analysis.get("signal")
    signal = "" if signal is None else (ck.port(signal, "analysis.signal", raw_instances) or "")
    a_start = ck.time(analysis.get("start", 0), "analysis.start")
    if stop is not None and a_start is not None and a_start >= stop:
        ck.problems.append(f"analysis.start: {analysis.get('start')!r} s must be before stop_time ({float(stop):g} s)")
    peak_floor = analysis.get("peak_floor", 0.01)
    if isinstance(peak_floor, bool) or not isinstance(peak_floor, (int, float)) or not 0.0 < peak_floor < 1.0:
        ck.problems.append(f"analysis.peak_floor: expected a fraction between 0 and 1 (exclusive), got {peak_floor!r}")
        peak_floor = 0.01
    return dict(analysis_signal=signal, analysis_start=a_start, analysis_peak_floor=float(peak_floor))


def _named_times(stop, out_dt, a_start, instances, connections, events) -> list:
    named = [("simulation.stop_time", stop), ("simulation.output_interval", out_dt), ("analysis.start", a_start)]
    for inst in instances:
        w = f"instances.{inst.name}"
        named += [(f"{w}.step_size", inst.step_size), (f"{w}.offset", inst.offset), (f"{w}.jitter", inst.jitter)]
    named += [(f"connections[{c.index}].delay", c.delay) for c in connections]
    for ev in events:
        named += [(f"events[{ev.index}].time", ev.time), (f"events[{ev.index}].duration", ev.duration)]
    return [(key, t) for key, t in named if t is not None]


def scenario_times(scn: Scenario) -> list:
    """[(key, seconds)] of every time the scenario's clock must hold, each named by its key."""
    return _named_times(scn.stop_time, scn.output_interval, scn.analysis_start, scn.instances.values(),
                        scn.connections, scn.events)


def read_scenario_file(source: Path) -> dict:
    """The parsed document of a scenario TOML file (an FMU given in its place: said so)."""
    if Path(source).suffix.lower() == ".fmu":
        raise InputError("an FMU, not a scenario: `pipo-cosim info` describes an FMU; a scenario (.toml, .ssp, "
                         ".ssd) names FMUs in its [instances]", str(source))
    return read_toml_file(source, "scenario")


def read_toml_file(source: Path, what: str = "file") -> dict:
    """The parsed document of a TOML file (``what`` it is, for the message: "scenario",
    "sweep file"); one InputError naming the file for one that cannot be read, is not UTF-8
    (a byte-order mark, which Windows editors write, is read past) or is not TOML."""
    try:
        text = Path(source).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"cannot read {what}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at position "
                         f"{exc.start}); TOML files are UTF-8", str(source)) from None
    except OSError as exc:
        raise InputError(f"cannot read {what}: {exc.strerror or exc}", str(source)) from None
    return parse_toml(text, str(source))


def toml_value(v) -> str:
    """One TOML value: exact times (Fractions) as strings such as "1/750"."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, Fraction):
        return f'"{v}"' if v.denominator != 1 else str(v.numerator)
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    return json.dumps(str(v))          # a JSON string is a valid TOML basic string


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def to_toml(doc: dict) -> str:
    """A scenario document (as ``parse_toml`` gives) as TOML text that parses back equal."""
    lines = []
    for key, value in doc.items():
        if not isinstance(value, (dict, list)) or (isinstance(value, list) and not any(isinstance(x, dict) for x in value)):
            lines.append(f"{_toml_key(key)} = {toml_value(value)}")
    for key, value in doc.items():
        if isinstance(value, dict):
            _table(lines, [key], value)
        elif isinstance(value, list) and any(isinstance(x, dict) for x in value):
            for entry in value:
                lines += ["", f"[[{_toml_key(key)}]]"]
                lines += [f"{_toml_key(k)} = {toml_value(v)}" for k, v in entry.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


def _table(lines: list, path: list, table: dict) -> None:
    plain = {k: v for k, v in table.items() if not isinstance(v, dict) or k == "parameters" or k == "set"}
    nested = {k: v for k, v in table.items() if k not in plain}
    if plain or not nested:
        lines += ["", "[" + ".".join(_toml_key(p) for p in path) + "]"]
        lines += [f"{_toml_key(k)} = {toml_value(v)}" for k, v in plain.items()]
    for k, v in nested.items():
        _table(lines, path + [k], v)


def scenario_document(scn: Scenario, fmus: bool = True, parameters: bool = True) -> dict:
    """A ``Scenario`` as a document for ``to_toml`` (``fmus``/``parameters``: include the
    instances' FMU and parameter values; the SSP export keeps those in its own XML)."""
    sim = {"stop_time": scn.stop_time, "output_interval": scn.output_interval, "algorithm": scn.algorithm.value}
    if scn.order:
        sim["order"] = list(scn.order)
    if scn.max_abs is not None:
        sim["max_abs"] = scn.max_abs
    if scn.output_variables:
        sim["output_variables"] = list(scn.output_variables)
    instances = {}
    for name, inst in scn.instances.items():
        table = {"fmu": inst.fmu} if fmus else {}
        table["step_size"] = inst.step_size
        if inst.offset:
            table["offset"] = inst.offset
        if inst.jitter:
            table.update(jitter=inst.jitter, jitter_seed=inst.jitter_seed)
        if parameters and inst.parameters:
            table["parameters"] = dict(inst.parameters)
        instances[name] = table
    doc = {"description": scn.description, "simulation": sim, "instances": instances,
           "connections": [{"from": c.src, "to": c.dst, "delay": c.delay} for c in scn.connections]}
    if scn.events:
        doc["events"] = [dict({"time": ev.time, "set": {ev.target: ev.value}},
                              **({"duration": ev.duration} if ev.duration is not None else {})) for ev in scn.events]
    if scn.analysis_signal:
        doc["analysis"] = {"signal": scn.analysis_signal, "start": scn.analysis_start,
                           "peak_floor": scn.analysis_peak_floor}
    return doc

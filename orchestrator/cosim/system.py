"""A scenario resolved against its FMUs: port checks, the Gauss-Seidel order, the plan.

``check_system`` gathers every problem of a scenario against its FMUs' model descriptions
(unknown instance or variable with the closest names, wrong causality, type mismatch, an
input connected twice, event targets) and raises them together. ``System`` opens the FMU
files, runs those checks and any the caller adds (a study's own contracts), and plans the
run on the exact clock: nodes, links, recorded signals and output ticks.
"""
from __future__ import annotations

import os
from contextlib import ExitStack
from pathlib import Path

from .algorithm import Link, Node
from .errors import InputError
from .fmu_access import install_pythonfmu_guard, open_fmu, port_order, variable_unit
from .loopdelay import loop_delay
from .scenario import Algorithm, Scenario, closest, match_signals
from .timebase import TimeBase
from .typed_values import resolve_quantities
from .units import is_known, quantity

EXCHANGED = ("Real", "Integer", "Enumeration", "Boolean")   # recorded and connectable; String is neither


def resolve_path(spec: str, base_dir: Path) -> Path:
    """An instance's ``fmu``: a path to a ``.fmu`` file, relative to the scenario's folder."""
    path = Path(spec)
    if not spec.lower().endswith(".fmu") and "/" not in spec and os.sep not in spec:
        raise InputError(f"fmu = '{spec}' is not a path to a .fmu file")
    return path if path.is_absolute() else (base_dir / path)


def type_ok(var_type: str, value) -> bool:
    """Whether ``value`` is one a variable of the FMI type ``var_type`` takes as it is."""
    if var_type == "Real":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if var_type in ("Integer", "Enumeration"):
        return isinstance(value, int) and not isinstance(value, bool)
    if var_type == "Boolean":
        return isinstance(value, bool)
    return isinstance(value, str)


def _a(type_name: str) -> str:
    """"a Real", "an Integer"."""
    return ("an " if type_name[:1] in "AEIOU" else "a ") + type_name


def _wrong_type(where: str, type_name: str, value) -> str:
    """A value not of its variable's type, said with what to give instead where a unit was
    typed for an Integer ("5 samples": an Integer's value is the number alone)."""
    line = f"{where}: expected {_a(type_name)}, got {value!r}"
    try:
        q = quantity(value) if isinstance(value, str) and type_name in ("Integer", "Enumeration") else None
    except ValueError:
        q = None
    if q is None or not q[1]:
        return line
    number = q[0]
    given = str(number.numerator) if number.denominator == 1 else "a whole number"
    return line + f" (give {given} alone: {_a(type_name)} takes its number without the unit)"


def _declared(var, attribute: str):
    """A variable's ``min`` or ``max`` as a number: its own, else its declared type's (None)."""
    text = getattr(var, attribute, None)
    if text is None and getattr(var, "declaredType", None) is not None:
        text = getattr(var.declaredType, attribute, None)
    try:
        return None if text is None else float(text)
    except ValueError:
        return None


def _range_problems(where: str, var, value) -> list:
    """A value outside the variable's declared [min, max] (Real, Integer, Enumeration)."""
    if var.type not in ("Real", "Integer", "Enumeration"):
        return []
    low, high = _declared(var, "min"), _declared(var, "max")
    if (low is not None and value < low) or (high is not None and value > high):
        span = f"[{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}]"
        return [f"{where}: {value!r} is outside the range {span} that the FMU declares for '{var.name}'"]
    return []


def _connection_unit_problems(where: str, c, src_fmu, src, dst_fmu, dst) -> list:
    """A connection between ports in two units the master would not convert between: both
    known (``units.is_known``), different (m to mm, m to N), and one of them declared (a
    ``unit`` attribute; two read from descriptions are guesses, "rod(s)", not compared)."""
    declared = any(getattr(v, "unit", None) or getattr(getattr(v, "declaredType", None), "unit", None)
                   for v in (src, dst))
    src_unit, dst_unit = variable_unit(src_fmu, src), variable_unit(dst_fmu, dst)
    if not declared or not src_unit or not dst_unit or src_unit == dst_unit \
            or not (is_known(src_unit) and is_known(dst_unit)):
        return []
    return [f"{where}: '{c.src}' is in {src_unit} and '{c.dst}' in {dst_unit}: the master passes values as they are "
            "(no unit conversion), so both ends need the same unit"]


def _connection_type_problems(where: str, c, src, dst) -> list:
    """Connected variables must have the same type (Enumerations the same declared type);
    String connections are not exchanged."""
    if src.type != dst.type:
        return [f"{where}: '{c.src}' is {src.type} but '{c.dst}' is {dst.type}; a connection needs the same type "
                "at both ends"]
    if src.type == "String":
        return [f"{where}: '{c.src}' is a String; String connections are not supported (Real, Integer, "
                "Enumeration and Boolean are)"]
    if src.type == "Enumeration":
        a, b = (getattr(getattr(v, "declaredType", None), "name", None) for v in (src, dst))
        if a != b:
            return [f"{where}: '{c.src}' is the enumeration {a} but '{c.dst}' is {b}"]
    return []


def derive_order(scn: Scenario) -> list:
    """Gauss-Seidel order: depth-first along the connections from the analysis signal's
    instance (in a PIPO loop, the plant), else from the first instance, then any instance
    not reached, in file order."""
    start = scn.analysis_signal.split(".", 1)[0] if scn.analysis_signal else next(iter(scn.instances), "")
    order: list = []

    def visit(name):
        if name in order or name not in scn.instances:
            return
        order.append(name)
        for c in scn.connections:
            if c.src_instance == name:
                visit(c.dst_instance)
    visit(start)
    for name in scn.instances:
        visit(name)
    return order


def _port_hint(var: str, variables: dict, causalities, taken: set) -> str:
    """The closest variable of the right kind, leaving out those ``taken`` (an input that
    another connection feeds, an output that feeds the same instance already: seldom the
    one meant); where none of the others is close, the few others there are."""
    fitting = [n for n, u in variables.items() if u.causality in causalities]
    others = [n for n in fitting if n not in taken]
    hint = closest(var, others)
    if hint or not taken or (others and len(others) > 8):
        return hint or closest(var, fitting or variables)
    kind = {("output",): "outputs", ("input",): "inputs"}.get(tuple(causalities), "ports")
    return f" (its other {kind}: {', '.join(others) or 'none'})"


def _parameter_problems(scn: Scenario, loaded: dict, texts: bool = True) -> list:
    """Problems of the instances' parameter values against their FMUs (a name the FMU does
    not have, a variable that cannot be set, a value of the wrong type or out of range); an
    instance missing from ``loaded`` is left out, and so is the type of a text value where
    ``texts`` is false (a study's check that did not run may read it: "mode:1")."""
    problems = []
    fed = {c.dst for c in scn.connections}
    for name, inst in scn.instances.items():
        if name not in loaded:
            continue
        variables = loaded[name].variables
        for pname, value in inst.parameters.items():
            w = f"instances.{name}.parameters.{pname}"
            if f"{name}.{pname}" in fed and pname in variables and variables[pname].causality == "input":
                problems.append(f"{w}: '{name}.{pname}' is a connected input: the connection sets it before every "
                                "step, the first included, so a value given here would never be used")
                continue
            if pname not in variables:
                problems.append(f"{w}: '{name}' ({loaded[name].md.modelName}) has no parameter '{pname}'"
                                f"{closest(pname, [n for n, v in variables.items() if v.causality in ('parameter', 'input')])}")
                continue
            v = variables[pname]
            if v.causality not in ("parameter", "input") or v.variability == "constant":
                settable = [n for n, u in variables.items() if u.causality in ("parameter", "input")
                            and u.variability != "constant"]
                problems.append(f"{w}: '{pname}' is a {v.variability} {v.causality}; only parameters and inputs can "
                                f"be set{closest(pname, settable)}")
            elif not texts and isinstance(value, str):
                continue
            elif not type_ok(v.type, value):
                problems.append(_wrong_type(w, v.type, value))
            else:
                problems.extend(_range_problems(w, v, value))
    return problems


class _Ports:
    """The ports a check looks up in ``loaded``, its problems in ``problems``."""

    def __init__(self, loaded: dict):
        self.loaded, self.problems = loaded, []

    def lookup(self, port: str, where: str, causalities, what: str, taken=()):
        """The variable of "instance.variable" if it has one of ``causalities``, else None
        with the problem noted (none for an instance missing from ``loaded``)."""
        inst, var = port.split(".", 1)
        if inst not in self.loaded:
            return None
        variables = self.loaded[inst].variables
        if var not in variables:
            self.problems.append(f"{where}: '{inst}' ({self.loaded[inst].md.modelName}) has no variable '{var}'"
                                 f"{_port_hint(var, variables, causalities, set(taken))}")
            return None
        v = variables[var]
        if v.causality not in causalities:
            self.problems.append(f"{where}: '{port}' is {v.causality}, not {what}")
            return None
        return v


def check_system(scn: Scenario, loaded: dict, texts: bool = True) -> None:
    """Raise one InputError listing every problem of the scenario against its FMUs. An
    instance missing from ``loaded`` (its file could not be opened: ``open_files``) is left
    out: what names it is not checked, the rest is; ``texts`` false: a parameter's text
    value is not type-checked (``_parameter_problems``)."""
    ports = _Ports(loaded)
    ports.problems += _parameter_problems(scn, loaded, texts)
    connected = _connection_problems(scn, ports)
    _event_problems(scn, ports, connected)
    if scn.analysis_signal:
        ports.lookup(scn.analysis_signal, "analysis.signal", ("output",), "an output")
    if scn.output_variables and all(name in loaded for name in scn.instances):
        every = recordable_signals(scn, loaded)
        for pattern in match_signals(every, scn.output_variables)[1]:
            ports.problems.append(f"simulation.output_variables: {pattern!r} matches no recorded signal "
                                  f"('instance.variable' of an output or a connected input){closest(pattern, every)}")
    if ports.problems:
        raise InputError(ports.problems, str(scn.source) if scn.source else scn.name)


def _connection_problems(scn: Scenario, ports: _Ports) -> dict:
    """The connections' problems noted in ``ports``; returns {input: the index of the
    connection that feeds it}."""
    connected: dict = {}
    for i, c in enumerate(scn.connections, start=1):
        i = c.index or i
        w = f"connections[{i}]"
        feeding = [d.src.split(".", 1)[1] for d in scn.connections
                   if d is not c and d.src_instance == c.src_instance and d.dst_instance == c.dst_instance]
        fed = [d.dst.split(".", 1)[1] for d in scn.connections if d is not c and d.dst_instance == c.dst_instance]
        src = ports.lookup(c.src, f"{w}.from", ("output",), "an output", feeding)
        dst = ports.lookup(c.dst, f"{w}.to", ("input",), "an input", fed)
        if c.dst in connected:
            ports.problems.append(f"{w}.to: input '{c.dst}' is already connected by connections[{connected[c.dst]}]")
        connected.setdefault(c.dst, i)
        if src is not None and dst is not None:
            ports.problems.extend(_connection_type_problems(w, c, src, dst) or _connection_unit_problems(
                w, c, ports.loaded[c.src_instance], src, ports.loaded[c.dst_instance], dst))
        if c.src_instance == c.dst_instance:
            ports.problems.append(f"{w}: connects instance '{c.src_instance}' to itself")
    return connected


def _event_problems(scn: Scenario, ports: _Ports, connected: dict) -> None:
    """The events' problems noted in ``ports`` (``connected``: the inputs connections feed)."""
    for ev in scn.events:
        w = f"events[{ev.index}].set.{ev.target}"
        v = ports.lookup(ev.target, w, ("input", "parameter"), "an input or a parameter")
        if v is None:
            continue
        if v.causality == "parameter" and v.variability != "tunable":
            ports.problems.append(f"{w}: parameter is {v.variability}, only tunable parameters can change during a run")
        if ev.target in connected:
            ports.problems.append(f"{w}: input is connected; an event cannot override a connection")
        if not type_ok(v.type, ev.value):
            ports.problems.append(_wrong_type(w, v.type, ev.value))
        else:
            ports.problems.extend(_range_problems(w, v, ev.value))


def recorded_outputs(loaded) -> list:
    """Names of the outputs a run exchanges and records (Real, Integer, Enumeration,
    Boolean; String ones are left out), in ``port_order``: Real first, each type in
    model-description order."""
    return port_order(loaded, [v.name for v in loaded.md.modelVariables
                               if v.causality == "output" and v.type in EXCHANGED])


def unrecorded_outputs(scn: Scenario, loaded: dict) -> list:
    """The "instance.variable" outputs a run does not record (String ones)."""
    return [f"{n}.{v.name}" for n in scn.instances for v in loaded[n].md.modelVariables
            if v.causality == "output" and v.type not in EXCHANGED]


def recordable_signals(scn: Scenario, loaded: dict) -> list:
    """Every signal a run could record, before output_variables selects (``selected``)."""
    outs = [f"{n}.{v}" for n in scn.instances for v in recorded_outputs(loaded[n])]
    inputs = [f"{n}.{v}" for n in scn.instances for v in connected_inputs(scn, loaded, n)]
    return outs + inputs


def selected(scn: Scenario, names: list) -> list:
    """``names`` that ``simulation.output_variables`` keeps (all when it is empty); the
    analysis signal is always kept."""
    if not scn.output_variables:
        return list(names)
    chosen = set(match_signals(names, scn.output_variables)[0]) | {scn.analysis_signal}
    return [n for n in names if n in chosen]


def recorded_signals(scn: Scenario, loaded: dict) -> list:
    """What a run records (``System.record``, the columns of results.csv after ``time``):
    every recorded output of every instance (``recorded_outputs``), then every connected
    input, as "instance.variable"; only those ``simulation.output_variables`` selects
    (``selected``)."""
    return selected(scn, recordable_signals(scn, loaded))


def connected_inputs(scn: Scenario, loaded: dict, name: str) -> list:
    """Names of an instance's connected inputs, in ``port_order`` (connections' order within a type)."""
    variables = loaded[name].variables       # an unknown one is reported by check_system, not recorded
    return port_order(loaded[name], [c.dst.split(".", 1)[1] for c in scn.connections
                                     if c.dst_instance == name and c.dst.split(".", 1)[1] in variables])


def scenario_problems(scn: Scenario, loaded: dict, checks=()) -> list:
    """Every problem of a scenario against its opened FMUs (``loaded``): those found when it
    was read (``deferred_problems``), its values typed with a unit (converted in place,
    ``typed_values``), the caller's ``checks``, then the port checks."""
    typed = resolve_quantities(scn, loaded)            # "5 mm" read before any check reads it
    problems = list(scn.deferred_problems) + typed
    for check in checks:
        problems.extend(check(scn, loaded))
    return problems + _port_problems(scn, loaded, typed)


def _port_problems(scn: Scenario, loaded: dict, typed: list, texts: bool = True) -> list:
    """``check_system``'s problems (``texts``: see there), but for a value whose unit did not
    convert (``typed`` names it already: not also its type)."""
    said = {p.split(":", 1)[0] for p in typed}
    try:
        check_system(scn, loaded, texts)
    except InputError as exc:
        return [p for p in exc.problems if p.split(":", 1)[0] not in said]
    return []


def open_files(scn: Scenario, resolve, opener, stack: ExitStack, where: str | None, checks=()) -> tuple:
    """({instance: path}, {instance: LoadedFmu}) of every instance's FMU file, each file
    opened once by ``opener(path, where)`` and closed by ``stack``; raises the problems of
    the files together, after the scenario's own (``deferred_problems``) and with those the
    caller's ``checks`` find in the files that opened (``_partial_checks``)."""
    paths, loaded, by_path, problems = {}, {}, {}, []
    for name, inst in scn.instances.items():
        try:
            path = resolve(inst.fmu, scn.base_dir())
            if path not in by_path:
                by_path[path] = opener(path, f"instances.{name}.fmu")
                stack.callback(by_path[path].close)
            paths[name] = path
            loaded[name] = by_path[path]
        except InputError as exc:
            problems.extend(f"instances.{name}.fmu: {p}" for p in exc.problems)
    if problems:          # the values and ports of the files that opened are checked all the same, but
        typed = resolve_quantities(scn, loaded)          # texts a study's checks would read ("mode:1")
        problems += typed + _partial_checks(scn, loaded, checks) + _port_problems(scn, loaded, typed, texts=False)
        raise InputError(list(scn.deferred_problems) + problems, where)
    return paths, loaded


def _partial_checks(scn: Scenario, loaded: dict, checks) -> list:
    """The problems ``checks`` find with some instances' files missing (``loaded`` holds
    those that opened): a misspelt FMU name then hides no other value's problem. A check
    that needs a missing instance (it raises) is left to the run after the name is mended."""
    out = []
    for check in checks:
        try:
            out += check(scn, loaded)
        except Exception:       # noqa: BLE001 - it reads an instance whose file did not open
            pass
    return out


def run_bytes(rows: int, signals: int) -> int:
    """Bytes a run holds for its recording at its peak: per row, a float64 for each signal
    and the time, three times over past ``recording.ROOM_BYTES`` (the room doubles as rows
    come: the old and the new at once), and the row's tick (a Python int in a list, and in
    the array the loop reads). The fetch flags are made a block at a time as the loop
    steps (``reads``, the compiled loop's own): their memory does not grow with the run."""
    from .recording import ROOM_BYTES
    values = rows * 8 * (signals + 1)
    return (values if values <= ROOM_BYTES else 3 * values) + rows * (8 + 36)


def free_memory_bytes() -> int | None:
    """The memory free for a new allocation (Linux's MemAvailable), else None (not checked)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


class System:
    """A scenario resolved against its FMUs: open files, clock, nodes and links.

    ``resolve(spec, base_dir) -> Path`` finds an instance's FMU file (default: a path);
    ``checks``: callables ``(scn, loaded) -> [problem, ...]`` run before the port checks
    (a study's contracts, its rewriting of parameter values), so that every problem of the
    scenario is reported together. ``opener(path, where) -> LoadedFmu``: how a file is
    opened (``fmu_access.open_fmu``; ``KEPT_FMUS.open`` keeps it extracted for the next
    system). Close with ``close`` (or use ``with``)."""

    def __init__(self, scn, resolve=resolve_path, checks=(), opener=open_fmu):
        if not isinstance(scn, Scenario):
            raise TypeError(f"System: a Scenario (load_scenario(name or path)) is needed, got {type(scn).__name__} "
                            f"{scn!r:.60}")
        install_pythonfmu_guard()
        self._opener, self._checks = opener, checks
        self.closed = False
        self.scn = scn
        self._stack = ExitStack()
        self._loop_delays: dict = {}
        try:
            self._open(resolve)
            problems = scenario_problems(scn, self.loaded, checks)
            if problems:
                raise InputError(problems, self.where)
            self.tb = self._clock()
            self._plan()
        except BaseException:
            self._stack.close()
            raise

    @property
    def where(self) -> str:
        return str(self.scn.source) if self.scn.source else self.scn.name

    def close(self):
        self.closed = True
        self._stack.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _open(self, resolve) -> None:
        """Open every instance's FMU file once; all problems of the files together."""
        self.paths, self.loaded = open_files(self.scn, resolve, self._opener, self._stack, self.where, self._checks)

    def _clock(self) -> TimeBase:
        scn = self.scn
        times = [scn.stop_time, scn.output_interval, scn.analysis_start]
        for inst in scn.instances.values():
            times += [inst.step_size, inst.offset, inst.jitter]
        times += [c.delay for c in scn.connections]
        for ev in scn.events:
            times += [ev.time] + ([ev.duration] if ev.duration else [])
        try:
            return TimeBase(times)
        except ValueError:
            named = [(f"instances.{n}.step_size", i.step_size) for n, i in scn.instances.items()]
            named += [(f"connections[{c.index}].delay", c.delay) for c in scn.connections if c.delay]
            named += [("simulation.output_interval", scn.output_interval), ("simulation.stop_time", scn.stop_time)]
            fine = [f"{k} = {v} s" for k, v in named if v and v.denominator > 10 ** 6]
            raise InputError(f"step sizes cannot be scheduled together: {', '.join(fine) or 'the times given'} need "
                             f"a common clock tick finer than 1e-15 s (ticks of the integer clock); use times whose "
                             f"ratios are simple fractions", self.where) from None

    def _plan(self) -> None:
        scn, tb = self.scn, self.tb
        self.names = list(scn.instances)
        index = {n: i for i, n in enumerate(self.names)}
        inputs = {n: connected_inputs(scn, self.loaded, n) for n in self.names}
        outputs = {n: recorded_outputs(self.loaded[n]) for n in self.names}
        self.not_recorded = unrecorded_outputs(scn, self.loaded)
        self.nodes = []
        for n in self.names:
            inst = scn.instances[n]
            self.nodes.append(Node(n, None, tb.ticks(inst.step_size), tb.ticks(inst.offset), inputs[n], outputs[n],
                                   jitter=tb.ticks(inst.jitter), jitter_seed=inst.jitter_seed))
        self.links = [Link(index[c.src_instance], outputs[c.src_instance].index(c.src.split(".", 1)[1]),
                           index[c.dst_instance], inputs[c.dst_instance].index(c.dst.split(".", 1)[1]),
                           tb.ticks(c.delay)) for c in scn.connections]
        self.gauss_seidel = scn.algorithm == Algorithm.GAUSS_SEIDEL
        order = scn.order or (derive_order(scn) if self.gauss_seidel else self.names)
        self.order_names = order
        self.order = [index[n] for n in order]
        self.init_order = [index[n] for n in (scn.order or derive_order(scn))]   # initial exchange, any algorithm
        self.stop = tb.ticks(scn.stop_time)
        # recorded: every Real, Integer, Enumeration and Boolean output, and every connected input
        self.record = [(f"{n}.{v}", "out", i, p) for i, n in enumerate(self.names) for p, v in enumerate(outputs[n])]
        self.record += [(f"{n}.{v}", "in", i, p) for i, n in enumerate(self.names) for p, v in enumerate(inputs[n])]
        if scn.output_variables:          # only the chosen ones (simulation.output_variables)
            kept = set(selected(scn, [r[0] for r in self.record]))
            self.record = [r for r in self.record if r[0] in kept]
        step = tb.ticks(scn.output_interval)
        self._check_memory(self.stop // step + 1 + (1 if self.stop % step else 0))
        self.record_ticks = list(range(0, self.stop + 1, step))
        if self.record_ticks[-1] != self.stop:
            self.record_ticks.append(self.stop)

    def _check_memory(self, rows: int) -> None:
        """Refuse a run whose recording would not fit (``run_bytes``) in half the memory this
        machine has free, before any of it is made: one line naming the stop time and the
        output interval, not a process the system ends when it runs out."""
        need = run_bytes(rows, len(self.record))
        free = free_memory_bytes()
        if free is not None and need > free / 2:
            scn = self.scn
            raise InputError(f"simulation.stop_time: {float(scn.stop_time):g} s recorded every "
                             f"{float(scn.output_interval):g} s (simulation.output_interval) is {rows:,} rows of "
                             f"{len(self.record)} signals, {need / 2 ** 30:.3g} GiB to hold, more than half the "
                             f"{free / 2 ** 30:.3g} GiB of memory free here: a shorter stop time, a longer output "
                             "interval or fewer signals (simulation.output_variables)", self.where)

    def loop_delay(self, origin: str) -> float | None:
        """Mean delay (s) around the feedback loop through instance ``origin`` on this
        schedule (``loopdelay``); None when no loop returns to it."""
        if origin not in self._loop_delays:
            index = self.names.index(origin) if origin in self.names else None
            self._loop_delays[origin] = None if index is None else loop_delay(
                self.nodes, self.links, index, self.tb.ticks_per_second, self.stop, self.gauss_seidel, self.order)
        return self._loop_delays[origin]

    def events_for(self, name: str, start_values: dict) -> list:
        """[(tick, variable, value)] of an instance, pulses expanded into set and reset."""
        current = dict(start_values)
        raw = []
        for k, ev in enumerate(self.scn.events):
            inst, var = ev.target.split(".", 1)
            if inst == name:
                raw.append((self.tb.ticks(ev.time), k, var, ev.value, ev.duration))
        out = []
        for tick, k, var, value, duration in sorted(raw):
            out.append((tick, 0, k, var, value))
            if duration is not None:
                out.append((tick + self.tb.ticks(duration), 1, k, var, current.get(var)))
            current[var] = value
        return [(tick, var, value) for tick, _, _, var, value in sorted(out, key=lambda e: (e[0], e[1], e[2]))]

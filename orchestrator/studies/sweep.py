"""``pipo-cosim sweep``: a scenario over a grid of overrides, the theory beside every run.

The grid (axes, exact values, fixed overrides for every point) is ``sweep_grid``. Before
the first run, every point's scenario is built and checked against the FMUs (opened once)
with the study's checks, its clock included (``check_spec``): an unschedulable or refused
point is a refusal naming the points, exit 2, not a failed row.

Each run is one row of ``sweep.csv``, appended and flushed as it finishes (``sweep_table``):
the swept values, status (complete, terminated, diverged, failed) and error, damping ratio (decrement),
the modal fit's least-damped mode, stable, peak, loop delay, wall time, and the theory: the
continuous loop's verdict, the delay margin and the least damping at the run's loop delay
(``delay.py``), and the sampled loop's verdict, spectral radius and least damping
(``sampled.py``). A run that fails is a row with its message. Interrupting keeps every
finished row and still writes ``sweep.md`` and the figures for them (``sweep_report``);
rerunning with the same ``--out`` runs only the missing points, and only if it is the same
sweep (``sweep.json``).

Runs execute in worker processes (``--workers``, default one per core: pythonfmu FMUs hold
the interpreter lock, so threads would not help), or on a Dask distributed cluster
(``--scheduler tcp://host:port``; ``sweep_exec``).
"""
from __future__ import annotations

import dataclasses
import os
import re
import types
from pathlib import Path

from ..cosim import interrupts
from ..cosim.errors import COMMAND_LINE, InputError
from ..cosim.fmu_access import variable_unit
from ..cosim.overrides import attribute, scenario_with_overrides
from ..cosim.system import scenario_problems
from ..cosim.units import quantity
from ..pipo.builtin import fmu_dir
from ..pipo.study import CHECKS, opened_files
from .common import open_system, read_document
from .sweep_exec import execute, run_point  # noqa: F401  (run_point: the task a worker runs)
from .sweep_grid import FIXED_KEY, SweepSpec, display, point_key, read_sweep_file, seconds_of
from .sweep_grid import parse_axis, parse_values  # noqa: F401  (the module's API)
from .sweep_report import write_pivot, write_plots
from .sweep_table import DONE, Progress, open_table



def spec_from_options(scenario, file, grids, stop_time=None, fixed=None) -> SweepSpec:
    """A sweep from the command line: a sweep file and/or ``--grid AXIS=VALUES`` items,
    a stop time, fixed overrides for every point; every problem reported together."""
    problems, in_file = [], None
    spec = SweepSpec(scenario or "sdof-paper", [])
    if file:
        try:
            spec = read_sweep_file(file, scenario_given=bool(scenario))
        except InputError as exc:
            in_file = exc
        if scenario:
            spec.scenario = scenario
    for item in grids or []:
        name, sep, values = item.partition("=")
        if not sep:
            problems.append(f"--grid {item!r}: expected AXIS=VALUES")
            continue
        try:
            spec.axes.append(parse_axis(name, values, f"--grid {name}"))
        except InputError as exc:
            problems.extend(exc.problems)
    if stop_time is not None:
        spec.stop_time, spec.stop_origin = stop_time, COMMAND_LINE
    spec.fixed = {k: v for k, v in (fixed or {}).items() if v}
    if not spec.axes and not problems and in_file is None:
        problems.append("no axes: give --grid AXIS=VALUES (repeatable) or --file SWEEP.toml")
    if in_file is None and problems and spec.file_problems:     # the file's own keys, with the command line's
        in_file = InputError([p.split(": ", 1)[1] for p in spec.file_problems], spec.file_problems[0].split(": ")[0])
    if in_file is not None and not problems:          # the sweep file's alone: blamed on it
        raise InputError(in_file.problems, in_file.where or COMMAND_LINE)
    if in_file is not None:
        problems = [f"{in_file.where}: {p}" if in_file.where else p for p in in_file.problems] + problems
    if problems:
        raise InputError(problems, COMMAND_LINE if in_file is None else f"{in_file.where} and the {COMMAND_LINE}")
    return spec


def _axis_label(spec):
    """Overrides from an axis are named by the axis in messages, a sweep file's stop time by
    its file, the others as typed."""
    from ..cosim.overrides import whole_items
    cli_label = whole_items(spec.fixed.get("instance_keys", {}))       # a --jitter item named whole
    axes = {(FIXED_KEY.get(a.kind, a.kind), a.target if a.kind in FIXED_KEY else ""): a for a in spec.axes}

    def label(kind, target, value):
        axis = axes.get((kind, target))
        if axis:
            return f"axis {axis.name} = {display(value)}"
        if kind == "stop_time" and spec.stop_origin != COMMAND_LINE:
            return f"stop_time = {value!r} in {spec.stop_origin}"
        return cli_label(kind, target, value)
    return label


def _units(spec, loaded) -> dict:
    """{axis name: unit} of the parameter axes (``fmu_access.variable_unit``: the FMUs'
    declared units, else their descriptions')."""
    out = {}
    for a in spec.axes:
        if a.kind != "set":
            continue
        inst, var = a.target.split(".", 1)
        v = loaded[inst].variables.get(var) if inst in loaded else None
        unit = variable_unit(loaded[inst], v) if v is not None else ""
        if unit:
            out[a.name] = unit
    return out


def _numeric(spec, converted: list) -> dict:
    """{axis name: {value typed with its unit: its number}} for the table and the figures
    (``SweepSpec.shown``): a parameter's in its FMU's unit ('20 %' is 0.2 where the unit is
    "-"; ``converted`` as ``_one_value_twice`` has it), a time's in s ('500 Hz' of a step
    is 0.002)."""
    out = {}
    for axis, seen in zip(spec.axes, converted):
        number = {typed: value for value, typed_values in seen.items() for typed in typed_values
                  if isinstance(typed, str)}          # a plain number is shown as given
        if axis.is_time:
            number = {v: float(t) for v in axis.values if isinstance(v, str)
                      and (t := seconds_of(v, axis.kind == "step")) is not None}
        if number:
            out[axis.name] = number
    return out



def _one_value_twice(spec, converted: list, units: dict) -> list:
    """Problems of a parameter axis given one value in two ways ('10 %' and 0.1 where the
    unit is "-"; '5 mm' and 0.005 in m): ``converted``, per axis, {value in the FMU's unit:
    the values as typed}."""
    out, names = [], [a.name for a in spec.axes]
    for axis, seen in zip(spec.axes, converted):
        if names.count(axis.name) > 1:      # an axis given twice (said so): one point's value sets both
            continue
        for value, typed in seen.items():
            if len(typed) > 1:
                unit = units.get(axis.name, "")
                shown = [repr(t) if isinstance(t, str) else display(t) for t in typed]
                out.append(f"axis {axis.name}: {' and '.join(shown)} are one value "
                           f"({value:g}{'' if unit in ('', '-') else ' ' + unit}): each point would run twice")
    return out


def _shared_once(per_point: list) -> list:
    """The points' problems, each named by its point; one that every point has (an axis
    misspelt: the same but for the axis's value) once, for every point."""
    def bare(problem: str) -> str:          # "axis X = v: words" -> "axis X: words" (v may hold a colon)
        return re.sub(r"^(axis \S+) = .*?: ", r"\1: ", problem)
    sets = [{bare(p) for p in found} for _, found in per_point]
    common = set.intersection(*sets) if len(sets) > 1 else set()
    out = [f"every point ({len(per_point)}): {p}" for p in dict.fromkeys(bare(q) for q in per_point[0][1])
           if p in common]
    shared: dict = {}                   # a problem -> the points that have it, in order
    for i, (where, found) in enumerate(per_point):
        for p in found:
            if bare(p) not in common:
                shared.setdefault(p, []).append(i)
    for p, points in shared.items():    # one that several points share (one axis's value): once, with them
        out.append(f"{per_point[points[0]][0]}: {p}" if len(points) == 1 else
                   f"points {_ranges([k + 1 for k in points])} of {len(per_point)}: {p}")
    return out


def _ranges(numbers: list) -> str:
    """1, 2, 3, 5 -> "1-3, 5"."""
    runs, start = [], numbers[0]
    for prev, k in zip(numbers, numbers[1:] + [None]):
        if k is None or k != prev + 1:
            runs.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = k
    return ", ".join(runs)


def check_spec(spec: SweepSpec, strict_times: bool = False) -> tuple:
    """Every point's scenario built and checked, against the FMUs opened once, with the
    study's checks and its clock; all problems reported at once, each naming its point. A
    fixed override that an axis also sets is said as such (``SweepSpec.clashes``) and left
    out of the checks, so that a misspelt name they share is said once, by the axis. Where
    the file with the fixed overrides cannot be planned, the points are checked on the FMU
    files alone (``_beside_the_file``); a file that cannot be read to its instances has its
    own problems said, not the axes'. Blamed on the file, the command line and the sweep
    file, as each has problems (``_blame``). Returns (warnings, each once; units of the
    parameter axes; the values of the parameter axes typed with a unit, as numbers:
    ``_numeric``)."""
    clashes = spec.clashes()
    size = spec.size_problem()
    if size:            # before a point is made: a grid of 1e9 points is minutes and gigabytes to check
        origins = sorted({a.origin for a in spec.axes})
        raise InputError(size, " and ".join(origins))
    try:
        doc, name, source = read_document(spec.scenario)
    except InputError as exc:       # a sweep file's own problems said with the scenario's
        if not spec.file_problems:
            raise
        theirs = [f"{exc.where}: {p}" if exc.where else p for p in exc.problems]
        raise _refusal(list(spec.file_problems) + theirs, _blame(spec, exc.where, list(spec.file_problems) + theirs,
                                                                 [])) from None
    spec = spec.without_clashes()
    try:        # the file and the fixed overrides, before any axis
        base = scenario_with_overrides(doc, name, source, strict_times, label=_axis_label(spec),
                                       **spec.base_overrides())
    except InputError as exc:
        raise _refusal(clashes + exc.problems, _blame(spec, source, clashes + exc.problems, [])) from None
    try:
        system = open_system(base, build=True)
    except InputError as exc:
        own, per_point, warnings, units = _beside_the_file(spec, doc, name, source, strict_times, base, exc.problems)
        numeric = {}
    else:
        with system:
            per_point, warnings, converted = _point_problems(spec, doc, name, source, strict_times, system.loaded)
            units = _units(spec, system.loaded)
        own = _one_value_twice(spec, converted, units)
        numeric = _numeric(spec, converted)
    points = _shared_once(per_point) if per_point else []
    if clashes or own or points:
        raise _refusal(clashes + own + points, _blame(spec, source, clashes + own, points))
    return list(dict.fromkeys(base.warnings + warnings)), units, numeric


def _point_problems(spec, doc, name, source, strict_times, loaded: dict) -> tuple:
    """([(point's label, its problems)], warnings, per axis {a parameter's value in its
    FMU's unit: the values as typed}) of every point on the opened FMU files ``loaded``
    ({instance: LoadedFmu}); the warnings those of every point, each once."""
    from ..pipo.theory import model_warnings
    warnings, label = {}, _axis_label(spec)
    points = spec.points()
    per_point, converted = [], [{} for _ in spec.axes]
    for i, values in enumerate(points, start=1):
        interrupts.check()          # the checks of a large grid take seconds: a stop is heard between points
        try:
            scn = scenario_with_overrides(doc, name, source, strict_times, label=label, **spec.overrides_for(values))
            found = attribute(scenario_problems(scn, loaded, CHECKS), scn.origins)
            warnings.update(dict.fromkeys(scn.warnings))
            if not found:       # the linear analysis' own (an actuator it takes as ideal, a gain outside 0 < g < 1)
                warnings.update(dict.fromkeys(model_warnings(types.SimpleNamespace(scn=scn, loaded=loaded))))
            _note_converted(spec, values, scn, converted)
        except InputError as exc:
            found = exc.problems
        where = ", ".join(f"{a.name} = {display(v)}" for a, v in zip(spec.axes, values))
        per_point.append((f"point {i} of {len(points)} ({where})", found))
    return per_point, list(warnings), converted


def _note_converted(spec, values, scn, converted: list) -> None:
    """Each parameter axis's value at this point, a number or typed with its unit ('20 %',
    '4 kN/m'), in its FMU's unit as the unit check left it, noted against the value as
    typed; other text, which a study's check reads ('mode:1', whose number is the point's),
    is not."""
    for axis, value, seen in zip(spec.axes, values, converted):
        plain = isinstance(value, (int, float)) and not isinstance(value, bool)
        if axis.kind != "set" or not (plain or _with_unit(value)):
            continue
        inst, _, var = axis.target.partition(".")
        got = scn.instances[inst].parameters.get(var) if inst in scn.instances else None
        if isinstance(got, (int, float)) and not isinstance(got, bool):
            typed = seen.setdefault(float(got), [])
            if value not in typed:
                typed.append(value)


def _with_unit(value) -> bool:
    try:
        q = quantity(value) if isinstance(value, str) else None
    except ValueError:
        return False
    return q is not None and bool(q[1])


def _beside_the_file(spec, doc, name, source, strict_times, base, known: list) -> tuple:
    """(the base's problems that every point has, said once; the points' problems beyond
    them; warnings; units) of a sweep whose base (the file with the fixed overrides) cannot
    be planned, its problems ``known``: each point checked on the FMU files alone. A base
    problem that an axis takes away at some point (a step size each point sets) is said
    only for the points that have it. The base's problems as they are where its files
    cannot be opened, or where it fails only in its planning (its clock, its memory)."""
    try:
        with opened_files(base) as loaded:
            checked = attribute(scenario_problems(base, loaded, CHECKS), base.origins)
            per_point, warnings, _ = _point_problems(spec, doc, name, source, strict_times, loaded)
            units = _units(spec, loaded)
    except InputError:
        return known, [], [], {}
    if not checked or not per_point:
        return known, per_point, warnings, units
    everywhere = set.intersection(*({_unnoted(p) for p in found} for _, found in per_point))
    own = [p for p in checked if _unnoted(p) in everywhere]
    said = {_unnoted(p) for p in own}
    return own, [(where, [p for p in found if _unnoted(p) not in said]) for where, found in per_point], \
        warnings, units


def _unnoted(problem: str) -> str:
    """A problem without the note of the overrides it names ("... (g1 set by axis ...)"):
    the same problem at every point, whatever each point's overrides are."""
    return re.sub(r" \([^()]* set by [^()]*\)$", "", problem)


def _refusal(problems: list, where: str) -> InputError:
    """The sweep's problems blamed on ``where``; a sweep file's own problems and its stop
    time, named by the file among others, are not named by it again where the file alone
    is blamed."""
    said = f" in {where}: "
    problems = [p.replace(said, ": ", 1) if p.startswith("stop_time = ") else p for p in problems]
    return InputError([p[len(where) + 2:] if p.startswith(f"{where}: ") else p for p in problems], where)


def _blame(spec, source, own: list, points: list) -> str:
    """Whose the problems are: the scenario file (its own), the command line (its options,
    its axes, a clash), a sweep file (its axes, its stop time), as many as have some;
    "sweep" where none is told apart."""
    axes = {a.name: a.origin for a in spec.axes}
    files = {o for o in list(axes.values()) + [spec.stop_origin] if o != COMMAND_LINE}
    whose = []
    for p in own:
        m = re.match(r"stop_time = .* in (.+?): ", p) or next(
            (re.match(rf"({re.escape(f)}): ", p) for f in files if p.startswith(f"{f}: ")), None)
        axis = re.match(r"axis (\S+): ", p)
        whose.append(m.group(1) if m else axes.get(axis.group(1), COMMAND_LINE) if axis else
                     COMMAND_LINE if p.startswith(("--", "axis ")) else str(source))
    for p in points:
        named = [origin for axis, origin in axes.items() if f"axis {axis}" in p]
        whose += named or [str(source)]
    shown = [f"the {p}" if i and p == COMMAND_LINE else p for i, p in enumerate(dict.fromkeys(whose))]
    if not shown:
        return "sweep"
    return shown[0] if len(shown) == 1 else ", ".join(shown[:-1]) + " and " + shown[-1]


def run_sweep(spec: SweepSpec, out: Path, workers: int | None = None, scheduler: str | None = None,
              log=print, on_row=None, strict_times: bool = False, force_new: bool = False, warn=None,
              tune: bool = False) -> list:
    """Run every grid point not yet in ``out/sweep.csv``; returns the table's rows.
    ``warn(text)``: where the warnings go (default: ``log``). On an interrupt, sweep.md and
    the figures are written for the rows finished before KeyboardInterrupt goes on.
    ``tune``: then retune every point (``sweep_tune``: retune.csv, retune.png)."""
    from components.build import ensure_built
    from .sweep_exec import check_scheduler
    out = Path(out)
    if scheduler:
        check_scheduler(scheduler)
    warnings, units, numbers = check_spec(spec, strict_times)
    spec = dataclasses.replace(spec, numbers=numbers)        # '20 %' tabled and drawn as 0.2, run as typed
    for w in warnings:
        (warn or log or (lambda _: None))(f"warning: {w}")
    out.mkdir(parents=True, exist_ok=True)
    fmus = fmu_dir()
    ensure_built(fmus)
    points = spec.points()
    table = open_table(out, spec, read_document(spec.scenario)[0], len(points), force_new, log)
    todo = [(point_key(spec.axes, v), v) for v in points]
    todo = [(key, values) for key, values in todo if key not in table.done]
    workers = workers or os.cpu_count() or 1
    if log:
        runs = (f"{len(todo)} to run" + (f" on {scheduler}" if scheduler else f" with {workers} worker(s)")
                if todo else "none to run: its tables and figures are written again")
        log(f"sweep of {spec.scenario}: {len(points)} point{'s' if len(points) != 1 else ''}, "
            f"{len(points) - len(todo)} already in {out / 'sweep.csv'}, {runs}")
    progress = Progress(len(todo), len(points) - len(todo))

    def finish(key, values, row):
        if row.get("status") not in DONE:
            return
        table.append(row, {a.column: spec.shown(a, v) for a, v in zip(spec.axes, values)})
        progress.update(row)
        if on_row:
            on_row(row)

    jobs = [(key, values, spec.overrides_for(values)) for key, values in todo]
    try:
        execute(spec.scenario, jobs, workers, scheduler, fmus, finish)
    except KeyboardInterrupt:
        with interrupts.held():
            _report(out, spec, table.rows(), units, warnings)
        raise
    rows = table.rows()
    _report(out, spec, rows, units, warnings)
    if tune:
        from .sweep_tune import retune
        retune(spec, out, rows, 1 if scheduler else workers, fmus, log)
    return rows


def _report(out: Path, spec, rows: list, units: dict, warnings=()) -> None:
    write_plots(out, spec, rows, units)
    write_pivot(out, spec, rows, warnings)

"""Command line: ``pipo-cosim {build,list,show,analyze,run,paper,export-ssp,crosscheck,bench,sweep,test}``.
Each subcommand registers itself and dispatches through ``set_defaults``; the work is done
in the layers (``api``, ``studies``, ``interop``). Exit codes: 0 success (also a run that an
FMU ended by requesting termination), 2 bad input, 1 simulation failure, 130 interrupted;
errors are one line (``--verbose`` adds details)."""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import errno
import functools
import math
import os
import textwrap
import sys
import time
import traceback
from pathlib import Path

from .cosim.errors import COMMAND_LINE, InputError, PipoError
from .cosim.results import RECORD


def _key_values(items, option, problems: list) -> dict:
    """{KEY: VALUE} of an option's KEY=VALUE items; (item as typed, problem) of the others
    appended to ``problems``."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            problems.append((f"{option} {item}", "expected KEY=VALUE"))
            continue
        if key.strip() in out and out[key.strip()] != value.strip():
            problems.append((f"{option} {key.strip()}", f"given twice ({out[key.strip()]}, {value.strip()}): give "
                             "it once"))
        out[key.strip()] = value.strip()
    return out


def _overrides(args, problems: list | None = None) -> dict:
    """The scenario overrides of a command's options; the problems of items that are not
    KEY=VALUE appended to ``problems`` (raised at once without it)."""
    own: list = []
    out = dict(set=_key_values(args.set, "--set", own), steps=_key_values(args.step, "--step", own),
               delays=_key_values(args.delay, "--delay", own), stop_time=args.stop_time,
               algorithm=getattr(args, "algorithm", None), instance_keys=_jitter(args, own),
               output_interval=getattr(args, "output_interval", None),
               output_variables=getattr(args, "output_variables", None),
               analysis_start=getattr(args, "analysis_start", None))
    if problems is None and own:
        raise InputError([f"{label}: {problem}" for label, problem in own], COMMAND_LINE)
    if problems is not None:
        problems.extend(own)
    return out


def _load(args):
    """The scenario with the command's overrides; the problems of the command's own options
    (``_option_problems``) go with the scenario's, said together when its system is opened
    (or at once, with the file's, when the file cannot be opened at all)."""
    from .api import load_scenario
    from .cosim.overrides import whole_items
    own = _option_problems(args)
    overrides = _overrides(args, own)
    try:
        scn = load_scenario(args.scenario, strict_times=args.strict_times,
                            label=whole_items(overrides["instance_keys"]), **overrides)
    except InputError as exc:
        own += _unread_option_problems(args, exc)
        if not own:
            raise
        from .cosim.overrides import with_command_line
        raise InputError([f"{label}: {problem}" for label, problem in own] + exc.problems,
                         with_command_line(exc.where)) from None
    for label, problem in own:
        scn.origins[label] = label            # the command line's, not the file's
        scn.deferred_problems.append(f"{label}: {problem}")
    return scn


def _opened(scn, said=None, **kwargs):
    """``api.System(scn, **kwargs)``, then the scenario's warnings printed: a refusal comes
    alone, without warnings about a file it does not run. ``said``: a set of the warnings
    already printed, for a command that opens more than one system of the file."""
    from .api import System
    system = System(scn, **kwargs)
    said = set() if said is None else said
    for w in scn.warnings:
        if w not in said:
            said.add(w)
            print(f"warning: {w}", file=sys.stderr)
    return system


def _option_problems(args) -> list:
    """(option as typed, problem) of the options a scenario does not check: a value not
    among an option's choices."""
    from .cosim.scenario import closest
    own = []
    record = getattr(args, "record", None)
    if record is not None and record not in RECORD:
        kinds = ", ".join(f"'{k}'" for k in RECORD)
        own.append((f"--record {record}", f"{record!r} is not one of {kinds}{closest(record, RECORD)}"))
    if getattr(args, "warn_damping", None) is not None and _damping_threshold(args) is None:
        own.append((f"--warn-damping {args.warn_damping}", "expected a damping ratio from 0 to 1: 0.05 or '5 %'"))
    if args.command == "tune":
        limits: list = []
        _tune_limits(args, limits)
        own += [tuple(p.split(": ", 1)) for p in limits]
        if own:         # said with these, as far as they can be without the loop (alone: all of them, with it)
            from .pipo.tune import parse_bounds
            try:
                parse_bounds(args.bound)
            except InputError as exc:
                own += [tuple(p.split(": ", 1)) for p in exc.problems]
    if getattr(args, "no_plot", False) and getattr(args, "plot", None):
        own.append((f"--plot {' '.join(args.plot)}", "with --no-plot no plot is drawn: leave out one of the two"))
    return own + _output_problems(args)


# where each command that reads a scenario writes: (argument, as named, a folder or a file)
OUTPUTS = {"run": (("out", "--out", True), ("save_golden", "--save-golden", False)),
           "frequency": (("out", "--out", True),), "tune": (("write", "--write", False),),
           "export-ssp": (("out", "OUT.ssp", False),), "crosscheck": (("out", "--out", True),)}


def _output_problems(args) -> list:
    """(option as typed, problem) of each place the command would write that cannot be
    written (``writable``): said with the scenario's problems, before any work."""
    own = []
    for attr, label, folder in OUTPUTS.get(args.command, ()):
        path = getattr(args, attr, None)
        if path:
            try:
                writable(path, label, folder=folder, dry=True)
            except InputError as exc:
                own.append(tuple(exc.problems[0].split(": ", 1)))
    return own


def _damping_threshold(args) -> float | None:
    """``--warn-damping`` as a ratio (a number or a percentage), None unless from 0 to 1."""
    from .cosim.units import in_unit
    zeta = in_unit(args.warn_damping, "-")
    return zeta if zeta is not None and 0.0 <= zeta <= 1.0 else None


def _unread_option_problems(args, exc) -> list:
    """An --algorithm not among the algorithms, where the file could not be read to check
    it with (its problems name no override of it)."""
    from .cosim.scenario import algorithm_problem
    algorithm = getattr(args, "algorithm", None)
    refused = algorithm_problem(algorithm) if algorithm is not None else None
    label = f"--algorithm {algorithm}"
    if refused and not any(p.startswith(label) for p in exc.problems):
        return [(label, refused)]
    return []


def _jitter(args, problems: list) -> dict:
    out = {}
    for inst, value in _key_values(getattr(args, "jitter", None), "--jitter", problems).items():
        seconds, _, seed = value.partition(":")
        out[inst] = {"jitter": seconds}
        if seed:
            out[inst]["jitter_seed"] = seed
    return out


def _fmt_time(seconds) -> str:
    """A time in ms, or in s from 10 s on (where ms would need an exponent)."""
    value = float(seconds)
    ms = f"{value * 1e3:.4g}"
    return f"{value:.6g} s" if "e" in ms or abs(value) >= 10.0 else f"{ms} ms"


def describe(system) -> str:
    """The system as `show` and `run` print it."""
    from .cosim.info import parameter_lines
    from .cosim.loopdelay import loop_delay
    from .pipo.roles import loop_delay_of
    scn = system.scn
    lines = [f"scenario {scn.name}" + (f"  ({scn.source})" if scn.source else ""),
             f"  stop time {float(scn.stop_time):g} s, output every {_fmt_time(scn.output_interval)}, "
             f"algorithm {scn.algorithm.value}, order {' -> '.join(system.order_names)}",
             f"  clock: {system.tb.ticks_per_second} ticks per second", "instances:"]
    for name, inst in scn.instances.items():
        rate = 1 / inst.step_size
        archive = str(scn.source or "").lower().endswith((".ssp", ".ssd"))
        shown = Path(inst.fmu).name if archive else inst.fmu      # an archive's: its name, not where it was unpacked
        lines.append(f"  {name:<12} {shown:<16} step {_fmt_time(inst.step_size)} ({float(rate):g} Hz, "
                     f"exactly {inst.step_size} s)" + (f", offset {_fmt_time(inst.offset)}" if inst.offset else "")
                     + (f", jitter +-{_fmt_time(inst.jitter)} (seed {inst.jitter_seed}, in clock ticks)" if inst.jitter else ""))
        lines += [f"      {line}" for line in parameter_lines(system.loaded[name], inst.parameters)]
    if any(inst.parameters for inst in scn.instances.values()):
        lines.append("  (parameters in use; * = set by the scenario, the others are the FMU's start values)")
    for key, (text, value, plant) in getattr(scn, "resolved_targets", {}).items():
        lines.append(f"  {key} = {text!r} -> {value:.6g} rad/s ({value / 6.283185307179586:.6g} Hz), "
                     f"natural frequency of '{plant}'")
    lines.append("connections:")
    for c in scn.connections:
        lines.append(f"  {c.src:<22} -> {c.dst:<22} delay {_fmt_time(c.delay)}")
    for ev in scn.events:
        pulse = f" for {float(ev.duration):g} s" if ev.duration is not None else ""
        lines.append(f"  event at {float(ev.time):g} s: {ev.target} = {ev.value}{pulse}")
    effective = loop_delay_of(system)
    if effective is None:
        if scn.analysis_signal:
            lines.append("loop delay: no feedback loop through the analysis signal's instance")
    else:
        origin = system.names.index(scn.analysis_signal.split(".", 1)[0])
        links0 = [type(ln)(ln.src, ln.src_pos, ln.dst, ln.dst_pos, 0) for ln in system.links]
        base = loop_delay(system.nodes, links0, origin, system.tb.ticks_per_second, system.stop,
                          system.gauss_seidel, system.order) or 0.0
        latency = effective - base          # the connections' delays as the schedule applies them
        latency = 0.0 if abs(latency) < 1e-12 else latency      # a difference of two float sums
        lines.append(f"loop delay: {_fmt_time(effective)} effective = configured latency {_fmt_time(latency)} + "
                     f"sampling and master {_fmt_time(base)}" + _on_steps(scn, system, latency))
    return "\n".join(lines)


def _on_steps(scn, system, latency: float) -> str:
    """Where the delays typed on the loop's connections (between its plant, controller and
    actuator) differ from the latency the schedule applies (a delay is taken up at the
    receiver's next step): " (as typed: 10.3 ms, applied at the receivers' steps)"; "" where
    they agree, or where no loop connection has a delay."""
    from .pipo.roles import find_roles
    roles = find_roles(scn, system.loaded)
    loop = {roles.plant, roles.controller, roles.actuator} - {None}
    typed = [float(c.delay) for c in scn.connections if c.delay and c.src_instance in loop and c.dst_instance in loop]
    if not typed or any(abs(latency - d) <= 1e-12 for d in typed) or abs(latency - sum(typed)) <= 1e-12:
        return ""
    return f" (as typed: {' + '.join(_fmt_time(d) for d in typed)}, applied at the receivers' steps)"


def writable(path, option: str, folder: bool = True, dry: bool = False) -> Path:
    """``path`` as a Path, once its folder (``path`` itself, or, ``folder`` false, the folder
    of the file ``path``) is known to be one that can be made and written: made, a file
    made and removed in it. Checked before any work, so that a folder that cannot be written
    is one line naming ``option`` (exit 2), not a fault after a run. The folders made are
    removed again for an output folder (the command makes it when it writes), where the
    check fails, and for a ``dry`` check (the input's, before it is known to run); a file's
    folder stays otherwise (its writer expects it)."""
    path = Path(path)
    if not folder and path.is_dir():
        raise InputError(f"{option} {path}: is a folder: give a file's name ({path / 'NAME'})", COMMAND_LINE)
    target = path if folder else path.parent
    made = [p for p in [target, *target.parents] if not p.exists()]
    blocking = next((p for p in [target, *target.parents] if p.exists() and not p.is_dir()), None)
    if blocking is not None:      # a file where a folder must be: say which
        raise InputError(f"{option} {path}: cannot write there ({blocking} is a file, not a folder)", COMMAND_LINE)
    try:
        target.mkdir(parents=True, exist_ok=True)
        if not target.is_dir():
            raise NotADirectoryError(f"{target} is not a folder")
        import tempfile
        fd, probe = tempfile.mkstemp(dir=target, prefix=".pipo-cosim-probe-")    # what the writes will do
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        _remove_folders(made)
        reason = exc.strerror or str(exc)
        if exc.strerror and exc.filename and ".pipo-cosim-probe-" not in str(exc.filename):
            reason = f"{exc.strerror}: {exc.filename}"
        raise InputError(f"{option} {path}: cannot write there ({reason})", COMMAND_LINE) from None
    if folder or dry:             # an output folder is made again by the command's first write
        _remove_folders(made)
    return path


def _remove_folders(made: list) -> None:
    """The empty folders ``writable`` made, deepest first."""
    for p in made:
        with contextlib.suppress(OSError):
            p.rmdir()


def _workers(text: str) -> int:
    """--workers: a whole number of worker processes, at least one."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} worker processes: at least 1 (leave it out for one per core)")
    return n


def cmd_build(args) -> int:
    from components.build import MAX_DOFS, build_fmus
    from .pipo.builtin import fmu_dir
    bad = [n for n in args.dofs if not 1 <= n <= MAX_DOFS]
    if bad:             # bad input, exit 2 (the builder's own check is for callers of build_fmus)
        raise InputError(f"--dofs {' '.join(map(str, bad))}: a plant has 1 to {MAX_DOFS} degrees of freedom")
    out = writable(args.out, "--out") if args.out else fmu_dir()
    build_fmus(out, dofs=tuple(args.dofs), log=print)
    return 0


def cmd_list(args) -> int:
    from .cosim.scenario import read_scenario_file
    from .pipo.builtin import builtin_names, scenario_source
    names = builtin_names()
    for name in names:                    # TOML files: no FMU, numpy or SSP reader needed
        doc = read_scenario_file(scenario_source(name))
        first = " ".join(str(doc.get("description", "")).split())
        print(f"{name:<{max(map(len, names))}}  {textwrap.shorten(first, 100, placeholder=' ...')}")
    return 0


def cmd_info(args) -> int:
    """``info FMU_OR_NAME``: a built FMU by model name or any .fmu file (``cosim.info``)."""
    from .cosim.fmu_access import open_fmu
    from .cosim.info import describe_fmu
    from .pipo.builtin import builtin_names, fmu_resolver
    spec = str(args.fmu)
    if spec in builtin_names() or Path(spec).suffix.lower() in (".toml", ".ssp", ".ssd"):
        raise InputError(f"{spec!r} is a scenario, not an FMU: `pipo-cosim show {spec}` prints its system, "
                         "`info` takes an FMU (a built one by model name, or a .fmu file)")
    path = fmu_resolver(build=True, log=print)(spec, Path.cwd())
    loaded = open_fmu(path, spec)
    try:
        print(describe_fmu(loaded))
    finally:
        loaded.close()
    return 0


def cmd_show(args) -> int:
    with _opened(_load(args), log=print) as system:
        print(describe(system))
    return 0


def cmd_analyze(args) -> int:
    import json
    from .pipo.theory import analyze_system, format_report, model_warnings
    with _opened(_load(args), log=None if args.json else print) as system:
        _warn(model_warnings(system))
        report = analyze_system(system)
        if report is None:
            raise InputError("analyze needs a Plant{n}DOF and a PIPOController instance", system.scn.name)
        if args.json:
            from .cosim.results import strict_json
            print(json.dumps(strict_json(report), indent=2, allow_nan=False))
        else:
            print(describe(system))
            print(format_report(report))
    return 1 if (args.check and not report["stable"]) else 0


MAX_COSIM_POINTS = 1000       # frequency --cosim: co-simulated points, each a run of many periods


def cmd_frequency(args) -> int:
    from .pipo.frequency import frequency_command
    from .pipo.verdict import format_verdict
    if args.cosim is not None and not 1 <= args.cosim <= MAX_COSIM_POINTS:
        raise InputError(f"--cosim {args.cosim}: needs at least one point" if args.cosim < 1 else
                         f"--cosim {args.cosim}: at most {MAX_COSIM_POINTS} points (each is a co-simulation of "
                         "its own)")
    alone = [name for name, given in (("--no-chirp", args.no_chirp), ("--workers", args.workers is not None)) if given]
    if alone and args.cosim is None:
        raise InputError(f"{' and '.join(alone)}: only with --cosim N (the co-simulated points)")
    scn = _load(args)          # --out's problems among the scenario's (``_output_problems``)
    with _opened(scn, log=print) as system:
        out = writable(args.out or Path("runs") / f"frequency-{scn.name}-{_dt.datetime.now():%Y%m%d-%H%M%S}", "--out")
        from .cosim.results import remove_stale
        from .studies.transmissibility import MEASURED_FILES
        coming = () if args.cosim is None else MEASURED_FILES[:1] if args.no_chirp else MEASURED_FILES
        removed = remove_stale(out, MEASURED_FILES, coming)     # an earlier --cosim's: first, so none outlives a stop
        from .cosim.helper import Helper
        from .pipo.theory import model_warnings
        _warn(model_warnings(system))
        helper = Helper.start() if _process_command else None     # figures drawn on the second core
        try:
            report, written = frequency_command(system, out, helper)
        finally:
            if helper is not None:
                helper.close()
                for part in out.glob("*.part"):      # a figure the helper was writing when stopped
                    part.unlink(missing_ok=True)
        if report is not None and args.cosim is not None:     # co-simulated points on the transmissibility plot
            from .studies.transmissibility import add_measured
            written += [n for n in add_measured(out, system, args.cosim, workers=args.workers, chirp=not args.no_chirp)
                        if n not in written]
    if report is None:
        raise InputError("frequency needs a Plant{n}DOF and a PIPOController with a non-zero gain", scn.name)
    for line in format_verdict(report):
        print(line)
    print(f"written        {out}/{', '.join(written)}")
    if removed:
        print(f"removed        {', '.join(removed)} (an earlier --cosim's, not of this run)")
    return 0


def cmd_tune(args) -> int:
    """Exit 0: the constraints met (and the co-simulation agreeing, where it ran); 1: not;
    130: stopped, after printing (and writing, with --write) the best design so far."""
    from .pipo.tune import Constraints
    from .pipo.tune_scenario import tune_command
    scn = _load(args)          # its limits' problems among the scenario's (``_option_problems``)
    with _opened(scn, log=print) as system:
        from .pipo.theory import model_warnings
        _warn(model_warnings(system) + _bare_limits(args))
        constraints = Constraints(*_tune_limits(args), omega=args.tune_omega)
        lines, written, outcome = tune_command(system, constraints, writable(args.write, "--write", folder=False)
                                               if args.write else None, not args.no_confirm, args.bound)
    if lines is None:
        raise InputError("tune needs a Plant{n}DOF and a PIPOController with a non-zero gain", scn.name)
    for line in lines:
        print(line)
    if written:
        print(f"written        {written}  (run it: pipo-cosim run {written})")
    if outcome == "stopped":
        print("tune: stopped" + (f"; {written} is written" if written else ""), file=sys.stderr)
        return 130
    return 0 if outcome == "met" else 1


def _tune_limits(args, problems: list | None = None) -> tuple:
    """(gain margin factor, delay margin s, stroke m or None) of ``tune``'s options; the
    problems of those that are wrong appended to ``problems`` ("option as typed: problem"),
    else raised at once, in one InputError."""
    from .cosim.timebase import read_time
    from .cosim.units import in_unit
    own, factor, delay, stroke = [], None, None, None
    try:
        factor = float(args.min_gain_margin)
        if not factor >= 1.0 or not math.isfinite(factor):
            raise ValueError
    except ValueError:
        own.append(f"--min-gain-margin {args.min_gain_margin}: expected a factor of at least 1 (2: the gains "
                        "may be doubled and halved)")
    try:
        delay = float(read_time(args.min_delay_margin, f"--min-delay-margin {args.min_delay_margin}", period=False).value)
        if delay < 0:
            own.append(f"--min-delay-margin {args.min_delay_margin}: must be >= 0 s")
    except ValueError as exc:
        own.append(str(exc))
    if args.max_stroke is not None:
        stroke = in_unit(args.max_stroke, "m")      # '5 mm', '0.005' (m)
        if stroke is None or not stroke > 0:
            own.append(f"--max-stroke {args.max_stroke}: expected a length above 0, in m or with its unit "
                            "('5 mm', '0.005 m')")
    if problems is not None:
        problems.extend(own)
    elif own:
        raise InputError(own, COMMAND_LINE)
    return factor, delay, stroke


# tune's limits as bare numbers past which a unit was likely meant: (option, limit, SI unit, the unit meant)
BARE_LIMITS = (("min_delay_margin", 1.0, "s", "ms"), ("max_stroke", 1.0, "m", "mm"))


def _bare_limits(args) -> list:
    """Warnings for a limit of ``tune`` given as a bare number that its SI unit makes
    implausible for a vibration isolator (a delay margin of 20 s, a stroke of 5 m): the
    number is taken as given, and the warning says how to give the unit meant."""
    out = []
    for attr, limit, unit, meant in BARE_LIMITS:
        text = getattr(args, attr, None)
        try:
            number = float(text) if text is not None else None
        except ValueError:        # typed with its unit, or wrong: said by _tune_limits
            continue
        if number is not None and number >= limit:
            option = "--" + attr.replace("_", "-")
            out.append(f"{option} {text}: a bare number is in {unit}, so this is {number:g} {unit}; "
                       f"for {meant} give '{text} {meant}'")
    return out


def _warn(lines) -> None:
    for w in lines:
        print(f"warning: {w}", file=sys.stderr)


def _warn_of_theory(warn_damping: float, bar, report) -> None:
    """The verdict's warnings of the run's linear analysis ``report`` (``run --isolate``: as
    soon as the parent has it, while the child starts)."""
    from .pipo.theory import verdict_warnings
    lines = verdict_warnings(report, warn_damping)
    if lines and bar is not None:
        bar.clear()
    _warn(lines)


class _VerdictWarning:
    """The verdict's warnings, printed once the theory is in: as soon as the helper process
    has it (``poll``, between steps), else when the loop is over (``flush``)."""

    def __init__(self, ahead, warn_damping: float, bar=None):
        self.ahead, self.warn_damping, self.bar, self.done = ahead, warn_damping, bar, False

    def __call__(self, fraction) -> None:
        if self.bar is not None:
            self.bar(fraction)
        if not self.done and self.ahead.theory_ready():
            self.flush()

    def flush(self) -> None:
        if self.done:
            return
        from .pipo.theory import verdict_warnings
        lines = verdict_warnings(self.ahead.theory(), self.warn_damping)
        self.done = True
        if lines and self.bar is not None:
            self.bar.clear()
        _warn(lines)


class _Progress:
    def __init__(self):
        self.last = -1

    def __call__(self, fraction):
        pct = int(fraction * 100)
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r[{bar:<25}] {pct:3d}%")
            sys.stderr.flush()

    def close(self):
        if self.last >= 0:
            sys.stderr.write("\r" + " " * 40 + "\r")

    def clear(self):
        """Clear the bar for a line of text; the next call draws it again."""
        self.close()
        self.last = -1


def cmd_run(args) -> int:
    """``run``, its time split into phases (``cosim.timing``) for summary.json and the last line."""
    from . import STARTED
    from .cosim.timing import Phases
    # the package's own loading counts only for a command the process was started for (the
    # console script passes no argv); a later call in a long-lived process starts now
    started = STARTED if _process_command else time.perf_counter()
    phases = Phases(started)
    phases.add("import", time.perf_counter() - started)
    with phases.active():
        return _run(args, phases)


def _run(args, phases) -> int:
    with phases.phase("import"):
        from .api import simulate, write_all
        from .cosim.helper import Helper
    with phases.phase("setup"):
        scn = _load(args)
        plot = () if not args.plot or args.no_plot else (functools.partial(_plot_problems, args.plot),)
        scn.origins.update({f"--plot {p}": f"--plot {p}" for p in args.plot or ()})      # the command line's
        system = _opened(scn, log=print, checks=plot)      # opened once: described, analysed and run
    helper = None
    try:
        with phases.phase("setup"):
            print(describe(system))
            # the helper process, forked before any FMU is instantiated: the theory and the
            # references while the loop runs (not under --isolate, whose run is in a process of
            # its own), then the plot while the modal fit is made and the files are written
            if _process_command:
                helper = Helper.start(shared=(system,))
        return _run_on(args, phases, scn, system, simulate, write_all, helper)
    finally:
        if helper is not None:
            helper.close()
        with phases.phase("setup"):
            system.close()


def _plot_problems(patterns, scn, loaded) -> list:
    """``--plot`` patterns that match no signal the run records (a system check: said with
    every other problem); one that matches only signals ``output_variables`` leaves out
    says so."""
    from .cosim.scenario import closest, match_signals
    from .cosim.system import recordable_signals, recorded_signals
    recorded = recorded_signals(scn, loaded)
    _, unmatched = match_signals(recorded, patterns)
    out = []
    for p in unmatched:
        left_out, _ = match_signals([s for s in recordable_signals(scn, loaded) if s not in recorded], [p])
        out.append(f"--plot {p}: matches only signals that output_variables leaves out ({', '.join(left_out)})"
                   if left_out else f"--plot {p}: matches no recorded signal{closest(p, recorded)}")
    return out


def _run_on(args, phases, scn, system, simulate, write_all, helper=None) -> int:
    bar = _Progress() if sys.stderr.isatty() else None
    out = writable(args.out or Path("runs") / f"{scn.name}-{_dt.datetime.now():%Y%m%d-%H%M%S-%f}", "--out")
    if args.save_golden:
        writable(args.save_golden, "--save-golden", folder=False)
    with phases.phase("setup"):
        run, warning, early = _prepared_run(args, scn, system, simulate, helper, bar, out)
    if scn.applied:
        from .cosim.overrides import echo
        print(f"overrides      {echo(scn.applied)}")
    try:
        result, failed = _ran(run, args, scn, simulate, warning)
    finally:
        if bar:
            bar.close()
    from .studies.scenario_tests import run_report
    # before summary.json: the golden it writes is assessed (not for a run whose analysis failed)
    report = run_report(result, scn, args.save_golden) if failed is None else \
        (["golden         not written: the run's analysis failed"] if args.save_golden else [])
    note = write_all(out, result, scn, record=args.record, plot=not args.no_plot, signals=args.plot, helper=helper,
                     drawing=early.job if early is not None else None)
    s = result.summary
    s["timing"] = phases.report()
    if (out / "summary.json").is_file():       # again, with the time of everything before it
        from .cosim.results import write_summary
        write_summary(out / "summary.json", s)
    _print_run(args, scn, s, out, note, report, failed)
    from .cosim import interrupts
    if s["status"] == "interrupted" or interrupts.requested:      # a stop after the loop: what it cut short is
        return 130                                                  # left out (a reference on the helper)
    if failed is not None:
        return failed.exit_code
    return 0 if s["status"] in ("complete", "terminated") else 1     # terminated: an FMU ended the run


def _prepared_run(args, scn, system, simulate, helper, bar, out) -> tuple:
    """(the run to call, its verdict warning or None, the plot begun early or None): the
    theory's warnings said, the run in a child process under ``--isolate`` (a native crash
    becomes status "crashed"), else with the theory made ahead on the helper and the plot's
    modules warmed there while the loop steps."""
    from .pipo.theory import run_warnings
    _warn(run_warnings(system))
    warning = early = None
    if args.isolate:
        from .isolate import simulate_isolated
        run = functools.partial(simulate_isolated, scn, progress=bar, system=system,
                                warn=functools.partial(_warn_of_theory, _damping_threshold(args), bar))
    else:
        from .pipo.ahead import Ahead
        ahead = Ahead(system, helper)
        warning = _VerdictWarning(ahead, _damping_threshold(args), bar)
        if helper is not None and not args.no_plot and not args.compare_uncontrolled:
            from .pipo.study import EarlyPlot   # the plot begun on the helper before the modal fit
            early = EarlyPlot(helper, out, args.plot)
        run = functools.partial(simulate, scn, progress=warning, system=system, ahead=ahead, drawing=early)
        if ahead.theory_ready():      # made here, or already in: before the first step
            warning.flush()
    if helper is not None and not args.no_plot:       # the plot's modules and fonts, after the helper's other work
        from .cosim.helper import call
        warming = helper.submit(call, "orchestrator.pipo.plots:warm")
        if early is not None:
            early.warming = warming
    return run, warning, early


def _print_run(args, scn, s: dict, out: Path, note, report: list, failed) -> None:
    """What ``run`` prints once its files are written: status, the summary, the files, the
    expectations' report and the time split; a failed analysis on stderr."""
    if s["status"] == "crashed":
        print(f"pipo-cosim: error: {s['error']}", file=sys.stderr)
    print(f"status         {s['status']}" + (f": {s['error']}" if s.get("error") else ""))
    said = s.get("fmu_messages")
    if said and args.verbose:          # the FMU's messages in full: a traceback of its own code
        print(f"messages of '{said['instance']}':", file=sys.stderr)
        for message in said["messages"]:
            print(textwrap.indent(message.rstrip(), "  "), file=sys.stderr)
    elif said and any("\n" in m for m in said["messages"]):
        print("               (the FMU's messages in full, its traceback: --verbose, or summary.json "
              "\"fmu_messages\")")
    if "damping_ratio" in s:
        _print_pipo_summary(s, scn)
    else:
        print(f"wall time      {s['wall_time_s']:.2f} s (the stepping loop, instantiate to free);  steps {s['steps']}")
    print(f"written        {out}/results.csv, summary.json" + (", plot.png" if (out / 'plot.png').exists() else "")
          + (f"  ({note})" if note else ""))
    for line in report:
        print(line)
    from .cosim.timing import describe as describe_time
    print(describe_time(s["timing"]))
    if failed is not None:          # the recording is written; the analysis is not
        print(f"pipo-cosim: error: {failed} (the run's recording and the master's facts are in {out})",
              file=sys.stderr)
        if args.verbose:
            traceback.print_exception(failed.__cause__ or failed)


def _ran(run, args, scn, simulate, warning) -> tuple:
    """(the run's Result, None), or (the run as recorded, the ``AnalysisError``) when its
    analysis failed: a fault after the loop keeps what the loop recorded."""
    from .pipo.study import AnalysisError
    try:
        result = run()
    except AnalysisError as exc:
        result, failed = exc.result, exc
    else:
        failed = None
    if warning is not None:
        warning.flush()
    if failed is not None:
        return result, failed
    if args.compare_uncontrolled and result.summary["status"] != "interrupted":   # a second run, g_i = 0
        from .pipo.study import compare_uncontrolled, without_control
        try:
            compare_uncontrolled(result, simulate(without_control(scn, run.keywords["system"].loaded), theory=False))
        except AnalysisError as exc:          # this run's files stand; the comparison's failed
            return result, AnalysisError(f"the run without control (--compare-uncontrolled): {exc}", result)
    return result, None


def _print_pipo_summary(s: dict, scn) -> None:
    from .cosim.results import fmt as num
    from .pipo.summary import forced_lines
    ref = s.get("reference") or {}
    if not s.get("forced"):       # a forced response has no free decay: its floors and x1/xg instead
        ref_damping = "grows (the continuous loop is unstable)" if ref.get("grows") else num(ref.get("damping_ratio"))
        why = (s.get("analysis") or {}).get("method", "") if s.get("damping_ratio") is None else ""
        shown = num(s["damping_ratio"]) + (f" ({why.split(': ', 1)[-1]})" if ": " in why else "")
        print(f"damping ratio  {shown}   (decrement of {scn.analysis_signal} as co-simulated; the continuous "
              f"reference, ideal actuator: {ref_damping})")
        fit = s.get("modal_fit") or {}
        shown = [m for m in fit.get("modes", []) if m["share"] >= 0.005][:4]   # a share that rounds to 0 %: noise
        modes = ", ".join(f"{m['damping_ratio']:.4f} at {m['frequency_hz']:.3f} Hz ({m['share']:.0%})" for m in shown)
        if fit.get("not_judged"):
            modes = f"not judged ({fit['not_judged']})" + (f"; fitted: {modes}" if modes else "")
        print(f"modal fit      {modes or 'n/a'}")
    for line in forced_lines(s):
        print(line)
    from .pipo.verdict import theory_lines
    for line in theory_lines(s.get("theory") or {}):
        print(line)
    judged = s["status"] != "interrupted"
    cut = f"interrupted at {s['simulated_until']:.3g} s of {s['stop_time']:g} s"
    gap = ref.get("max_abs_error")
    if isinstance(gap, float) and not math.isfinite(gap):    # the linear reference beyond the floats
        error = "not meaningful (the reference grows past the largest float; summary.json: null)"
    elif ref.get("grows"):          # the gap to a growing reference measures the reference's growth
        error = f"not meaningful (the reference grows; summary.json keeps {num(ref.get('max_abs_error'), '.3g')} m)"
    elif ref.get("max_abs_error") is not None:
        error = f"{num(ref.get('max_abs_error'), '.3g')} m"
    elif s.get("reference_not_made"):
        error = f"n/a ({s['reference_not_made']})"
    else:
        error = f"not computed ({cut})" if not judged else "n/a"
    start = (s.get("analysis") or {}).get("start") or 0.0
    if s["peak_abs"] is None:
        peak = "n/a (nothing recorded" + (f" from {start:g} s" if start else "") + ")"
    else:
        peak = f"{s['peak_abs']:.6g} m" + (f" from {start:g} s" if start else "")
    print(f"peak |{scn.analysis_signal}|  {peak};  max |error| vs reference {error}")
    held = s.get("command_limit") or {}
    if held.get("share"):
        print(f"command limit  u_cmd at u_limit = {held['u_limit_m']:g} m for {held['share']:.0%} of the run, from "
              f"{held['from_s']:.3g} s: the loop is not linear there, and neither the theory nor the reference "
              "describes it")
    verdict = _response_verdict(s) if s.get("stable") is not None else \
        f"not judged ({cut if not judged else s.get('stable_not_judged') or 'no response to judge'})"
    print(f"stable         {verdict};  loop delay "
          f"{'n/a' if s['loop_delay_s'] is None else _fmt_time(s['loop_delay_s'])};"
          f"  wall time {s['wall_time_s']:.2f} s (the stepping loop);  steps "
          + ", ".join(f"{name} {n}" for name, n in s["steps"].items()))


def _response_verdict(s: dict) -> str:
    """summary.json's ``stable`` as ``run`` prints it: what the co-simulated response did,
    and beside it the theory's verdict for the loop as scheduled, with its model."""
    did = ("stays bounded" if s["stable"] else "does not stay bounded") if s.get("forced") else \
        ("decays" if s["stable"] else "does not decay")
    v = (s.get("theory") or {}).get("verdict")
    theory = f"; the loop as scheduled: {'stable' if v['stable'] else 'UNSTABLE'}, {v['model']} model" if v else ""
    return f"{s['stable']} (the co-simulated response {did}{theory})"


def cmd_paper(args) -> int:
    from .studies.paper import make_paper
    if args.isolate and (args.workers or 1) > 1:
        raise InputError(f"--workers {args.workers}: with --isolate the co-simulations run one at a time, each in a "
                         "child process of its own; leave out one of the two")
    out = writable(args.out or Path("runs") / f"paper-{_dt.datetime.now():%Y%m%d-%H%M%S}", "--out")
    print(f"pipo-cosim paper: writing to {out}")
    try:
        if args.isolate:
            from .isolate import simulate_isolated
        p = make_paper(out, simulate_fn=simulate_isolated if args.isolate else None, workers=args.workers)
    except KeyboardInterrupt:
        print(f"interrupted: what was finished is in {out} (paper.md lists it)", file=sys.stderr)
        raise
    print(f"{len(p.rows)} cases, {len(p.figures)} figures: {out}/paper.md, paper.csv")
    for r in p.rows:
        print(f"  {r['case']:<16} paper {r['paper_uncontrolled']:.3f} -> {r['paper_controlled']:.3f}   "
              f"co-sim {r['cosim_uncontrolled']:.3f} -> {r['cosim_controlled']:.3f}   "
              f"theory {r['theory_uncontrolled']:.4f} -> {r['theory_controlled']:.3f}")
    return 0


def _sweep_spec(args):
    """The sweep of the command's options; an item of them that is not KEY=VALUE is said
    with every problem of the sweep (``check_spec``), not alone."""
    from .cosim.overrides import with_command_line
    from .studies.sweep import check_spec, spec_from_options
    own: list = []
    fixed = _overrides(args, own)
    said = [f"{label}: {problem}" for label, problem in own]
    try:
        spec = spec_from_options(args.scenario, args.file, args.grid, fixed.pop("stop_time"), fixed)
        if said:
            check_spec(spec, args.strict_times)
    except InputError as exc:
        if not said:
            raise
        raise InputError(said + exc.problems, with_command_line(exc.where)) from None
    if said:
        raise InputError(said, COMMAND_LINE)
    return spec


def cmd_sweep(args) -> int:
    from .studies.sweep import run_sweep
    spec = _sweep_spec(args)
    out = writable(args.out or Path("runs") / f"sweep-{Path(spec.scenario).stem}-{_dt.datetime.now():%Y%m%d-%H%M%S}",
                   "--out")
    try:
        rows = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, strict_times=args.strict_times,
                         force_new=args.force_new, warn=lambda w: print(w, file=sys.stderr), tune=args.tune)
    except KeyboardInterrupt:
        print(f"interrupted: every finished run is in {out}/sweep.csv; rerun with --out {out} to finish",
              file=sys.stderr)
        raise
    from .studies.sweep_table import OUTPUTS
    failed = sum(1 for r in rows if r["status"] != "complete")
    files = [f for f in OUTPUTS + (("retune.csv", "retune.png") if args.tune else ()) if (out / f).exists()]
    print(f"{len(rows)} rows ({failed} not complete) in {out}: {', '.join(files)}")
    return 0


def cmd_test(args) -> int:
    from .studies.scenario_tests import failures, run_tests, table
    if args.junit:
        writable(args.junit, "--junit", folder=False)
    report = run_tests(args.paths, workers=args.workers, update_golden=args.update_golden, junit=args.junit)
    print(table(report.outcomes))
    for line in failures(report.outcomes):
        print(line)
    if args.junit:
        print(f"written {args.junit}")
    if report.interrupted:
        print("pipo-cosim: interrupted: the table holds the scenarios finished", file=sys.stderr)
        return 130
    return 0 if report.passed else 1


def cmd_export_ssp(args) -> int:
    from .interop.ssp import export_ssp
    with _opened(_load(args), log=print) as system:
        warnings = export_ssp(system, writable(args.out, "OUT.ssp", folder=False))
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"written {args.out}")
    return 0


def cmd_crosscheck(args) -> int:
    """Run a scenario here and in another master; compare every common Real output
    (``interop.crosscheck``)."""
    from .interop.crosscheck import crosscheck
    if args.tol is not None and not args.tol >= 0:
        raise InputError(f"--tol {args.tol:g}: a tolerance is >= 0 (in each signal's unit)")
    out = Path(args.out).absolute() if args.out else None       # the other masters take file URIs of it
    return crosscheck(_load(args), args.master, functools.partial(_opened, said=set()), tol=args.tol, force=args.force,
                      out=out).exit_code


def cmd_bench(args) -> int:
    from .studies.bench import run_bench
    out = writable(args.out or Path("runs") / f"bench-{_dt.datetime.now():%Y%m%d-%H%M%S}", "--out")
    run_bench(out, reps=args.reps, stop=float(args.stop_time), quick=args.quick)
    print(f"written {out}/bench.json, bench.md")
    print((out / "bench.md").read_text())
    return 0


def _scenario_args(p, required=False):
    p.set_defaults(loads_scenario=True)       # an option given no value is said with the scenario's problems
    if required:
        p.add_argument("scenario", help="built-in scenario name (see `list`), a .toml file or an .ssp archive")
    else:
        p.add_argument("scenario", nargs="?", default="sdof-paper",
                       help="built-in scenario name (see `list`), a .toml file or an .ssp archive (default: sdof-paper)")
    p.add_argument("--set", action="append", metavar="INSTANCE.VARIABLE=VALUE",
                   help="override a parameter or start value (repeatable)")
    _time_overrides(p)
    _schedule_overrides(p)
    p.add_argument("--output-interval", metavar="SECONDS", help="override the grid of results.csv (s)")
    p.add_argument("--output-variables", nargs="+", metavar="PATTERN",
                   help="record only these signals: glob patterns on INSTANCE.VARIABLE, e.g. 'plant.x*' "
                        "(the analysis signal is always recorded)")
    p.add_argument("--analysis-start", metavar="SECONDS", help="override where the analysis window starts (s)")


def _schedule_overrides(p):
    p.add_argument("--algorithm", metavar="{jacobi,gauss-seidel}",
                   help="override the algorithm (checked with the scenario: its problems said together)")
    p.add_argument("--jitter", action="append", metavar="INSTANCE=SECONDS[:SEED]",
                   help="seeded sample-time jitter: each communication point moves by up to SECONDS (repeatable)")


def _time_overrides(p):
    p.add_argument("--step", action="append", metavar="INSTANCE=SECONDS",
                   help="override an instance's step size: 1e-3, '2 ms', 1/700 or '700 Hz' (repeatable)")
    p.add_argument("--delay", action="append", metavar="[FROM->]TO=SECONDS",
                   help="override a connection's delay, naming it by its input: 0.01, '10 ms', '250 us' (repeatable)")
    p.add_argument("--stop-time", metavar="SECONDS", help="override the stop time")
    p.add_argument("--strict-times", action="store_true",
                   help="refuse typed times that are not whole numbers of the time resolution instead of snapping them")


def _options_build(p) -> None:
    p.add_argument("--out", help="output folder (default: fmus/ of the checkout)")
    p.add_argument("--dofs", type=int, nargs="+", default=[1, 2, 3], help="plant sizes to build (1..10)")
    p.set_defaults(func=cmd_build)


def _options_list(p) -> None:
    p.set_defaults(func=cmd_list)


def _options_info(p) -> None:
    p.add_argument("fmu", metavar="FMU_OR_NAME", help="a built FMU by model name (Plant2DOF, Excitation, ...) or a .fmu file")
    p.set_defaults(func=cmd_info)


def _options_show(p) -> None:
    _scenario_args(p)
    p.set_defaults(func=cmd_show)


def _options_analyze(p) -> None:
    _scenario_args(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--check", action="store_true", help="exit status 1 when the loop is unstable")
    p.set_defaults(func=cmd_analyze)


def _options_frequency(p) -> None:
    _scenario_args(p)
    p.add_argument("--out", help="output folder (default: a new folder under runs/)")
    p.add_argument("--cosim", type=int, metavar="N", help="add N co-simulated transmissibility points (stepped sine "
                   "on xg) and a chirp's H1 estimate to transmissibility.png (transmissibility_*.csv)")
    p.add_argument("--no-chirp", action="store_true", help="with --cosim: the stepped-sine points only")
    p.add_argument("--workers", type=_workers, help="with --cosim: worker processes (default: one per core)")
    p.set_defaults(func=cmd_frequency)


def _options_tune(p) -> None:
    _scenario_args(p)
    p.add_argument("--min-gain-margin", default="2", metavar="FACTOR",
                   help="every g_i may be scaled up by FACTOR and down by 1/FACTOR, at least 1 (default 2, i.e. 6 dB)")
    p.add_argument("--min-delay-margin", default="0.020", metavar="SECONDS",
                   help="transport delay the tuned loop must still tolerate, '20 ms' or 0.02 (default 0.02 s)")
    p.add_argument("--max-stroke", metavar="METRES",
                   help="peak actuator command of the linear loop from the scenario's initial conditions, above "
                        "0: '5 mm' or 0.005 (m)")
    p.add_argument("--bound", action="append", metavar="NAME=LO:HI",
                   help="search bounds of g1..g4, zeta_f, omega1..omega4 (repeatable; defaults g 0.001:0.99, "
                        "zeta_f 0.05:1, omega 0.7 to 1.3 times the scenario's)")
    p.add_argument("--tune-omega", action="store_true", help="also tune the filter frequencies omega_i")
    p.add_argument("--write", metavar="PATH", help="write the tuned scenario as a complete TOML file")
    p.add_argument("--no-confirm", action="store_true", help="skip the confirming co-simulation")
    p.set_defaults(func=cmd_tune)


def _options_run(p) -> None:
    _scenario_args(p)
    p.add_argument("--out", help="output folder (default: a new folder under runs/)")
    p.add_argument("--isolate", action="store_true",
                   help="run the co-simulation in a child process: an FMU crashing in native code gives status "
                        "'crashed' and keeps the rows recorded before it")
    p.add_argument("--record", metavar="{" + ",".join(RECORD) + "}", default="both",
                   help="columns of results.csv: every output and every connected input (default), or one kind "
                        "(and the analysis signal, which the summary is read from); an "
                        "input holds what its instance was given at its last step (held between its steps); under "
                        "Gauss-Seidel, where the producer steps first, that is the producer's output one producer step "
                        "ahead of the row")
    p.add_argument("--save-golden", metavar="FILE",
                   help="also write the results as a golden file (with the scenario's and FMUs' digests) for "
                        "[[expect]] what = \"golden\"")
    p.add_argument("--warn-damping", default="0", metavar="ZETA",
                   help="warn before stepping when the least damping of the loop as scheduled is below ZETA, "
                        "from 0 to 1: 0.05 or '5 %%' (default 0: warn when it is unstable)")
    p.add_argument("--plot", nargs="+", metavar="SIGNAL",
                   help="draw these signals in plot.png, one panel each (glob patterns on INSTANCE.VARIABLE)")
    p.add_argument("--no-plot", action="store_true", help="write no plot.png")
    p.add_argument("--compare-uncontrolled", action="store_true",
                   help="also co-simulate the scenario with every PIPO gain 0 and draw it dashed beside the "
                        "controlled run (default: the linear model's uncontrolled response)")
    p.set_defaults(func=cmd_run)


def _options_test(p) -> None:
    p.add_argument("paths", nargs="*", metavar="PATH",
                   help="scenario files, folders (searched for *.toml) or built-in names (default: every built-in)")
    p.add_argument("--workers", type=_workers, help="worker processes (default: one per core)")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.add_argument("--update-golden", action="store_true",
                   help="rewrite every golden file the expectations name from its run (says which)")
    p.set_defaults(func=cmd_test)


def _options_export_ssp(p) -> None:
    _scenario_args(p, required=True)
    p.add_argument("out", metavar="OUT.ssp", help="the archive to write")
    p.set_defaults(func=cmd_export_ssp)


def _options_crosscheck(p) -> None:
    _scenario_args(p)
    from .interop.master_names import DEFAULT_MASTER, MASTERS
    p.add_argument("--master", choices=list(MASTERS), default=DEFAULT_MASTER,
                   help="; ".join(f"{k}: {v}" for k, v in MASTERS.items()) + f" (default: {DEFAULT_MASTER})")
    p.add_argument("--tol", type=float, metavar="VALUE",
                   help="largest |difference| allowed per signal, in its unit (default: 1e-9; ecos: the rounding "
                        "of its CSV); exit status 1 above it")
    p.add_argument("--force", action="store_true", help="compare even when the runs cannot be like for like")
    p.add_argument("--out", help="folder to keep the archive and the other master's output in (default: none kept)")
    p.set_defaults(func=cmd_crosscheck)


def _options_sweep(p) -> None:
    p.add_argument("scenario", nargs="?", help="built-in scenario or .toml (default: the sweep file's, or sdof-paper)")
    p.add_argument("--grid", action="append", metavar="AXIS=VALUES",
                   help="INSTANCE.step_size, delay(TO), delay(FROM->TO), INSTANCE.VARIABLE, INSTANCE.jitter, "
                        "INSTANCE.jitter_seed, stop_time or algorithm = a comma list or START:STOP:COUNT, "
                        "computed exactly from the decimals typed (repeatable)")
    p.add_argument("--file", help="a sweep TOML file: scenario, [axes], stop_time; or a built-in sweep's name "
                                  "(--grid items add axes to its)")
    p.add_argument("--out", help="output folder; an existing one is resumed if it holds the same sweep "
                                 "(default: a new folder under runs/)")
    p.add_argument("--force-new", action="store_true",
                   help="in an --out holding another sweep, keep its files under new names and start afresh")
    p.add_argument("--workers", type=_workers, help="worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on a Dask distributed cluster")
    p.add_argument("--set", action="append", metavar="INSTANCE.VARIABLE=VALUE",
                   help="a parameter or start value for every point (repeatable)")
    _time_overrides(p)
    _schedule_overrides(p)
    p.add_argument("--tune", action="store_true",
                   help="then retune every point (`tune` with its default margins) and co-simulate it: "
                        "retune.csv, retune.png")
    p.set_defaults(func=cmd_sweep)


def _options_bench(p) -> None:
    p.add_argument("--reps", type=int, default=5, help="interleaved repetitions (medians reported)")
    p.add_argument("--stop-time", default="10", help="simulated seconds per run (default 10)")
    p.add_argument("--quick", action="store_true", help="2 repetitions of 1 s (a smoke run)")
    p.add_argument("--out", help="output folder (default: a new folder under runs/)")
    p.set_defaults(func=cmd_bench)


def _options_paper(p) -> None:
    p.add_argument("--out", help="output folder (default: a new folder under runs/)")
    p.add_argument("--isolate", action="store_true",
                   help="run each co-simulation in a child process (as run --isolate), one at a time")
    p.add_argument("--workers", type=_workers,
                   help="worker processes for the co-simulations (default: one per core, or 1 with --isolate; "
                        "1: in this process)")
    p.set_defaults(func=cmd_paper)


COMMANDS = {          # name: (the help's line, the function adding its options)
    "build": ("build the FMUs",
              _options_build),
    "list": ("list the built-in scenarios",
             _options_list),
    "info": ("an FMU's model name, FMI version, kind, step hints and table of variables",
             _options_info),
    "show": ("print the system: instances, parameters in use, connections, loop delay",
             _options_show),
    "analyze": ("stability verdict, Routh-Hurwitz, modal table, sampled-loop phase",
                _options_analyze),
    "frequency": ("Bode, Nyquist, transmissibility, margins and root locus of the loop "
                  "(frequency.csv, margins.csv, rootlocus.csv, PNGs)",
                  _options_frequency),
    "tune": ("PIPO gains and zeta_f that maximise the least damping of the targeted modes of "
             "the loop as scheduled, under margin and stroke constraints",
             _options_tune),
    "run": ("co-simulate a scenario and write results.csv, summary.json, plot.png",
            _options_run),
    "test": ("run scenarios with [[expect]] as tests: a table, exit 1 on a failure, JUnit XML",
             _options_test),
    "export-ssp": ("write the scenario as an SSP 1.0 archive (SystemStructure.ssd + FMUs)",
                   _options_export_ssp),
    "crosscheck": ("run a scenario in another FMI master and compare every common Real output",
                   _options_crosscheck),
    "sweep": ("run a scenario over a grid of overrides; sweep.csv and plots",
              _options_sweep),
    "bench": ("benchmark: the orchestrator against the bare FMU calls and other masters",
              _options_bench),
    "paper": ("regenerate the paper's figures and results table (paper.md, paper.csv)",
              _options_paper),
}


def make_parser(argv=None) -> argparse.ArgumentParser:
    """The command line's parser. ``argv``: the words typed; only the commands named among
    them get their options (building all of them is most of the parser's 10 ms), None: every
    command's."""
    from .cli_help import add_global_options, finish
    parser = _Parser(prog="pipo-cosim", allow_abbrev=False)
    add_global_options(parser)
    sub = parser.add_subparsers(dest="command", required=True)
    words = None if argv is None else set(argv)
    for name, (summary, options) in COMMANDS.items():
        p = sub.add_parser(name, help=summary, allow_abbrev=False)
        if words is None or name in words:
            options(p)
    return finish(parser)


class _Parser(argparse.ArgumentParser):
    """argparse's parser, whose errors are one line (its own print the usage block first):
    the command, what is wrong, and where the options are listed. Its subcommands' parsers
    are of this class too (argparse makes them of the parent's)."""

    def error(self, message):
        what = "commands" if " " not in self.prog else "options"
        self.exit(2, f"{self.prog}: error: {message} (`{self.prog} --help` lists the {what})\n")


_process_command = False     # this call is the command the process was started for
_called = False


def main(argv=None) -> int:
    global _process_command, _called
    _process_command, _called = argv is None and not _called, True
    words = sys.argv[1:] if argv is None else list(argv)
    parser = make_parser(words)
    _refuse_unknown_command(parser, words)
    from .cli_words import read_words
    words, word_problems = read_words(parser, words)
    args, extras = parser.parse_known_args(words)
    if extras:
        _refuse_extras(parser, args.command, extras, word_problems)
    args.word_problems = word_problems
    from .cosim import interrupts
    previous = interrupts.install()
    try:
        return _command(args)
    finally:
        interrupts.restore(previous)


def _refuse_unknown_command(parser, words: list) -> None:
    """A first word that is no command: one line with the closest command (argparse lists
    them all without a guess)."""
    from .cosim.scenario import closest
    commands = next((list(a.choices) for a in parser._actions if isinstance(a, argparse._SubParsersAction)), [])
    word = next((w for w in words if not w.startswith("-")), None)
    if word is None or not commands or word in commands:
        return
    from .pipo.builtin import builtin_names
    if word in builtin_names() or Path(word).suffix.lower() in (".toml", ".ssp", ".ssd"):
        parser.error(f"{word!r} is a scenario, not a command: name the command first, as in "
                     f"`pipo-cosim run {word}` (the commands: {', '.join(commands)})")
    parser.error(f"{word!r} is not a command{closest(word, commands)}; the commands: {', '.join(commands)}")


def _refuse_extras(parser, command: str, extras: list, word_problems=()) -> None:
    """Words the command does not take: its own usage and one line naming them, with the
    closest of its options for a misspelt one (argparse's own would show the top usage),
    and the problems of the words typed (``cli_words.read_words``)."""
    import difflib
    sub = next((a.choices[command] for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    options = [o for action in (sub or parser)._actions for o in action.option_strings if o.startswith("--")]
    hints = []
    for word in (w.split("=", 1)[0] for w in extras if w.startswith("--")):
        longer = sorted((o for o in options if o.startswith(word + "-")), key=len)     # --stop: --stop-time
        near = longer[:1] or difflib.get_close_matches(word, options, n=1, cutoff=0.75)
        hints += [f"{word}: did you mean {near[0]}?"] if near else []
    (sub or parser).error(f"unrecognized arguments: {' '.join(extras)}" + (f" ({'; '.join(hints)})" if hints else "")
                          + "".join(f"; {option}: {problem}" for option, problem in word_problems))


def _refuse_word_problems(args) -> None:
    """Raise the problems of the words typed (``cli_words.read_words``) with every other
    problem of the command's input, found as the command would before its work
    (``_input_check``): a scenario's against its FMUs, a sweep's points, the test files."""
    from .cosim.overrides import with_command_line
    said = [f"{label}: {problem}" for label, problem in args.word_problems]
    try:
        _input_check(args)
    except InputError as exc:
        where = {"test": "the scenarios tested", "sweep": None}.get(exc.where, exc.where) \
            if exc.where == args.command else exc.where      # a command's name is no place: its problems name theirs
        raise InputError(said + exc.problems, with_command_line(where)) from None
    raise InputError(said, COMMAND_LINE)


def _input_check(args) -> None:
    """Check the command's input as the command would before its work, raising its problems."""
    if getattr(args, "loads_scenario", False):
        from .api import System
        System(_load(args)).close()
    elif args.command == "sweep":
        from .studies.sweep import check_spec
        check_spec(_sweep_spec(args), args.strict_times)
    elif args.command == "test":
        from .studies.scenario_tests import check_targets, find_targets
        found, unread = find_targets(args.paths, None)
        check_targets(found, args.update_golden, unread)


def entry() -> None:
    """The ``pipo-cosim`` command (and ``python -m orchestrator.cli``): ``main``, then the
    process ends (``_leave``). The command's BLAS runs on one thread (each of
    ``cosim.blas.THREAD_VARS`` set to 1 before numpy loads, unless the environment sets it
    already: ``cosim.blas.one_thread_throughout``): its matrix problems are all small, and OpenBLAS's workers, woken each time
    the thread count is put back after one (``pipo.summary.small_problems``), spin for
    about 0.1 s on the other core, where the helper process works (its plot took a fifth
    longer, the loop beside it 3 % longer)."""
    from .cosim.blas import one_thread_throughout
    one_thread_throughout()
    code = main()
    _leave(code)
    sys.exit(code)


def _command(args) -> int:
    """The command's exit status, every fault turned into one line."""
    try:
        if args.word_problems:
            _refuse_word_problems(args)
        return args.func(args)
    except InputError as exc:
        print(f"pipo-cosim: error: {exc}", file=sys.stderr)
        if args.verbose:
            for p in exc.problems:
                print(f"  - {p}", file=sys.stderr)
        return 2
    except PipoError as exc:
        print(f"pipo-cosim: error: {exc}", file=sys.stderr)
        if args.verbose:
            traceback.print_exc()
        return exc.exit_code
    except KeyboardInterrupt:
        print("pipo-cosim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError as exc:
        if not _stdout_gone():          # another pipe (a child's): a fault like any other
            print(f"pipo-cosim: internal error: {type(exc).__name__}: {exc} (run with --verbose for details)",
                  file=sys.stderr)
            return 1
        _drop_stdout()                  # the reader left (`| head`): silent, as a tool ended by SIGPIPE
        return 141
    except OSError as exc:
        if exc.errno not in _WRITE_FAULTS:
            return _internal_error(args, exc)
        where = f" {exc.filename}" if exc.filename else ""
        print(f"pipo-cosim: error: cannot write{where}: {os.strerror(exc.errno)} (what was written before it is "
              "kept; a file being written is removed)", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: still one line unless --verbose
        return _internal_error(args, exc)


# a file the machine cannot take: no space, a quota, a read-only file system, too large
_WRITE_FAULTS = {getattr(errno, n) for n in ("ENOSPC", "EDQUOT", "EROFS", "EFBIG") if hasattr(errno, n)}


def _internal_error(args, exc) -> int:
    """A bug: still one line unless --verbose."""
    print(f"pipo-cosim: internal error: {type(exc).__name__}: {exc} (run with --verbose for details)",
          file=sys.stderr)
    if args.verbose:
        traceback.print_exc()
    return 1


def _leave(code: int) -> None:
    """End the process once the command's work is done: run the exit handlers (``atexit``:
    the FMU libraries' release, temporary directories), flush stdout and stderr and the C
    library's streams (what a native FMU printed), then ``os._exit``, which skips the
    interpreter's teardown of every module and object (a tenth of a second after a run;
    it writes nothing: the commands close every file they write). Not while another
    thread runs: the normal exit waits for it. A stdout that cannot be flushed gives the
    status a normal exit would: 141 for a reader that left, else 120."""
    import atexit
    import threading
    if threading.active_count() > 1:
        return
    atexit._run_exitfuncs()
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        gone = _stdout_gone()
        _drop_stdout()
        code = code or (141 if gone else 120)
    try:
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    if "ctypes" in sys.modules:
        import ctypes
        ctypes.CDLL(None).fflush(None)
    os._exit(code)


def _stdout_gone() -> bool:
    """stdout is a pipe whose reader has closed it."""
    import select
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (OSError, ValueError, AttributeError):
        return False


def _drop_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush at exit does not
    fail on the closed pipe once more."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    entry()

"""``pipo-cosim crosscheck``: one scenario in the orchestrator and in another FMI master,
compared on every Real output that both record.

The other masters are fixed-step Jacobi masters without connection latency, so the run is
made comparable first, and each change is said (``Plan.changes``):

- the algorithm becomes ``jacobi`` (every instance steps from the same instant and sees
  the others' outputs of the previous communication point);
- connection delays are dropped (set to 0 s on both sides).

What would still make the two runs differ by design is refused, every reason at once
(``Plan.refusals``; ``force`` compares anyway): events, offsets and jitter (no other master
applies them), several step sizes for a master that has one (``ecos``, ``libcosim-api``,
``fmpy-ssp``: give one with ``--step``; Ecos takes per-instance hints but does not
reproduce a fixed-step multi-rate schedule), steps that are not whole nanoseconds for
libcosim, and for FMPy's SSP master Boolean parameters set false (it reads any text as
true), String parameters (it cannot set them), instance names that prefix another's (it
applies ``a.x`` values to every instance whose name starts with ``a``) and connected
outputs that start away from 0 (it gives connected inputs 0 at the first step). Ecos
needs a stop time that is a whole number of steps (it crashes otherwise): refused always.

The comparison takes the instants both have and, per signal, the largest absolute
difference; it fails (exit status 1) where that exceeds the tolerance: ``tol`` if given,
else 1e-9 in the signal's unit, or for a master that rounds what it writes (Ecos's CSV,
six decimals) half a unit in its last printed digit plus two units in the last place of
the signal's peak.
"""
from __future__ import annotations

import dataclasses
import os
import re
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..cosim.errors import InputError
from ..cosim.fmu_access import is_pythonfmu
from ..cosim.run import run as cosim_run
from ..cosim.scenario import Algorithm
from . import masters
from .masters import MASTERS
from .ssp import base_step, export_ssp

SINGLE_STEP = {"ecos", "libcosim-api", "fmpy-ssp"}
DEFAULT_TOL = 1e-9
NS = masters.NS


@dataclasses.dataclass
class Plan:
    """What both masters run (``scn``), the one step a single-step master gets (``step``,
    s: the base step), what was changed to make the runs comparable and what still keeps
    them from being like for like."""

    scn: object
    step: Fraction
    changes: list
    refusals: list


@dataclasses.dataclass
class Difference:
    """One signal compared: largest |ours - theirs| (the signal's unit) at ``at_s`` (s)
    over ``samples`` common instants, beside our peak |value| and the tolerance."""

    signal: str
    max_abs: float
    at_s: float
    samples: int
    peak: float
    tol: float

    @property
    def ok(self) -> bool:
        return self.samples > 0 and self.max_abs <= self.tol


@dataclasses.dataclass
class Outcome:
    """What ``crosscheck`` found: every signal compared, our Real outputs the other master
    did not give, how our run ended, and the exit status (0: all within tolerance)."""

    differences: list
    missing: list
    status: str

    @property
    def exit_code(self) -> int:
        ok = self.differences and all(d.ok for d in self.differences) and self.status == "complete"
        return 0 if ok else 1


def _ms(seconds) -> str:
    return f"{float(seconds) * 1e3:g} ms"


def plan_comparison(scn, master: str) -> Plan:
    """The scenario made comparable for ``master`` and the reasons it is still not like for
    like (from the scenario alone; ``system_refusals`` adds those that need the FMUs)."""
    changes, refusals = [], []
    if scn.algorithm != Algorithm.JACOBI:
        changes.append(f"algorithm {scn.algorithm.value} -> jacobi: {master} steps every instance from the "
                       f"same instant")
        scn = dataclasses.replace(scn, algorithm=Algorithm.JACOBI)
    delayed = [c for c in scn.connections if c.delay]
    if delayed:
        changes.append(f"dropped the delays of {len(delayed)} connection(s) ("
                       + ", ".join(f"{c.dst} {_ms(c.delay)}" for c in delayed) + f"): {master} has no latency")
        scn = dataclasses.replace(scn, connections=[dataclasses.replace(c, delay=Fraction(0)) for c in scn.connections])
    if scn.events:
        refusals.append(f"{len(scn.events)} event(s) ("
                        + ", ".join(f"{ev.target} = {ev.value} at {float(ev.time):g} s" for ev in scn.events)
                        + f"): {master} does not apply them")
    moved = [n for n, i in scn.instances.items() if i.offset or i.jitter]
    if moved:
        refusals.append(f"offsets or jitter on {', '.join(moved)}: {master} steps on the regular grid")
    steps = {}
    for name, inst in scn.instances.items():
        steps.setdefault(inst.step_size, []).append(name)
    if master in SINGLE_STEP and len(steps) > 1:
        refusals.append(f"{master} has one step size for every instance, here "
                        + "; ".join(f"{_ms(s)}: {', '.join(n)}" for s, n in sorted(steps.items()))
                        + " (give one with --step INSTANCE=SECONDS)")
    if master.startswith("libcosim"):
        odd = [f"{n} ({i.step_size} s)" for n, i in scn.instances.items() if (i.step_size * NS).denominator != 1]
        if odd:
            refusals.append(f"libcosim counts whole nanoseconds; these steps are not: {', '.join(odd)}")
    base = base_step(scn)
    if master == "ecos" and (scn.stop_time / base).denominator != 1:
        raise InputError(f"ecos: stop time {float(scn.stop_time):g} s is not a whole number of steps of "
                         f"{float(base):g} s (the ecos program crashes on it)", scn.name)
    return Plan(scn, base, changes, refusals)


_URI_PLAIN = re.compile(r"[A-Za-z0-9\-._~/ ]*")     # what fmpy's file URI leaves as it is (a space: %20, decoded)


def _unencoded_path(folder: Path, option: str) -> None:
    """FMPy hands a pythonfmu FMU the percent-encoded URI of the folder it extracts it to,
    which pythonfmu's library takes for a path and crashes the process on (exit 139): a
    folder with any other character is refused here (InputError), naming ``option``."""
    path = os.path.abspath(folder)       # as FMPy makes its URI: symbolic links not followed
    bad = sorted(set(_URI_PLAIN.sub("", path)))
    if bad:
        raise InputError(f"{option} {path}: FMPy's SSP master would extract the FMUs there, and pythonfmu's FMUs "
                         f"crash the process on a folder whose path has {' '.join(repr(c) for c in bad)} (FMPy "
                         "percent-encodes it; pythonfmu does not decode it): give a folder with only letters, "
                         "digits, spaces and -._~/")


def system_refusals(system, master: str) -> list:
    """Reasons found in the FMUs' variables: FMPy's SSP master sets parameters wrongly."""
    if master != "fmpy-ssp":
        return []
    out, names = [], list(system.scn.instances)
    for name, inst in system.scn.instances.items():
        variables = system.loaded[name].variables
        false = [p for p, v in inst.parameters.items() if variables[p].type == "Boolean" and not v]
        text = [p for p, v in inst.parameters.items() if variables[p].type == "String"]
        if false:
            out.append(f"{name}: Boolean parameter(s) {', '.join(false)} set false, which FMPy's SSP master sets "
                       f"true (it compares the text 'false' with 0.0)")
        if text:
            out.append(f"{name}: String parameter(s) {', '.join(text)}, which FMPy's SSP master cannot set")
        prefixed = [other for other in names if other != name and other.startswith(name) and
                    system.scn.instances[other].parameters]
        if prefixed:
            out.append(f"instance name '{name}' begins {', '.join(prefixed)}: FMPy's SSP master would apply their "
                       f"parameters to '{name}' too")
    return out


def _initial_refusals(system, run) -> list:
    """FMPy gives connected inputs 0 at the first step: connected outputs must start at 0."""
    if not len(run.time):
        return []
    nonzero = sorted({c.src for c in system.scn.connections if c.src in run.signals and run.signals[c.src][0] != 0})
    return [f"connected output(s) {', '.join(f'{s} = {run.signals[s][0]:g}' for s in nonzero)} at t = 0: FMPy's "
            f"SSP master gives their inputs 0 at the first step"] if nonzero else []


def compare(ours_time, ours, theirs: masters.Series) -> tuple:
    """(max |difference|, at t s, samples) on the instants both have (to a millionth of the
    smallest spacing of ``ours_time``, at most 1 ns); (nan, nan, 0) without any."""
    ours_time = np.asarray(ours_time, float)
    theirs_time = np.asarray(theirs.time, float)
    gaps = np.diff(ours_time)
    close = min(1e-9, 1e-6 * float(gaps.min())) if len(gaps) else 1e-9
    pos = np.clip(np.searchsorted(ours_time, theirs_time - close), 0, max(len(ours_time) - 1, 0))
    ok = np.abs(ours_time[pos] - theirs_time) <= close if len(ours_time) else np.zeros(len(theirs_time), bool)
    if not ok.any():
        return float("nan"), float("nan"), 0
    diff = np.abs(np.asarray(ours, float)[pos[ok]] - np.asarray(theirs.values, float)[ok])
    worst = int(np.argmax(diff))
    return float(diff[worst]), float(theirs_time[ok][worst]), int(ok.sum())


def _run_other(master: str, system, plan: Plan, signals: list, work: Path) -> dict:
    stop, step = float(plan.scn.stop_time), float(plan.step)
    if master == "libcosim-api":
        return masters.run_libcosim_api(system, step, stop, signals)
    ssp = work / f"{plan.scn.name}.ssp"
    export_ssp(system, ssp)
    if master == "ecos":
        return masters.run_ecos(ssp, step, stop, work)
    if master == "fmpy-ssp":
        return masters.run_fmpy_ssp(ssp, step, stop, work)
    return masters.run_libcosim_ssp(ssp, stop, signals, step)


def differences(system, run, theirs: dict, tol: float | None) -> tuple:
    """([Difference] for every Real output in both, [our Real outputs the other lacks])."""
    outputs = [label for label, kind, _, _ in system.record if kind == "out"]
    out, missing = [], []
    for sig in outputs:
        series = theirs.get(sig)
        if series is None or series.type != "Real":
            missing.append(sig)
            continue
        ours = run.signals[sig]
        peak = float(np.max(np.abs(ours))) if len(ours) else 0.0
        limit = tol if tol is not None else (series.resolution + 2 * float(np.spacing(peak)) if series.resolution
                                             else DEFAULT_TOL)
        out.append(Difference(sig, *compare(run.time, ours, series), peak, limit))
    return out, missing


def report(diffs: list, missing: list, master: str, theirs: dict) -> list:
    """The lines ``crosscheck`` prints after the runs."""
    kinds = {}
    for s in theirs.values():
        kinds[s.type] = kinds.get(s.type, 0) + 1
    lines = [f"{master} wrote {len(theirs)} column(s): " + ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())),
             f"  {'signal':<24} {'max |diff|':>11} {'at t (s)':>10} {'samples':>8} {'peak |ours|':>12} {'tol':>9}"]
    for d in diffs:
        at = f"{d.at_s:.6g}" if d.max_abs else "-"
        lines.append(f"  {d.signal:<24} {d.max_abs:>11.3g} {at:>10} {d.samples:>8d} {d.peak:>12.4g} "
                     f"{d.tol:>9.2g}  {'ok' if d.ok else 'OVER'}")
    if missing:
        lines.append(f"  not in {master}'s results: {', '.join(missing)}")
    bad = [d for d in diffs if not d.ok]
    if not diffs:
        lines.append("nothing compared: no Real output is in both results")
    elif bad:
        lines.append(f"{len(bad)} of {len(diffs)} Real output(s) differ beyond the tolerance: "
                     + ", ".join(d.signal for d in bad))
    else:
        worst = max(diffs, key=lambda d: d.max_abs)
        lines.append(f"{len(diffs)} Real output(s) agree within the tolerance (largest difference "
                     f"{worst.max_abs:.3g} on {worst.signal})")
    return lines


def crosscheck(scn, master: str, open_system, tol: float | None = None, force: bool = False, out=None,
               log=print) -> Outcome:
    """Run ``scn`` here and in ``master`` and print the comparison (``Outcome.exit_code``:
    0 all within tolerance, 1 otherwise). ``open_system(scn)`` gives a planned ``cosim.System``
    (the caller's FMU lookup and checks). Files go to ``out`` (kept) or to a temporary folder
    removed at the end."""
    if master not in MASTERS:
        raise InputError(f"--master {master!r}: expected one of {', '.join(MASTERS)}")
    if scn.deferred_problems:        # every problem of the file said, with the FMUs' own, before the plan reads one
        open_system(scn).close()
    plan = plan_comparison(scn, master)
    log(f"crosscheck {scn.name} against {master}: {MASTERS[master]}")
    for line in plan.changes:
        log(f"  changed: {line}")
    with tempfile.TemporaryDirectory(prefix="pipo-crosscheck-") as tmp, open_system(plan.scn) as system:
        if master == "fmpy-ssp" and any(is_pythonfmu(lf.unzip_dir) for lf in system.loaded.values()):
            _unencoded_path(Path(out) if out else Path(tempfile.gettempdir()), "--out" if out else "$TMPDIR")
        work = Path(out) if out else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        refusals = plan.refusals + system_refusals(system, master)
        ours = cosim_run(system)
        if ours.interrupted:
            raise KeyboardInterrupt
        if master == "fmpy-ssp":
            refusals += _initial_refusals(system, ours)
        if refusals and not force:
            raise InputError(refusals, f"{scn.name}: not like for like (--force compares anyway)")
        for line in refusals:
            log(f"  not like for like (--force): {line}")
        until = float(ours.time[-1]) if len(ours.time) else 0.0
        log(f"orchestrator: {ours.status}, {len(ours.time)} rows to {until:g} s" + (f": {ours.error}" if ours.error else ""))
        signals = [label for label, kind, _, _ in system.record if kind == "out"]
        theirs = _run_other(master, system, plan, signals, work)
        diffs, missing = differences(system, ours, theirs, tol)
    for line in report(diffs, missing, master, theirs):
        log(line)
    log(f"files in {out}" if out else "no files kept (give --out DIR to keep the archive and the other master's output)")
    return Outcome(diffs, missing, ours.status)

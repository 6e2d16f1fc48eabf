"""``pipo-cosim test [PATH ...]``: scenarios with expectations, run as tests.

PATHs are scenario files, folders (searched for ``*.toml`` files with ``[[expect]]``) or
built-in names; none means every built-in scenario with expectations (a self-test of an
installation). Every scenario and expectation is checked before anything runs (all
problems at once, exit 2); golden files must exist unless ``update_golden``, which
rewrites each one from its run (only a complete run) and says so. The runs go to worker
processes (``pool``); the table has one row per expectation; ``junit`` writes a JUnit
XML report (``cosim.junit``). Interrupted, the finished scenarios are still reported.
"""
from __future__ import annotations

import datetime as _dt
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..cosim import interrupts
from ..cosim.assess import golden_path, missing_goldens
from ..cosim.errors import InputError, PipoError
from ..cosim.expectations import Bound, distinct_name, uses_reference
from ..cosim.golden import ORIGIN_NOTE, write_golden
from ..cosim.junit import Case, Suite, write_junit
from ..cosim.scenario import read_toml_file
from ..pipo.builtin import builtin_names, fmu_dir, scenario_source
from ..pipo.measures import assess_run
from .common import load_scenario, open_system, simulate
from .pool import run_in_pool


@dataclass
class Target:
    source: str                      # as load_scenario takes it: a built-in name or a path
    name: str = ""
    expectations: list = field(default_factory=list)


def _has_expectations(path: Path, problems: list) -> bool:
    try:
        doc = read_toml_file(path, "scenario")
    except InputError as exc:
        problems.extend(f"{path}: {p}" for p in exc.problems)
        return False
    return isinstance(doc.get("expect"), list) and bool(doc["expect"])


def find_targets(paths, log=print) -> tuple:
    """(the scenarios with expectations among ``paths`` (see the module docstring), the
    problems of the files that could not be read: for ``check_targets`` to report with its
    own, every bad file at once)."""
    problems, targets, skipped, seen = [], [], [], set()
    for text in paths or builtin_names():
        path = Path(text)
        if path.is_dir():
            for f in sorted(path.rglob("*.toml")):
                if _once(str(f), seen):
                    known = len(problems)
                    if _has_expectations(f, problems):
                        targets.append(Target(str(f)))
                    elif len(problems) == known:           # read, and without expectations
                        skipped.append(str(f))
        elif _once(str(text), seen):
            targets.append(Target(str(text)))
    if skipped and log:
        log(f"{len(skipped)} .toml file(s) without [[expect]] skipped")
    return targets, problems


def _once(source: str, seen: set) -> bool:
    """Whether ``source`` names a scenario not in ``seen`` (the files met so far; a file named
    twice, by another spelling, by its built-in name, or given and found in a folder given,
    is one), which it then joins."""
    try:
        key = scenario_source(source).resolve()
    except InputError:           # said by check_targets, once
        key = source
    if key in seen:
        return False
    seen.add(key)
    return True


def check_targets(targets, update_golden: bool, unread=()) -> list:
    """Load and check every target against its FMUs (building them if needed); those with
    expectations, each with its name and expectations, the scenarios' warnings said on
    stderr. One InputError for every problem, with ``unread``, those of the files
    ``find_targets`` could not read."""
    problems, kept, empty = list(unread), [], []
    written: dict = {}          # golden path -> the scenarios that would write it (--update-golden)
    for t in targets:
        try:
            scn = load_scenario(t.source)
            if not update_golden:
                problems += [f"{scn.source or scn.name}: {p}" for p in missing_goldens(scn)]
            for path in {Path(golden_path(scn, e)).resolve() for e in scn.expectations if e.bound is Bound.GOLDEN}:
                written.setdefault(path, []).append(str(scn.source or scn.name))
            with open_system(scn, build=True) as system:
                from ..pipo.theory import model_warnings      # an actuator the theory takes as ideal, a gain
                warnings = scn.warnings + model_warnings(system)     # outside (0, 1): as run says them
        except InputError as exc:
            problems += [f"{exc.where or t.source}: {p}" for p in exc.problems]
            continue
        for w in warnings:          # as run and show say them, named by the file
            print(f"warning: {scn.source or scn.name}: {w}", file=sys.stderr)
        if scn.expectations:
            kept.append(Target(t.source, scn.name, scn.expectations))
        else:
            empty.append(str(t.source))
    if update_golden:
        problems += [f"{path}: the golden of {' and of '.join(names)}: --update-golden would write it from each "
                     "of their runs; give each scenario a golden of its own" for path, names in written.items()
                     if len(names) > 1]
    if problems:
        raise InputError(problems, "test")
    if not kept:
        raise InputError(f"{empty[0]}: no [[expect]] entries: nothing to test" if len(empty) == 1 else
                         "none of the scenarios given has expectations ([[expect]] entries)", "test")
    for source in empty:             # beside others that have some
        print(f"{source}: no [[expect]]; nothing to test", file=sys.stderr)
    return distinct_names(kept)


def distinct_names(targets) -> list:
    """The targets, those whose names clash (s.toml in two folders) named by their source as
    given, so that no two rows, progress lines or JUnit suites share a name."""
    clash = {n for n in (t.name for t in targets) if sum(1 for u in targets if u.name == n) > 1}
    return [Target(t.source, t.source if t.name in clash else t.name, t.expectations) for t in targets]


def save_goldens(scn, result) -> list:
    """Write every golden file the scenario's expectations name from this run; their paths."""
    paths = [golden_path(scn, e) for e in scn.expectations if e.bound is Bound.GOLDEN]
    return [str(save_golden(p, scn, result)) for p in dict.fromkeys(paths)]


def save_golden(path, scn, result) -> Path:
    """A golden file of a complete run (``cosim.golden.write_golden``)."""
    fmu_paths = {n: i["path"] for n, i in result.summary["instances"].items()}
    return write_golden(path, scn, fmu_paths, result.time, result.signals)


def run_report(result, scn, golden=None) -> list:
    """Lines for ``run``: the golden written (``--save-golden``) and the expectations."""
    lines = []
    if golden:
        if result.complete:
            lines.append(f"golden         {save_golden(golden, scn, result)} ({len(result.signals)} signals, "
                         "with the scenario's and the FMUs' digests)")
            reassess(scn, result)
        else:
            lines.append(f"golden         not written: the run is {result.summary['status']}")
    outcomes = result.summary.get("expectations") or []
    if outcomes:
        ok = sum(1 for e in outcomes if e["passed"])
        lines.append(f"expectations   {ok} of {len(outcomes)} passed" + ("" if ok == len(outcomes) else
                     " (summary.json has each; `pipo-cosim test` exits 1 on a failure)"))
        lines += [f"  FAIL {e['name']}: {e['message']}" for e in outcomes if not e["passed"]]
    return lines


def reassess(scn, result) -> None:
    """The expectations' outcomes again (after a golden file was written)."""
    if scn.expectations:
        s = result.summary
        s["expectations"] = assess_run(scn, result.time, result.signals, s, result.reference,
                                       {n: i["path"] for n, i in s["instances"].items()})


def run_target(source: str, fmus: str | None = None, update_golden: bool = False) -> dict:
    """One scenario run and assessed (in a worker): a JSON-ready dict, never raises."""
    if fmus:
        os.environ["PIPO_COSIM_FMU_DIR"] = fmus
    t0 = time.perf_counter()
    out = {"source": source, "started": _dt.datetime.now().isoformat(timespec="seconds"), "goldens": []}
    try:
        scn = load_scenario(source)
        result = simulate(scn, build=False, reference=uses_reference(scn.expectations))
        s = result.summary
        if update_golden and result.complete and any(e.bound is Bound.GOLDEN for e in scn.expectations):
            out["goldens"] = save_goldens(scn, result)
            reassess(scn, result)
        out.update(status=s["status"], error=s.get("error"), expectations=s.get("expectations", []))
    except PipoError as exc:
        out.update(status="error", error=str(exc), expectations=[])
    except Exception as exc:       # a bug: this scenario's row, never a lost report
        out.update(status="error", error=f"{type(exc).__name__}: {exc}", expectations=[])
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def _died(tag, exc) -> dict:
    return {"source": tag, "status": "error", "error": f"worker died: {type(exc).__name__}: {exc}",
            "expectations": [], "goldens": [], "wall_time_s": 0.0}


@dataclass
class Report:
    outcomes: list                   # one dict per scenario run, in the order given
    interrupted: bool = False

    @property
    def passed(self) -> bool:
        return not self.interrupted and bool(self.outcomes) and all(
            o["expectations"] and all(e["passed"] for e in o["expectations"]) for o in self.outcomes)


def run_tests(paths, workers: int | None = None, update_golden: bool = False, junit=None, log=print) -> Report:
    """Run and assess every target; an interrupt stops the runs and reports those finished."""
    try:
        found, unread = find_targets(paths, log)
        targets = check_targets(found, update_golden, unread)
    except InputError as exc:       # CI still finds a report: one error naming every problem
        if junit:
            write_junit(junit, [Suite("pipo-cosim test", [Case("the scenarios tested", "pipo-cosim", error=str(exc),
                                                                detail="\n".join(exc.problems))])])
        raise
    fmus = str(fmu_dir())
    done: dict = {}
    workers = min(workers or os.cpu_count() or 1, len(targets))
    if log:
        log(f"{len(targets)} scenario(s), {sum(len(t.expectations) for t in targets)} expectation(s), "
            f"{workers} worker(s)")

    def finish(source, outcome):
        done[source] = outcome
        if log and outcome["status"] != "interrupted":      # one the stop cut short is reported as not run
            log(progress_line(len(done), len(targets), _named(outcome, targets)))
    interrupted = False
    try:
        if workers <= 1:
            for t in targets:
                interrupts.check()
                finish(t.source, run_target(t.source, None, update_golden))
        else:
            run_in_pool([(t.source, run_target, (t.source, fmus, update_golden)) for t in targets], workers,
                        finish, _died)
    except KeyboardInterrupt:      # what finished is still reported
        interrupted = True
    stopped = [source for source, o in done.items() if o["status"] == "interrupted"]   # a run the stop cut short:
    for source in stopped:                                                               # not run, as those after it
        del done[source]
    interrupted = interrupted or bool(stopped)
    outcomes = [_named(done[t.source], targets) for t in targets if t.source in done]
    if junit:
        unrun = [Suite(t.name, [Case(distinct_name(e.name, e.index, [x.name for x in t.expectations]),
                                     junit_classname(t.name), skipped="not run: the test run was interrupted")
                                for e in t.expectations], properties={"source": t.source, "status": "not run"})
                 for t in targets if t.source not in done]
        write_junit(junit, junit_suites(outcomes) + unrun)
    return Report(outcomes, interrupted)


def _named(outcome: dict, targets) -> dict:
    t = next(t for t in targets if t.source == outcome["source"])
    return dict(outcome, name=t.name, expected=[e.name for e in t.expectations])


def progress_line(n: int, total: int, o: dict) -> str:
    passed = sum(1 for e in o["expectations"] if e["passed"])
    error = o.get("error") or ""
    said = f"run {o['status']}"
    state = "" if o["status"] == "complete" else f" ({error if error.startswith(said) else f'{said}: {error}'})"
    written = f"; rewrote {', '.join(o['goldens'])}" if o.get("goldens") else ""
    return (f"[{n}/{total}] {o['name']}: {passed} of {len(o['expected'])} expectation(s) passed"
            f"{state} in {o['wall_time_s']:.1f} s{written}")


def _value(e: dict) -> str:
    v = e.get("value")
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "true" if v else "false"
    unit = e.get("unit")
    return f"{v:.6g}" + (f" {unit}" if unit and unit != "-" else "") if isinstance(v, float) else str(v)


def table(outcomes) -> str:
    """One row per expectation: scenario, expectation, value, bound, result, time (s)."""
    rows = [("scenario", "expectation", "value", "bound", "result", "time")]
    for o in outcomes:
        when = f"{o['wall_time_s']:.1f} s"
        names = [e["name"] for e in o["expectations"]]
        for i, e in enumerate(o["expectations"], start=1):
            rows.append((o["name"], distinct_name(e["name"], e.get("index", i), names), _value(e), e["bound"],
                         "pass" if e["passed"] else "FAIL", when))
        if not o["expectations"]:
            rows += [(o["name"], name, "n/a", "", "ERROR", when) for name in o["expected"]]
    widths = [min(max(len(r[j]) for r in rows), 48) for j in range(6)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def failures(outcomes) -> list:
    """One line per failed expectation or scenario that did not run, and a note for a golden
    comparison that passed against a golden made from another scenario or other FMUs."""
    out = []
    for o in outcomes:
        if not o["expectations"]:
            out.append(f"ERROR {o['name']}: {o.get('error')}")
        names = [e["name"] for e in o["expectations"]]
        out += [f"FAIL {o['name']}: {distinct_name(e['name'], e.get('index', i), names)}: {e['message']}"
                for i, e in enumerate(o["expectations"], start=1) if not e["passed"]]
        out += [f"NOTE {o['name']}: {note}" for note in _origin_notes(o)]
    return out


def _origin_notes(o: dict) -> list:
    """"name: message" of each golden comparison of an outcome that passed against a golden
    made from another scenario or other FMUs (its message says so first)."""
    return [f"{e['name']}: {e['message']}" for e in o["expectations"]
            if e["passed"] and str(e.get("message", "")).startswith(ORIGIN_NOTE)]


def junit_classname(name: str) -> str:
    """A scenario's JUnit classname: ``pipo-cosim.`` and its name with the other dots as
    ``_`` (Jenkins and GitLab split a classname at its last dot into package and class:
    ``a/s.toml`` would be the class ``toml``)."""
    return "pipo-cosim." + name.replace(".", "_")


def junit_suites(outcomes) -> list:
    """One suite per scenario run; each case an expectation, named distinctly
    (``distinct_name``), the first carrying the run's own time (a CI that adds its cases'
    times, as GitLab does, then shows the time the scenario took)."""
    suites = []
    for o in outcomes:
        classname = junit_classname(o["name"])
        names = [e["name"] for e in o["expectations"]]
        if o["expectations"]:
            cases = [Case(distinct_name(e["name"], e.get("index", i), names), classname,
                          e.get("time_s", 0.0) + (o["wall_time_s"] if i == 1 else 0.0),
                          None if e["passed"] else e["message"],
                          detail=f"value {_value(e)}; bound {e['bound']}\n{e['message']}")
                     for i, e in enumerate(o["expectations"], start=1)]
        else:
            cases = [Case(name, classname, o["wall_time_s"] if i == 1 else 0.0,
                          error=f"the scenario did not run: {o.get('error')}")
                     for i, name in enumerate(o["expected"], start=1)]
        stamp = _dt.datetime.fromisoformat(o["started"]) if o.get("started") else None
        suites.append(Suite(o["name"], cases, o["wall_time_s"], stamp,
                            {"source": o["source"], "status": o["status"]},
                            out="\n".join([f"status {o['status']}" + (f"; rewrote {', '.join(o['goldens'])}"
                                                                      if o["goldens"] else "")] + _origin_notes(o)),
                            err=o.get("error") or ""))
    return suites

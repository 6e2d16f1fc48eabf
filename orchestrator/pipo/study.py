"""The PIPO study on top of the master: scenarios by name, systems with the study's checks.

``open_system`` is ``cosim.System`` with this project's FMUs found by name and the study's
checks run with the master's own, so every problem of a scenario is reported together:
the default analysis signal of a PIPO system (its plant's ``x1``), ``"mode:N"`` targets
(``targets``) and the actuator contract (``roles``).
"""
from __future__ import annotations

import contextlib
import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from components.pipo import N_MODES

from ..cosim import interrupts
from ..cosim.errors import InputError, PipoError
from ..cosim.fmu_access import KEPT_FMUS, open_fmu
from ..cosim.overrides import attributed_error, scenario_with_overrides
from ..cosim.results import recorded, remove_stale, run_facts, write_csv, write_summary
from ..cosim.run import run as cosim_run
from ..cosim.scenario import Scenario, read_scenario_file
from ..cosim.timing import phase
from ..cosim.system import System, open_files
from .builtin import fmu_resolver, scenario_source
from .checks import check_model_parameters, check_sample_periods
from .excitation import resolve_files
from .roles import CONTROLLER, check_actuators, default_analysis_signal, find_roles, loop_delay_of  # noqa: F401
from .roles import own_model, plant_dofs
from .summary import floor_table, modal_fit_summary, pipo_summary, reference_signals, small_problems
from .measures import assess_run, check_expectations
from .targets import resolve_mode_references
from .theory import run_warnings

CHECKS = (default_analysis_signal, resolve_mode_references, check_actuators, check_sample_periods, resolve_files,
          check_model_parameters)

CHECKS += (check_expectations,)     # last: the measures and signals expectations name


def open_system(scn, build: bool = True, log=None, keep: bool = False, checks=()) -> System:
    """The scenario resolved against its FMUs (building the built-in ones if ``build``),
    with the study's checks and the caller's (``checks``: a command's own options that need
    the FMUs); ``keep``: the FMUs stay extracted for the next system of this process
    (``fmu_access.KEPT_FMUS``: a sweep's points)."""
    try:
        return System(scn, resolve=fmu_resolver(build, log), checks=CHECKS + tuple(checks),
                      opener=KEPT_FMUS.open if keep else open_fmu)
    except InputError as exc:      # problems of overridden keys named by their overrides
        raise attributed_error(exc, scn.origins, exc.where) from None


@contextlib.contextmanager
def opened_files(scn, build: bool = True):
    """{instance: LoadedFmu} of a scenario's FMU files, opened once each and closed on
    leaving, for checks of a scenario that cannot be planned (one with
    ``deferred_problems``, which ``open_system`` raises); raises what ``open_system`` would
    for files that cannot be opened."""
    with contextlib.ExitStack() as stack:
        try:
            _, loaded = open_files(scn, fmu_resolver(build, None), open_fmu, stack, str(scn.source or scn.name))
        except InputError as exc:
            raise attributed_error(exc, scn.origins, exc.where) from None
        yield loaded


def read_document(name_or_path, readers=None) -> tuple:
    """(document dict, name, source path) of a scenario by built-in name or path.

    ``readers``: {suffix: read(path) -> document} for other formats (the SSP reader)."""
    source = scenario_source(name_or_path)
    read = (readers or {}).get(source.suffix.lower(), read_scenario_file)
    return read(source), source.stem, source


OVERRIDE_MAPPINGS = ("set", "steps", "delays", "instance_keys")     # each a {key: value} mapping
OVERRIDES = OVERRIDE_MAPPINGS + ("stop_time", "algorithm", "output_interval", "output_variables", "analysis_start")


def load_scenario(name_or_path="sdof-paper", readers=None, strict_times: bool = False, **overrides):
    """Read, override and check a scenario (``cosim.overrides.scenario_with_overrides``);
    an override that is no keyword of ``cosim.overrides.apply``, or a mapping given as
    something else, is a TypeError naming it."""
    _check_override_types(overrides)
    doc, name, source = read_document(name_or_path, readers)
    return scenario_with_overrides(doc, name, source, strict_times=strict_times, **overrides)


def _check_override_types(overrides: dict) -> None:
    import difflib
    from collections.abc import Mapping
    for key, value in overrides.items():
        if key == "label":
            continue
        if key not in OVERRIDES:
            near = difflib.get_close_matches(key, OVERRIDES, n=1)
            raise TypeError(f"load_scenario: no override {key!r}" + (f" (did you mean {near[0]!r}?)" if near else "")
                            + f"; the overrides: {', '.join(OVERRIDES)}")
        if key in OVERRIDE_MAPPINGS and value is not None and not isinstance(value, Mapping):
            raise TypeError(f"load_scenario: {key}= takes a mapping ({{'instance.variable': value}}), got "
                            f"{type(value).__name__} {value!r:.60}")
        if key == "output_variables" and isinstance(value, str):
            raise TypeError(f"load_scenario: output_variables= takes a list of patterns, got the string {value!r} "
                            f"(write [{value!r}])")


def roles_of(system):
    return find_roles(system.scn, system.loaded)


def is_source_path(name_or_path) -> bool:
    return Path(str(name_or_path)).suffix.lower() in (".toml", ".ssp", ".ssd")


@dataclass
class Result:
    """Outcome of a run: ``time`` (s), ``signals`` {"instance.variable": array},
    ``reference`` (same keys, or None), ``summary`` (dict, as summary.json),
    ``uncontrolled`` (the same plant without control: the linear model's response, or a
    second co-simulation's signals, ``compare_uncontrolled``; or None) and ``scenario``."""

    time: np.ndarray
    signals: dict
    reference: dict | None
    summary: dict
    steps: dict = field(default_factory=dict)
    uncontrolled: dict | None = None
    scenario: object = None

    def __getitem__(self, name):
        return self.signals[name]

    @property
    def complete(self) -> bool:
        return self.summary.get("status") == "complete"

    def to_dataframe(self):
        """The recorded signals as a pandas DataFrame indexed by time (s). pandas is not a
        dependency of this project: install it to use this."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Result.to_dataframe() needs pandas, which pipo-cosim does not install: "
                              "pip install pandas") from None
        frame = pd.DataFrame({name: np.asarray(v) for name, v in self.signals.items()},
                             index=pd.Index(np.asarray(self.time), name="time"))
        return frame

    def plot(self, path=None, signals=None):
        """The run's plot (``plots.plot_result``): written to ``path`` (PNG) and the note
        (None when drawn) returned; without a path, the matplotlib Figure."""
        from .plots import plot_result
        with phase("plot"):
            return plot_result(self, path, signals)

    def save(self, out_dir, plot: bool = True, signals=None, record: str = "both", helper=None,
             drawing=None) -> str | None:
        """results.csv and summary.json in ``out_dir`` (made if missing), and plot.png
        unless ``plot`` is false; returns a note when no plot was drawn. ``record``: the
        columns of results.csv, "both", "outputs" or "inputs" (``cosim.results.recorded``).
        ``helper`` (a ``cosim.helper.Helper``): the plot is drawn there, then the last rows
        of results.csv formatted, while the first are written here (here if that fails).
        ``drawing``: the helper's job already drawing this result's plot into ``out_dir``
        (``EarlyPlot``), waited for instead of asking for another."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        inputs = [c.dst for c in self.scenario.connections] if self.scenario is not None else []
        if not plot and drawing is not None:
            drawing.cancel()
            drawing = None
        if plot and helper is not None and drawing is None:
            drawing = helper.submit(Result.plot, self, out_dir / "plot.png", signals)   # plots imported there
        with phase("files"):
            keep = [self.scenario.analysis_signal] if self.scenario is not None and self.scenario.analysis_signal else []
            write_csv(out_dir / "results.csv", self.time, recorded(self.signals, inputs, record, keep), helper=helper)
            write_summary(out_dir / "summary.json", self.summary)
        note = self._plotted(out_dir, plot, signals, drawing)
        if note is not None and remove_stale(out_dir, ("plot.png",), ()):      # not this run's: an earlier one's
            note += "; the folder's earlier plot.png removed"
        return note

    def _plotted(self, out_dir: Path, plot: bool, signals, drawing) -> str | None:
        """plot.png drawn (None) or the note saying why not (``save``)."""
        if not plot:
            return "no plot: --no-plot"
        if drawing is not None:
            from ..cosim.helper import HelperFailed
            with phase("plot"):
                try:
                    return drawing.result()
                except HelperFailed:
                    pass          # drawn here instead
        return self.plot(out_dir / "plot.png", signals)


LINEAR_UNCONTROLLED = "linear model: the continuous plant without control (every g_i = 0)"


class EarlyPlot:
    """A ``summarize(drawing=...)`` that hands the plot of a run to ``helper`` (a
    ``cosim.helper.Helper``) as soon as the result holds what the plot reads: the helper
    draws it into ``out_dir / "plot.png"`` while this process makes the modal fit, the
    expectations and the files. ``job`` is then the helper's work (for ``Result.save``;
    None where the folder cannot be made: ``save`` says why). ``warming``: the helper's
    warm-up job (``plots.warm``), skipped if it has not started by then."""

    def __init__(self, helper, out_dir, signals=None, warming=None):
        self.helper, self.out_dir, self.signals, self.job = helper, Path(out_dir), signals, None
        self.warming = warming

    def __call__(self, result) -> None:
        if self.warming is not None:
            self.warming.cancel()
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError:
            return
        self.job = self.helper.submit(Result.plot, result, self.out_dir / "plot.png", self.signals)


REFERENCE_NOT_SOLVED = ("the reference was not solved on this run's output grid (a loop too stiff, or a ground "
                        "motion too fast for it)")
REFERENCE_STOPPED = "the reference was not made: the command was stopped while its helper process made it"


def summarize(system, run, reference: bool = True, theory=True, ahead=None, drawing=None) -> Result:
    """The Result of a finished co-simulation: the master's facts, and the study's where
    it recognises the system (the continuous reference and the uncontrolled response only
    if asked, for a PIPO loop, and when the run was not interrupted; ``theory``: the
    analysis made before the run, to share, see ``summary.pipo_summary``; ``ahead``: an
    ``ahead.Ahead`` that has the theory and the references worked out already).
    ``drawing(result)``: called as soon as the Result holds all that its plot reads, before
    the modal fit and the expectations (``run`` hands the plot to its helper process then);
    the result it is given is a copy, without those two."""
    loop = reference and not run.interrupted and roles_of(system).loop
    if ahead is not None and theory is True:
        theory = ahead.theory()
    with phase("reference"), small_problems():
        ref = _reference(system, run, ahead, True) if loop else None
    summary = run_facts(system.scn, system, run)
    summary.update(pipo_summary(system, run, ref, theory, fit=drawing is None))
    said = list(dict.fromkeys(list(system.scn.warnings) + run_warnings(system)))
    if said:        # what run prints before it steps, for a script or CI that reads summary.json
        summary["warnings"] = said
    if loop and ref is None:        # said where it is missed
        summary["reference_not_made"] = REFERENCE_STOPPED if ahead is not None and ahead.stopped else \
            REFERENCE_NOT_SOLVED
    result = Result(run.time, run.signals, ref, summary, run.steps, scenario=system.scn)
    free = None
    if loop:
        with phase("reference"), small_problems():
            free = _reference(system, run, ahead, False)
    if ahead is not None:
        ahead.finish()
    early = dataclasses.replace(result, summary=dict(summary))
    if free is not None:
        attach_uncontrolled(early, free, LINEAR_UNCONTROLLED, plant_dofs(system.loaded[roles_of(system).plant]))
    if drawing is not None:
        drawing(early)
        if summary.get("modal_fit", False) is None:
            summary["modal_fit"] = modal_fit_summary(system, run, summary.get("theory"))
    if system.scn.expectations:
        summary["expectations"] = assess_run(system.scn, run.time, run.signals, summary, ref, system.paths)
    if early.uncontrolled is not None:          # last in summary.json, as the expectations cannot see it
        result.uncontrolled, summary["uncontrolled"] = early.uncontrolled, early.summary["uncontrolled"]
    return result


class AnalysisError(PipoError):
    """The study's analysis of a run that was recorded failed (a fault of this project's
    code, or a signal it cannot read): ``result`` holds the run as the master recorded it,
    its signals and the master's facts (``cosim.results.run_facts``) with ``analysis_error``,
    so that the caller can keep it (``run`` writes its results.csv and summary.json)."""

    exit_code = 1

    def __init__(self, message: str, result: "Result"):
        super().__init__(message)
        self.result = result

    def __reduce__(self):           # pickled whole (a pool worker's exception)
        return type(self), (str(self), self.result)


def summarized(system, run, *args, **kwargs) -> Result:
    """``summarize``; a fault in it other than a ``PipoError`` (bad input, a simulation's
    own error: raised as they are) becomes an ``AnalysisError`` that carries the run."""
    try:
        return summarize(system, run, *args, **kwargs)
    except PipoError:
        raise
    except Exception as exc:
        message = f"the analysis of the run failed: {type(exc).__name__}: {exc}"
        summary = _facts(system, run)
        summary["analysis_error"] = message
        raise AnalysisError(message, Result(run.time, run.signals, None, summary, run.steps,
                                            scenario=system.scn)) from exc


def _facts(system, run) -> dict:
    """``run_facts``, or the least of them where those fail too."""
    try:
        return run_facts(system.scn, system, run)
    except Exception:
        return {"scenario": system.scn.name, "status": run.status, "incomplete": run.status != "complete",
                "error": run.error, "signals": list(run.signals), "wall_time_s": run.wall_time_s, "steps": run.steps}


def _reference(system, run, ahead, controlled: bool):
    if ahead is not None:
        return ahead.reference(run.time, run.signals, controlled)
    return reference_signals(system, run.time, run.signals, controlled)


def attach_uncontrolled(result: Result, signals: dict, source: str, floors: int) -> None:
    """Keep ``signals`` (the uncontrolled response, on the run's time) on the result and
    their peak and RMS per floor in ``summary["uncontrolled"]``."""
    plant = (result.summary.get("analysis") or {}).get("signal", "").split(".", 1)[0]
    start = ((result.summary.get("analysis") or {}).get("start")) or 0.0
    t = signals.get("time", result.time)
    result.uncontrolled = signals
    result.summary["uncontrolled"] = {"source": source, "floors": floor_table(t, signals, plant, floors, start)}


def without_control(scn, loaded: dict):
    """A copy of a checked scenario with every PIPO gain g_i of every controller set to 0
    (``loaded``: its opened FMUs, {instance: LoadedFmu}; a controller is one of this
    project's by its model, ``roles.own_model``, whatever its file is named)."""
    other = copy.deepcopy(scn)
    for name, inst in other.instances.items():
        if name in loaded and own_model(loaded[name]) == CONTROLLER:
            inst.parameters.update({f"g{i}": 0.0 for i in range(1, N_MODES + 1)})
    return other


def compare_uncontrolled(result: Result, other: Result) -> None:
    """Make a second co-simulation of the scenario without control (``without_control``)
    the result's uncontrolled response."""
    plant = (result.summary.get("analysis") or {}).get("signal", "").split(".", 1)[0]
    floors = sum(1 for k in other.signals if k.startswith(f"{plant}.x") and k[len(plant) + 2:].isdigit())
    attach_uncontrolled(result, dict(other.signals, time=other.time),
                        f"co-simulation with every g_i = 0 ({other.summary.get('status')})", floors)


def simulate(scn, progress=None, build=True, log=None, tee=None, reference: bool = True,
             uncontrolled: bool = False, theory=True, system=None, ahead=None, drawing=None) -> Result:
    """Co-simulate a checked scenario and summarise it (see ``summarize``); an interrupted
    run is summarised too, with the request held meanwhile. ``uncontrolled``: also
    co-simulate it without control and compare (``compare_uncontrolled``). ``system``: the
    scenario already opened (``open_system``), run on and left open; else it is opened and
    closed here. ``ahead``: the summary's theory and references, asked for before the run
    (``ahead.Ahead``, of ``system``). ``drawing``: see ``summarize``; with ``uncontrolled``,
    called with the compared result at the end (its plot shows the second co-simulation).
    A fault in the analysis raises ``AnalysisError`` with the run as it was recorded (with
    ``uncontrolled``: this run, whichever analysis failed)."""
    if not isinstance(scn, Scenario):
        raise TypeError(f"simulate: a Scenario (load_scenario(name or path)) is needed, got {type(scn).__name__} "
                        f"{scn!r:.60}")
    if system is not None and system.scn is not scn:
        raise ValueError(f"simulate: the System given is that of scenario '{system.scn.name}' (another Scenario "
                         "object): open the System of the scenario to run, or leave system out")
    if system is not None and system.closed:
        raise ValueError("simulate: the System given is closed: open it again (api.System(scn)) or leave system out")
    with interrupts.guarded() as handled:
        result = _simulate(scn, progress, build, log, tee, reference, uncontrolled, theory, system, ahead, drawing)
    if handled and result.summary.get("status") == "interrupted":
        raise interrupts.Interrupted(result)
    return result


def _simulate(scn, progress=None, build=True, log=None, tee=None, reference=True, uncontrolled=False, theory=True,
              system=None, ahead=None, drawing=None) -> Result:
    early = None if uncontrolled else drawing
    own = system is None
    if own:
        with phase("setup"):
            system = open_system(scn, build=build, log=log)
    try:
        with phase("loop"):
            run = cosim_run(system, progress, tee)
        with interrupts.held():
            result = summarized(system, run, reference, theory, ahead, early)
    finally:
        if own:
            with phase("setup"):
                system.close()
    if uncontrolled and not run.interrupted:
        try:
            compare_uncontrolled(result, _simulate(without_control(scn, system.loaded), build=build, log=log,
                                                   reference=False))
        except AnalysisError as exc:
            raise AnalysisError(f"the run without control: {exc}", result) from exc
    if drawing is not None and early is None:
        drawing(dataclasses.replace(result, summary=dict(result.summary)))
    return result

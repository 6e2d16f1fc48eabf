"""Python API: load a scenario (with overrides), simulate it, get arrays and a summary.

>>> from orchestrator import load_scenario, simulate
>>> scn = load_scenario("sdof-paper", set={"controller.g1": 0.2})      # doctest: +SKIP
>>> result = simulate(scn)                                             # doctest: +SKIP
>>> result["plant.x1"], result.summary["damping_ratio"]                # doctest: +SKIP

This module and ``cli`` wire the layers together: the general master (``cosim``) runs the
FMUs, the PIPO study (``pipo``) adds its summary for systems it recognises, ``interop``
reads SSP archives.
"""
from __future__ import annotations

from pathlib import Path

from .cosim.errors import COMMAND_LINE, InputError
from .interop import READERS
from .pipo import study
from .pipo.study import AnalysisError, Result, summarize  # noqa: F401  (the API's result type, its fault)


KEYWORDS = "load_scenario's overrides"     # where problems of the overrides are, said to a script


def keyword_label(kind: str, target: str, value) -> str:
    """An override as a script gives it to ``load_scenario``: ``set={'controller.g1': 0.2}``,
    ``stop_time='2'`` (the command line's are ``--set controller.g1=0.2``)."""
    if kind == "instance_keys":
        inst, key = target.split(".", 1)
        return f"instance_keys={{{inst!r}: {{{key!r}: {value!r}}}}}"
    if kind in study.OVERRIDE_MAPPINGS:
        return f"{kind}={{{target!r}: {value!r}}}"
    return f"{kind}={value!r}"


def _as_keywords(by_keywords: bool, exc: InputError) -> InputError:
    """``exc`` blamed on the keywords of ``load_scenario`` where it blames the command line,
    for a scenario whose overrides are named by ``keyword_label`` (``by_keywords``)."""
    if not by_keywords or COMMAND_LINE not in (exc.where or ""):
        return exc
    where = exc.where.replace(f"the {COMMAND_LINE}", KEYWORDS).replace(COMMAND_LINE, KEYWORDS)
    return InputError(exc.problems, where)


def load_scenario(name_or_path="sdof-paper", **overrides):
    """Read, override (see ``cosim.overrides.apply_overrides``) and check a scenario: a
    ``Scenario``. Built-in names, ``.toml`` files and SSP archives (``.ssp``, ``.ssd``).
    A file whose problems leave something to check against its FMUs is returned with them
    in ``deferred_problems`` (its bad times None): ``System`` raises them all together, with
    those the FMUs find. Problems of the overrides name them as given here
    (``keyword_label``: ``set={'controller.gain1': 0.2}``), blamed on ``KEYWORDS``."""
    overrides.setdefault("label", keyword_label)
    try:
        scn = study.load_scenario(name_or_path, readers=READERS, **overrides)
    except InputError as exc:
        raise _as_keywords(overrides["label"] is keyword_label, exc) from None
    scn.named_by_keywords = overrides["label"] is keyword_label       # for System and simulate's problems
    return scn


def read_document(name_or_path) -> tuple:
    """(document, name, source) of a scenario by name or path, any format."""
    return study.read_document(name_or_path, readers=READERS)


def System(scn, build=True, log=None, checks=()):
    """The scenario resolved against its FMUs, with the study's checks and ``checks``
    (``(scn, loaded) -> [problem, ...]``, said with the rest): a ``cosim.System``."""
    try:
        return study.open_system(scn, build=build, log=log, checks=checks)
    except InputError as exc:
        raise _as_keywords(getattr(scn, "named_by_keywords", False), exc) from None


def simulate(scn, progress=None, build=True, log=None, tee=None, uncontrolled=False, theory=True,
             system=None, ahead=None, drawing=None) -> Result:
    """Run a checked scenario. Faults and interrupts end the run early but keep what was
    recorded: ``summary["status"]`` is then "failed" or "interrupted" with ``error``; a
    fault in the analysis after the loop raises ``AnalysisError``, whose ``result`` is the
    run as recorded.
    ``tee(sink, system)``: a recorder to use in place of the run's own (it must call that
    one), to see each row as it is recorded. ``uncontrolled``: also co-simulate the
    scenario with every PIPO gain 0 and keep it as the uncontrolled response (else the
    linear model's is kept). ``theory``: the linear analysis already made for this run
    (``pipo.summary.theory_of``), kept in the summary instead of making it again. ``system``:
    the scenario's ``System``, already open, to run on (it stays open). ``ahead``: its
    theory and references asked of a helper process before the run (``pipo.ahead.Ahead``).
    ``drawing(result)``: called once the result holds all its plot reads, before the modal
    fit (``pipo.study.EarlyPlot`` hands the plot to a helper process then)."""
    try:
        return study.simulate(scn, progress, build, log, tee, uncontrolled=uncontrolled, theory=theory, system=system,
                              ahead=ahead, drawing=drawing)
    except InputError as exc:
        raise _as_keywords(getattr(scn, "named_by_keywords", False), exc) from None


def write_all(out_dir: Path, result: Result, scn, plot: bool = True, signals=None, record: str = "both",
              helper=None, drawing=None) -> str | None:
    """results.csv and summary.json always; plot.png when there is something to plot
    (``Result.save``; ``signals``: glob patterns of the signals to draw; ``record``: the
    columns of results.csv; ``helper``: a helper process to draw in; ``drawing``: its job
    already drawing the plot, ``pipo.study.EarlyPlot.job``). Returns a note when no plot
    was drawn."""
    if result.scenario is None:
        result.scenario = scn
    return result.save(Path(out_dir), plot=plot, signals=signals, record=record, helper=helper, drawing=drawing)

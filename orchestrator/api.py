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

from .interop import READERS
from .pipo import study
from .pipo.study import AnalysisError, Result, summarize  # noqa: F401  (the API's result type, its fault)


def load_scenario(name_or_path="sdof-paper", **overrides):
    """Read, override (see ``cosim.overrides.apply_overrides``) and check a scenario: a
    ``Scenario``. Built-in names, ``.toml`` files and SSP archives (``.ssp``, ``.ssd``).
    A file whose problems leave something to check against its FMUs is returned with them
    in ``deferred_problems`` (its bad times None): ``System`` raises them all together, with
    those the FMUs find."""
    return study.load_scenario(name_or_path, readers=READERS, **overrides)


def read_document(name_or_path) -> tuple:
    """(document, name, source) of a scenario by name or path, any format."""
    return study.read_document(name_or_path, readers=READERS)


def System(scn, build=True, log=None, checks=()):
    """The scenario resolved against its FMUs, with the study's checks and ``checks``
    (``(scn, loaded) -> [problem, ...]``, said with the rest): a ``cosim.System``."""
    return study.open_system(scn, build=build, log=log, checks=checks)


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
    return study.simulate(scn, progress, build, log, tee, uncontrolled=uncontrolled, theory=theory, system=system,
                          ahead=ahead, drawing=drawing)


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

"""pipo-cosim orchestrator: a general multi-rate FMI 2.0 co-simulation master, with the PIPO
study on top.

Layers, each a sub-package; imports run only downwards (tests/test_layers.py checks them):

- ``cosim``: the general master: scenario schema (``scenario``), exact clock (``timebase``),
  FMU calls (``fmu_access``, the only module that calls FMUs, through the C API as ``fmi2``
  declares it; model descriptions read by ``model_description``), port checks and the plan
  (``system``), stepping (``algorithm``, ``reads``), schedule probes (``probes``,
  ``loopdelay``), one run (``run``), result files and figures (``results``, ``figures``),
  overrides, interrupts, errors. Imports the standard library and numpy only.
- ``pipo``: the PIPO study: roles of its FMUs, built-in FMUs and scenarios, targets, the
  linear model, stability, delay, the sampled loop, the scipy reference, damping estimates,
  the theory report, the run summary and plot. Imports ``cosim`` and ``components``.
- ``studies``: the ``sweep``, ``paper`` and ``bench`` commands. Imports ``pipo``, ``cosim``,
  ``interop``.
- ``interop``: SSP export and import, other masters (Ecos, libcosim). Imports ``cosim``.
- ``api``, ``cli``, ``isolate``: the top, wiring the layers together.
"""
import time as _time

STARTED = _time.perf_counter()   # when this package began loading: a command's "import" time starts here


def __getattr__(name):
    """``from orchestrator import load_scenario, simulate`` loads the API on first use only,
    so the command line (``orchestrator.cli``) starts without numpy, fmpy or scipy."""
    if name in ("load_scenario", "simulate"):
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'orchestrator' has no attribute {name!r}")

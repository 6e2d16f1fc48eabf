"""pipo-cosim orchestrator: a multi-rate FMI 2.0 co-simulation master on fmpy.

Layers, one module each: ``timebase`` (exact integer clock), ``scenario`` (the TOML system
description and its checks), ``fmu_access`` (the only module that calls FMUs), ``system``
(port checks against the model descriptions), ``algorithm`` (the multi-rate stepping),
``recorder`` (observers), ``loopdelay``, ``reference`` (monolithic scipy closed loop),
``analysis`` (damping estimates), ``api`` (load + simulate for notebooks), ``results``
(files) and ``cli``.
"""
from .api import load_scenario, simulate  # noqa: F401

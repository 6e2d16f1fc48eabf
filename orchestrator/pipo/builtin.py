"""This project's own FMUs and scenarios, found by name.

An instance's ``fmu = "Plant1DOF"`` names a built FMU (rebuilt from ``components/`` when
missing or older than its sources); ``fmu = "path/to/X.fmu"`` is a file, as for the master.
A scenario name such as ``sdof-paper`` is a file of ``scenarios/``.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from components import build as builder

from ..cosim.errors import InputError
from ..cosim.scenario import closest

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


def fmu_dir() -> Path:
    """Where built FMUs live: $PIPO_COSIM_FMU_DIR, the checkout's fmus/, or the cache folder's
    ``fmus`` (``cosim.extracted.cache_root``)."""
    env = os.environ.get("PIPO_COSIM_FMU_DIR")
    if env:
        return Path(env)
    if (builder.REPO_FMU_DIR.parent / "pyproject.toml").is_file():
        return builder.REPO_FMU_DIR
    from ..cosim.extracted import cache_root
    return cache_root() / "fmus"


def is_fmu_path(spec: str) -> bool:
    return spec.lower().endswith(".fmu") or "/" in spec or os.sep in spec


def fmu_resolver(build: bool = True, log=None):
    """``resolve(spec, base_dir) -> Path`` for ``cosim.System``: built FMUs by model name."""
    def resolve(spec: str, base_dir: Path) -> Path:
        if is_fmu_path(spec):
            from ..cosim.system import resolve_path     # here: `list` reads scenarios without the master
            return resolve_path(spec, base_dir)
        known = builder.known_names()
        if spec not in known:
            plant = re.fullmatch(r"Plant(\d+)DOF", spec)
            hint = f" (a plant has 1 to {builder.MAX_DOFS} floors: Plant1DOF to Plant{builder.MAX_DOFS}DOF)" if plant \
                else closest(spec, known)
            beside = Path(base_dir) / f"{spec}.fmu"
            if beside.is_file():            # the user's own FMU, named without its file's suffix
                raise InputError(f"fmu = '{spec}' is neither a built FMU nor a path to a .fmu file; {beside} is "
                                 f"beside the scenario: write fmu = \"{spec}.fmu\"")
            raise InputError(f"fmu = '{spec}' is neither a built FMU{hint} nor a path to a .fmu file")
        out = fmu_dir()
        if build:
            builder.ensure_built(out, [spec], log=log)
        return out / f"{spec}.fmu"
    return resolve


def builtin_names() -> list:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def builtin_hint(path: Path) -> str:
    """Where a missing file's name is a built-in scenario's, how to name that one; else ""."""
    return f"the built-in '{path.stem}' is named without a folder or .toml" \
        if (SCENARIO_DIR / f"{path.stem}.toml").is_file() else ""


def scenario_source(name_or_path) -> Path:
    """A built-in scenario by name, or a path to a scenario file (.toml, .ssp, .ssd): a
    name is a path when it ends so, holds a "/", or names a file here (a folder of the same
    name, such as a run's output, does not hide the built-in scenario)."""
    text = str(name_or_path)
    path = Path(text)
    if path.suffix.lower() in (".toml", ".ssp", ".ssd") or path.is_file() or "/" in text:
        if path.is_dir():
            raise InputError(f"scenario {text!r} is a folder, not a scenario file (.toml, .ssp, .ssd)")
        if not path.is_file():
            hint = builtin_hint(path)
            raise InputError(f"scenario file {text!r} does not exist" + (f" ({hint})" if hint else ""))
        return path
    builtin = SCENARIO_DIR / f"{text}.toml"
    if not builtin.is_file():
        here = f" ('{text}' here is a folder; a scenario is a .toml, .ssp or .ssd file)" if path.is_dir() else ""
        raise InputError(f"no built-in scenario '{text}'{closest(text, builtin_names())}{here}; "
                         f"built-in: {', '.join(builtin_names())}")
    return builtin

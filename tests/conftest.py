"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from components.build import build_fmus, fmu_names


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmus")
    build_fmus(out, dofs=(1, 2, 3))
    old = os.environ.get("PIPO_COSIM_FMU_DIR")
    os.environ["PIPO_COSIM_FMU_DIR"] = str(out)
    yield out
    if old is None:
        os.environ.pop("PIPO_COSIM_FMU_DIR", None)
    else:
        os.environ["PIPO_COSIM_FMU_DIR"] = old


@pytest.fixture(scope="session")
def fmu_paths(fmu_dir):
    return {name: fmu_dir / f"{name}.fmu" for name in fmu_names((1, 2, 3))}


@pytest.fixture(scope="session", autouse=True)
def private_cache(tmp_path_factory):
    """The tests' own cache folder (extracted FMUs and SSP archives, ``cosim.extracted``), for
    this process and the commands it starts, unless one is set for the run."""
    if os.environ.get("PIPO_COSIM_CACHE"):
        yield Path(os.environ["PIPO_COSIM_CACHE"])
        return
    folder = tmp_path_factory.mktemp("cache")
    os.environ["PIPO_COSIM_CACHE"] = str(folder)
    yield folder
    os.environ.pop("PIPO_COSIM_CACHE", None)

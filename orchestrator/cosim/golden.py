"""Golden results: a run's recorded signals stored, and later runs compared with them.

A golden file is a ``results.csv`` (``time``, then one column per recorded signal, 17
significant digits, so it reads back bit for bit) preceded by ``#`` lines naming what made
it: the scenario's digest and each instance's FMU digest. A plain ``results.csv`` is a
golden file without them.

Digests are SHA-256: of the scenario as run (``scenario_document`` written by ``to_toml``,
expectations left out), and of an FMU's content: every archive member, with the
``modelDescription.xml`` attributes that change on every build (``guid``,
``generationDateAndTime``) left out, so rebuilding the same sources gives the same digest.
A comparison with a golden made from another scenario or other FMUs says so first.
"""
from __future__ import annotations

import fnmatch
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .results import write_csv
from .scenario import scenario_document, to_toml

MAGIC = "# pipo-cosim golden result"
_VOLATILE = re.compile(rb'\s(?:guid|generationDateAndTime)="[^"]*"')


def scenario_digest(scn) -> str:
    import hashlib          # here: a run without a golden expectation never loads OpenSSL (3-4 ms)
    return hashlib.sha256(to_toml(scenario_document(scn)).encode("utf-8")).hexdigest()


def fmu_digest(path) -> str:
    """SHA-256 of an FMU's content, without its per-build GUID and date."""
    import hashlib
    h = hashlib.sha256()
    with zipfile.ZipFile(path) as z:
        for name in sorted(z.namelist()):
            data = z.read(name)
            if name == "modelDescription.xml":
                data = _VOLATILE.sub(b"", data)
            h.update(name.encode("utf-8") + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()


def fmu_digests(scn, fmu_paths: dict) -> dict:
    """{instance: "MODEL sha256"} for the instances whose FMU file exists."""
    out = {}
    for name, inst in scn.instances.items():
        path = fmu_paths.get(name)
        if path is not None and Path(path).is_file():
            out[name] = f"{inst.fmu} {fmu_digest(path)}"
    return out


def write_golden(path, scn, fmu_paths: dict, time, signals: dict) -> Path:
    """Write a golden file of a run (atomically); returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = [MAGIC, f"# scenario {scn.name} {scenario_digest(scn)}"]
    header += [f"# fmu {name} {digest}" for name, digest in fmu_digests(scn, fmu_paths).items()]
    write_csv(path, time, signals, header_lines=header)
    return path


@dataclass
class Golden:
    time: np.ndarray
    signals: dict
    scenario: str | None             # "name digest"
    fmus: dict                       # {instance: "MODEL digest"}


def read_golden(path) -> Golden:
    """Raise OSError or ValueError (with the reason) for a file that is not a results table."""
    path = Path(path)
    scenario, fmus, header = None, {}, None
    with open(path, encoding="utf-8") as fh:
        skip = 0
        for line in fh:
            skip += 1
            if line.startswith("# scenario "):
                scenario = line[len("# scenario "):].strip()
            elif line.startswith("# fmu "):
                inst, _, digest = line[len("# fmu "):].strip().partition(" ")
                fmus[inst] = digest
            elif not line.startswith("#"):
                header = line.strip().split(",")
                break
    if not header or header[0] != "time":
        raise ValueError("no 'time,...' header line")
    data = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2)
    if data.shape[1] != len(header):
        raise ValueError(f"{data.shape[1]} columns of numbers under a header of {len(header)}")
    return Golden(data[:, 0], {n: data[:, j] for j, n in enumerate(header[1:], start=1)}, scenario, fmus)


ORIGIN_NOTE = "the golden was made from "      # how a comparison says, first, that its golden came from elsewhere


def provenance_notes(golden: Golden, scn, fmu_paths: dict) -> list:
    """Sentences saying where the golden was made from something else than this run."""
    if not golden.scenario and not golden.fmus:
        return ["the golden records no digests (a plain results.csv)"]
    notes = []
    if golden.scenario:
        name, _, digest = golden.scenario.rpartition(" ")
        mine = scenario_digest(scn)
        if digest != mine:
            notes.append(f"{ORIGIN_NOTE}another scenario ('{name}' {digest[:12]}, this run "
                         f"'{scn.name}' {mine[:12]})")
    current = fmu_digests(scn, fmu_paths)
    changed = [f"{n} ({current[n].partition(' ')[0]})" for n in current
               if n in golden.fmus and golden.fmus[n] != current[n]]
    if changed:
        notes.append(f"{ORIGIN_NOTE}other FMUs: {', '.join(changed)}")
    return notes


def tolerance_for(signal: str, rtol: float, atol: float, tolerances) -> tuple:
    """(rtol, atol) of a signal: the first glob of ``tolerances`` it matches, else the defaults."""
    for glob, r, a in tolerances:
        if fnmatch.fnmatchcase(signal, glob):
            return r, a
    return rtol, atol


@dataclass
class Comparison:
    passed: bool
    largest: float | None            # largest |run - golden| over every compared signal
    message: str


def compare(golden: Golden, time, signals: dict, rtol=0.0, atol=0.0, tolerances=()) -> Comparison:
    """Every signal of the golden and of the run, on the same time grid."""
    time = np.asarray(time, float)
    if len(time) != len(golden.time) or not np.allclose(time, golden.time, rtol=0, atol=1e-12):
        last = f"{golden.time[-1]:.9g} s" if len(golden.time) else "-"
        return Comparison(False, None, f"the time grids differ: the golden has {len(golden.time)} rows up to "
                                       f"{last}, the run {len(time)} up to {time[-1] if len(time) else 0:.9g} s")
    problems, worst, largest = [], None, 0.0
    for name in [n for n in golden.signals if n not in signals]:
        problems.append(f"'{name}' is in the golden but not recorded by the run")
    for name in [n for n in signals if n not in golden.signals]:
        problems.append(f"'{name}' is recorded but not in the golden")
    differing = 0
    for name, ref in golden.signals.items():
        if name not in signals:
            continue
        r, a = tolerance_for(name, rtol, atol, tolerances)
        diff = np.abs(np.asarray(signals[name], float) - ref)
        diff = np.where(np.isnan(diff), np.inf, diff)
        largest = max(largest, float(np.max(diff)) if len(diff) else 0.0)
        excess = diff - (a + r * np.abs(ref))
        if len(diff) and np.max(excess) > 0:
            differing += 1
            i = int(np.argmax(diff))
            if worst is None or diff[i] > worst[1]:
                worst = (name, float(diff[i]), float(time[i]), a + r * abs(float(ref[i])))
    if worst is not None:
        name, d, t, allowed = worst
        problems.insert(0, f"{differing} of {len(golden.signals)} signals differ; the largest difference is "
                           f"{name} by {d:.3g} at t = {t:.9g} s (allowed {allowed:.3g})")
    if problems:
        return Comparison(False, largest, "; ".join(problems))
    return Comparison(True, largest, f"{len(golden.signals)} signals within tolerance (largest difference "
                                     f"{largest:.3g})")

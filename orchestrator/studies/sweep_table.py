"""A sweep's table on disk: ``sweep.csv`` appended row by row, ``sweep.json`` saying which
sweep it is, resuming only into the same sweep, and the progress line.

``sweep.json`` holds the sweep's identity (scenario, a digest of its document, stop time,
fixed overrides, axes with their exact values) and the number of points. An ``--out``
that holds another sweep is refused, naming what differs; with ``force_new`` its files
are kept under numbered names (``sweep.1.csv`` ...) and a fresh sweep starts beside them.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path

from ..cosim.errors import InputError
from ..cosim.results import atomic_text, strict_json
from ..cosim.timebase import parse_time
from .sweep_grid import display, json_value

BASE_COLUMNS = ["point", "status", "error", "damping_ratio", "modal_damping", "stable", "peak_abs",
                "loop_delay_s", "wall_time_s", "theory_model", "theory_stable", "theory_damping", "continuous_stable",
                "continuous_delay_margin_s", "theory_delay_damping",
                "sampled_stable", "sampled_radius", "sampled_damping", "latency_s"]
DONE = {"complete", "terminated", "diverged", "failed"}     # finished rows (an interrupted one is run again)
OUTPUTS = ("sweep.csv", "sweep.json", "sweep.md", "damping_vs_delay.png", "stability_map.png")
IDENTITY = ("scenario", "scenario_digest", "stop_time", "fixed", "axes")


def columns(axes) -> list:
    return ["point"] + [a.column for a in axes] + BASE_COLUMNS[1:]


def identity(spec, doc: dict) -> dict:
    """What makes two sweeps the same: scenario (and its document's digest; its description
    and expectations do not change a run), stop time, fixed overrides and axes, exact."""
    body = {k: v for k, v in doc.items() if k not in ("description", "expect")}
    digest = hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:16]
    stop = None if spec.stop_time is None else json_value(parse_time(spec.stop_time, "stop_time"))
    fixed = {kind: _canonical(value) for kind, value in sorted(spec.fixed.items()) if value}
    return {"scenario": spec.scenario, "scenario_digest": digest, "stop_time": stop, "fixed": fixed,
            "axes": {a.name: [json_value(v) for v in a.values] for a in spec.axes}}


def _canonical(value):
    """A fixed override as text: tables {key: text} with sorted keys (nested for the
    instance keys), a value (the algorithm) as its text."""
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    return str(value)


def _differences(old: dict, new: dict) -> list:
    out = []
    for key in IDENTITY:
        if key not in old:
            continue
        if key == "scenario_digest":
            if old[key] != new[key] and old.get("scenario") == new.get("scenario"):
                out.append("the scenario's document changed since")
        elif old[key] != new[key]:
            label = "fixed overrides" if key == "fixed" else key
            out.append(f"{label} {_shown(key, old[key])} there, {_shown(key, new[key])} here")
    return out


def _shown(key: str, value) -> str:
    """An identity entry as a message says it: a stop time in s, or the scenario's own
    where the sweep gives none; the fixed overrides as options; the axes with their
    values; the rest as in sweep.json."""
    if key == "stop_time":
        return "the scenario's own" if value is None else f"{value} s"
    if key == "fixed":
        return " ".join(_fixed_options(value)) or "none"
    if key == "axes":
        return "; ".join(f"{name} = {', '.join(str(v) for v in values)}" for name, values in value.items()) or "none"
    return json.dumps(value)


_FLAGS = {"set": "--set", "steps": "--step", "delays": "--delay"}


def _fixed_options(fixed: dict) -> list:
    """The fixed overrides of sweep.json as options a command line would give them."""
    out = []
    for kind, value in fixed.items():
        if kind in _FLAGS and isinstance(value, dict):
            out += [f"{_FLAGS[kind]} {shlex.quote(str(k) + '=' + str(v))}" for k, v in value.items()]
        elif kind == "instance_keys" and isinstance(value, dict):     # --jitter INSTANCE=SECONDS[:SEED]
            for inst, keys in value.items():
                keys = keys if isinstance(keys, dict) else {}
                seed = f":{keys['jitter_seed']}" if "jitter_seed" in keys else ""
                given = f"{inst}={keys.get('jitter')}{seed}"
                out.append(f"--jitter {shlex.quote(given)}")
        else:
            out.append(f"--{kind} {value}")
    return out


def _rotate(out: Path) -> str:
    """Keep an earlier sweep's files under the next free number: sweep.1.csv, ..."""
    n = 1
    while any((out / f"{Path(f).stem}.{n}{Path(f).suffix}").exists() for f in OUTPUTS):
        n += 1
    for f in OUTPUTS:
        if (out / f).exists():
            os.replace(out / f, out / f"{Path(f).stem}.{n}{Path(f).suffix}")
    return f"the earlier sweep in {out} is kept as sweep.{n}.csv (and its json, md and figures)"


def _columns_differ(header: list, axes) -> str:
    """How a folder's sweep.csv columns differ from this sweep's: the same axes in another
    order (said so), or others."""
    names = [a.column for a in axes]
    if sorted(header) == sorted(columns(axes)):
        return (f"its axes are the same in another order ({', '.join(c for c in header if c in names)}; this "
                f"sweep's: {', '.join(names)})")
    return f"its columns are {', '.join(header)}"


def open_table(out: Path, spec, doc: dict, points: int, force_new: bool = False, log=None) -> "Table":
    """The table of ``spec`` in ``out``, resumed when it holds the same sweep."""
    csv_path, json_path = out / "sweep.csv", out / "sweep.json"
    ident = identity(spec, doc)
    if csv_path.is_file() and csv_path.stat().st_size:
        try:
            old = json.loads(json_path.read_text(encoding="utf-8")) if json_path.is_file() else {}
        except (OSError, ValueError):
            old = {}
        with open(csv_path, newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), [])
        differs = _differences(old, ident)
        if header != columns(spec.axes):
            differs.append(_columns_differ(header, spec.axes))
        if differs:
            if not force_new:
                raise InputError(f"{out} holds another sweep: {'; '.join(differs)}; rerun with --force-new to keep "
                                 "its files under new names and start afresh there, or give another --out", "sweep")
            if log:
                log(_rotate(out))
    atomic_text(json_path, json.dumps(strict_json(dict(ident, points=points, columns=columns(spec.axes))), indent=2,
                                      allow_nan=False) + "\n")
    return Table(csv_path, spec.axes)


class Table:
    """sweep.csv: appended row by row, flushed; the rows already there are ``done``."""

    def __init__(self, path: Path, axes):
        self.path = path
        self.columns = columns(axes)
        self.done = {}
        if path.is_file() and path.stat().st_size:
            for row in self.rows():
                self.done[row["point"]] = row
        else:
            with open(path, "w", newline="", encoding="utf-8") as fh:
                csv.writer(fh).writerow(self.columns)

    def append(self, row: dict, values: dict) -> None:
        """A finished run; ``values`` {column: axis value}, written rounded for reading."""
        out = {c: row.get(c) for c in self.columns}
        out.update({c: display(v) for c, v in values.items()})
        with open(self.path, "a", newline="", encoding="utf-8") as fh:
            csv.DictWriter(fh, fieldnames=self.columns).writerow({k: ("" if v is None else v) for k, v in out.items()})
            fh.flush()
            os.fsync(fh.fileno())
        self.done[row["point"]] = out

    def rows(self) -> list:
        with open(self.path, newline="", encoding="utf-8") as fh:
            return [r for r in csv.DictReader(fh) if r.get("status") in DONE]


def _label(value, what: str) -> str:
    return f"{value:.4f} ({what})" if isinstance(value, float) and math.isfinite(value) else f"n/a ({what})"


class Progress:
    """One line per finished run (or a bar on a terminal): count, failures, time left and,
    off a terminal, the run's damping by both estimates, each named."""

    def __init__(self, total: int, skipped: int, stream=None):
        self.total, self.skipped, self.stream = total, skipped, stream or sys.stderr
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self.tty = self.stream.isatty()

    def update(self, row) -> None:
        self.done += 1
        if row.get("status") != "complete":
            self.failed += 1
        elapsed = time.perf_counter() - self.t0
        left = self.total - self.done
        eta = elapsed / self.done * left if self.done else math.nan
        text = (f"{self.done + self.skipped}/{self.total + self.skipped} runs, {self.failed} failed, "
                f"ETA {int(eta // 60)}:{int(eta % 60):02d}")
        if self.tty:
            bar = "#" * int(25 * self.done / max(1, self.total))
            self.stream.write(f"\r[{bar:<25}] {text}   ")
            if left == 0:
                self.stream.write("\n")
        else:
            damping = "" if row.get("status") != "complete" else (
                f", damping {_label(row.get('damping_ratio'), 'decrement')}, "
                f"{_label(row.get('modal_damping'), 'modal fit')}")
            self.stream.write(f"{text}: {row['point']} -> {row.get('status')}{damping}\n")
        self.stream.flush()


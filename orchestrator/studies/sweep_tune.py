"""``pipo-cosim sweep --tune``: retune at every point of a sweep, to see how much of what
latency (or sampling) costs retuning recovers.

After the sweep's own runs (the scenario's gains), every point is tuned for the loop as
that point schedules it (``pipo.tune``, default constraints: gain margin 2, delay margin
20 ms) and the tuned scenario co-simulated (``pipo.tune_scenario``), in the sweep's worker
processes, each tuned scenario kept under ``tuned/``. ``retune.csv``: one row per point, the swept values, the loop delay, the least
damping of the targeted modes with the scenario's gains (theory) and tuned (theory and the
co-simulation's modal fit), the tuned values and margins; resumable like ``sweep.csv``.
``retune.png``: least damping against the loop delay, scenario gains and tuned, theory
lines and co-simulated dots (the scenario gains' dots from ``sweep.csv``).
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
from pathlib import Path

from ..cosim import interrupts
from ..cosim.figures import new_figure, save_figure
from ..cosim.results import atomic_write
from .common import load_scenario, open_system
from .pool import run_in_pool

COLUMNS = ["point", "status", "error", "loop_delay_s", "scenario_damping", "tuned_damping", "tuned_modal_damping",
           "tuned_values", "gain_margin_upper", "gain_margin_lower", "delay_margin_s", "model", "tuned_file"]


def tune_point(scenario: str, overrides: dict, key: str, fmu_dir: str | None, folder: str) -> dict:
    """Tune one point, write its tuned scenario into ``folder`` and co-simulate it: a row of
    ``retune.csv`` (never raises)."""
    from ..pipo.tune import Constraints
    from ..pipo.tune_scenario import confirm, tune_system, write_tuned
    if fmu_dir:
        os.environ["PIPO_COSIM_FMU_DIR"] = fmu_dir
    row = {"point": key, "status": "failed", "error": ""}
    try:
        with open_system(load_scenario(scenario, **overrides), build=False) as system:
            tuning, model = tune_system(system, Constraints())
            if tuning is None:
                row["error"] = "no PIPO loop to tune"
                return row
            if tuning.interrupted:      # a part-searched point is not its tuning: tuned again on resuming
                raise KeyboardInterrupt
            name = f"point-{hashlib.sha1(key.encode()).hexdigest()[:10]}.toml"
            path = write_tuned(Path(folder) / name, system, tuning)
        t = tuning.tuned
        row.update(loop_delay_s=model.loop_delay, scenario_damping=tuning.original.least_targeted,
                   tuned_damping=t.least_targeted, tuned_values=json.dumps(t.values), gain_margin_upper=t.gain_upper,
                   gain_margin_lower=t.gain_lower, delay_margin_s=t.delay_margin, model=t.model)
        c = confirm(path, t.least_targeted)
        row.update(status=c["status"], tuned_modal_damping=c["modal"], tuned_file=str(path))
    except KeyboardInterrupt:
        row.update(status="interrupted", error="interrupted")
    except Exception as exc:        # a row, never a lost sweep
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row


def _done(path: Path) -> dict:
    if not path.is_file():
        return {}
    with open(path, newline="", encoding="utf-8") as fh:
        return {r["point"]: r for r in csv.DictReader(fh) if r.get("status") in ("complete", "failed", "diverged")}


def _write(path: Path, rows: list) -> None:
    def write(fh):
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})
    atomic_write(path, write)


def retune(spec, out: Path, rows: list, workers: int, fmus: Path, log=print) -> list:
    """Tune every point of ``spec`` not yet in ``out/retune.csv``; write it and retune.png."""
    from .sweep_grid import point_key
    out = Path(out)
    done = _done(out / "retune.csv")
    jobs = [(point_key(spec.axes, v), spec.overrides_for(v)) for v in spec.points()]
    jobs = [(k, ov) for k, ov in jobs if k not in done]
    if log:
        log(f"sweep --tune: {len(jobs)} point(s) to tune, {len(done)} already in {out / 'retune.csv'}")

    def finish(key, row):
        done[key] = row
        _write(out / "retune.csv", list(done.values()))
        if log:
            log(f"  tuned {key}: {row.get('status')} {_f(row.get('scenario_damping'))} -> {_f(row.get('tuned_damping'))}"
                f" (co-simulation {_f(row.get('tuned_modal_damping'))})")

    folder = str(out / "tuned")
    if workers <= 1:
        for key, ov in jobs:
            interrupts.check()
            finish(key, tune_point(spec.scenario, ov, key, str(fmus), folder))
    else:
        run_in_pool([(key, tune_point, (spec.scenario, ov, key, str(fmus), folder)) for key, ov in jobs], workers, finish,
                    lambda key, exc: {"point": key, "status": "failed", "error": f"worker died: {exc}"})
    table = list(done.values())
    plot_retune(out / "retune.png", rows, table, Path(spec.scenario).stem)
    return table


def _f(v) -> str:
    try:
        return f"{float(v):.4f}"
    except (TypeError, ValueError):
        return "-"


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def plot_retune(path: Path, sweep_rows: list, rows: list, title: str) -> None:
    """Least damping against the loop delay: the scenario's gains and retuned."""
    fig, ax = new_figure(1, 1, size=(8, 5))
    rows = sorted(rows, key=lambda r: _num(r.get("loop_delay_s")))
    d = [_num(r.get("loop_delay_s")) * 1e3 for r in rows]
    ax.plot(d, [_num(r.get("scenario_damping")) for r in rows], "-", color="C0", label="scenario's gains (theory)")
    ax.plot(d, [_num(r.get("tuned_damping")) for r in rows], "-", color="C3", label="retuned at each point (theory)")
    ax.plot(d, [_num(r.get("tuned_modal_damping")) for r in rows], "s", color="C3", mfc="none",
            label="retuned (co-simulation, modal fit)")
    sweep_rows = sorted(sweep_rows, key=lambda r: _num(r.get("loop_delay_s")))
    ax.plot([_num(r.get("loop_delay_s")) * 1e3 for r in sweep_rows], [_num(r.get("modal_damping")) for r in sweep_rows],
            "o", color="C0", mfc="none", label="scenario's gains (co-simulation, modal fit)")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("loop delay (ms)")
    ax.set_ylabel("least damping of the targeted modes")
    ax.set_title(f"{title}: what retuning recovers (gain margin >= 2, delay margin >= 20 ms)")
    ax.legend(fontsize=8)
    save_figure(fig, path)

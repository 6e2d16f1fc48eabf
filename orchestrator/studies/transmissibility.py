"""Measured transmissibility x_i/xg: co-simulated points beside the linear model's curves.

``measure(scenario, n)`` co-simulates the scenario's PIPO loop with its plant's ground
``xg`` (m) and ``vg`` (m/s) driven by an added ``Excitation`` instance:

- **stepped sine**: n runs, one per frequency (log-spaced over ``band``, Hz), each a sine of
  ``AMPLITUDE`` m from rest (the plant's initial displacements and velocities set to 0);
  after the transient (``settling_time``: the slowest closed-loop mode of the linear model
  decayed to 1/``SETTLE_FACTOR``) the steady amplitude ratio and phase of every floor
  against the ground are fitted over whole periods (``pipo.analysis.sine_amplitude``, as
  ``summary.json``'s "transmissibility" reports it). The runs go to the process pool the
  sweep and the scenario tests share (``pool``);
- **chirp**: one run with a logarithmic sweep over the band, from which the H1 estimate
  ``|S_xg,xi / S_xg,xg|`` (``scipy.signal.csd`` over ``scipy.signal.welch``, Hann windows,
  half overlap) gives a curve over the band in one co-simulation.

Beside each point: the linear model's ``|x_i/xg|`` (``pipo.linear.LoopModel.transmissibility``)
continuous, with the schedule's loop delay and sampled, at the same frequency.
``Measured.write`` writes ``transmissibility_measured.csv`` and ``transmissibility_chirp.csv``;
``draw_measured`` adds the dots and the thin chirp line to an axis of a theory plot, and
``add_measured`` (``pipo-cosim frequency --cosim N``) does all of it on the
``transmissibility.png`` of ``pipo.frequency``.
"""
from __future__ import annotations

import copy
import csv
import math
import os
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..cosim.errors import InputError, PipoError
from ..cosim.results import atomic_write
from ..cosim.scenario import scenario_document
from ..pipo.builtin import fmu_dir
from ..pipo.linear import loop_model
from ..pipo.roles import find_roles, loop_delay_of, plant_dofs, plant_numbers
from ..pipo.stability import chain_natural_frequencies
from .common import simulate
from .pool import run_in_pool

AMPLITUDE = 1e-3          # m of ground displacement: the loop is linear (a servo's dead band is not)
SETTLE_FACTOR = 1e3       # the transient decays to 1/SETTLE_FACTOR before the fit starts
MEASURE_PERIODS = 10      # the fit spans at least this many periods and at least MEASURE_S
MEASURE_S = 1.0
MAX_SETTLE_S = 60.0
CHIRP_S = 40.0            # duration of the chirp's sweep (s)
SOURCE = "xg_drive"       # the added Excitation instance

MEASURED_FILES = ("transmissibility_measured.csv", "transmissibility_chirp.csv")   # the stepped sine's, the chirp's


@dataclass
class Measured:
    scenario: str
    plant: str
    floors: int
    loop_delay_s: float
    points: list = field(default_factory=list)        # one dict per frequency (see POINT_COLUMNS)
    chirp: dict | None = None                          # {"frequency_hz": array, "x1": |H1|, ..., "status"}
    model: object = field(default=None, repr=False)    # the linear model (pipo.linear.LoopModel) of the loop
    interrupted: bool = False                          # stopped by Ctrl-C: the points are those finished

    def write(self, out_dir) -> list:
        """transmissibility_measured.csv (one row per frequency and floor) and
        transmissibility_chirp.csv; the paths written."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        rows = [dict(frequency_hz=p["frequency_hz"], floor=i + 1, status=p["status"], error=p.get("error", ""),
                     **{k: (p[k][i] if p.get(k) else None) for k in RATIO_KEYS})
                for p in self.points for i in range(self.floors)]
        paths = [out_dir / MEASURED_FILES[0]]
        _write_rows(paths[0], ["frequency_hz", "floor", *RATIO_KEYS, "status", "error"], rows)
        if self.chirp is not None and "frequency_hz" in self.chirp:
            paths.append(out_dir / MEASURED_FILES[1])
            names = [f"x{i}" for i in range(1, self.floors + 1)]
            crow = [dict(frequency_hz=f, **{n: self.chirp[n][j] for n in names},
                         **{f"coherence_{n}": self.chirp[f"coherence_{n}"][j] for n in names})
                    for j, f in enumerate(self.chirp["frequency_hz"])]
            _write_rows(paths[1], ["frequency_hz", *names, *[f"coherence_{n}" for n in names]], crow)
        return paths


RATIO_KEYS = ("measured", "measured_phase_deg", "theory_continuous", "theory_delayed", "theory_sampled")


def _write_rows(path: Path, columns: list, rows: list) -> None:
    def write(fh):
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r[k]) for k in columns})
    atomic_write(path, write)


# ------------------------------------------------------------------ planning (parent)

def default_band(m, k) -> tuple:
    """(f_lo, f_hi) Hz: a decade round the chain's modes, 0.3 f_1 to 3 f_n."""
    f = chain_natural_frequencies(m, k) / (2 * math.pi)
    return 0.3 * float(f[0]), 3.0 * float(f[-1])


def settling_time(model, verdict: dict | None = None) -> float:
    """s for the slowest closed-loop mode to decay by SETTLE_FACTOR: of the loop as
    scheduled (``verdict``, the theory's: its modes' and real roots' decay rates, 1/s; with
    its sampling, latency and actuator a loop decays at another rate than the continuous one,
    eq. 23-24, slower with a long latency: ``model`` gives that one where no verdict is); a loop that is not stable as scheduled, or not
    stable continuous, has no steady state to measure (InputError)."""
    sigma = -np.linalg.eigvals(model.state_matrix(True)).real
    if not np.all(sigma > 0):
        raise InputError("the loop is not stable (a closed-loop eigenvalue has Re >= 0): no steady state to measure")
    if verdict and verdict.get("stable") is False:
        raise InputError(f"the loop as scheduled is UNSTABLE ({verdict.get('model')} model, see `pipo-cosim "
                         "analyze`): no steady state to measure")
    if verdict and verdict.get("stable"):
        rates = [-m["real"] for m in (verdict.get("modes") or []) + (verdict.get("least_damped_other") or [])
                 if m.get("real") is not None] + [-r for r in verdict.get("real_roots") or []]
        rates = [r for r in rates if r > 0]
        if rates:
            sigma = np.array(rates)
    return min(MAX_SETTLE_S, max(1.0, math.log(SETTLE_FACTOR) / float(sigma.min())))


def _ms(seconds: float) -> str:
    """A time rounded up to whole milliseconds, as an exact decimal string (s)."""
    return str(Fraction(math.ceil(seconds * 1000.0 - 1e-9), 1000))


def drive_document(doc: dict, plant: str, step, excitation: dict, stop: float, start: float) -> dict:
    """The scenario document with ``plant``'s xg/vg driven by an Excitation of the given
    parameters (step as the plant's), the plant at rest at t = 0, stop and analysis times."""
    doc = copy.deepcopy(doc)
    doc.pop("expect", None)
    inst = doc["instances"]
    params = inst[plant].setdefault("parameters", {})
    for key in list(params):
        if key.endswith("_start") and key[:1] in "xv":
            params[key] = 0.0
    inst[SOURCE] = {"fmu": "Excitation", "step_size": step, "parameters": dict(excitation)}
    doc["connections"] = [c for c in doc["connections"] if c["to"] not in (f"{plant}.xg", f"{plant}.vg")]
    doc["connections"] += [{"from": f"{SOURCE}.y", "to": f"{plant}.xg"}, {"from": f"{SOURCE}.dy", "to": f"{plant}.vg"}]
    doc["simulation"]["stop_time"] = _ms(stop)
    doc.setdefault("analysis", {})["start"] = _ms(start)
    doc["analysis"]["signal"] = f"{plant}.x1"
    return doc


@dataclass
class Plan:
    doc: dict
    name: str
    source: str | None
    plant: str
    floors: int
    step: object
    model: object
    band: tuple
    settle: float


def plan(system, band=None) -> Plan:
    """What every run of ``measure`` starts from: an open ``System`` of the scenario."""
    scn = system.scn
    roles = find_roles(scn, system.loaded)
    if not roles.loop:
        raise InputError("measured transmissibility needs a Plant{n}DOF and a PIPOController", scn.name)
    model = loop_model(scn, system.loaded, loop_delay_of(system) or 0.0)
    m, k, _ = plant_numbers(system.loaded[roles.plant], scn.instances[roles.plant].parameters)
    band = tuple(band) if band else default_band(m, k)
    if not 0 < band[0] < band[1]:
        raise InputError(f"band {band!r}: expected 0 < f_lo < f_hi (Hz)")
    return Plan(scenario_document(scn), scn.name, str(scn.source) if scn.source else None, roles.plant,
                plant_dofs(system.loaded[roles.plant]), scn.instances[roles.plant].step_size, model, band,
                settling_time(model, _scheduled_verdict(system)))


def _scheduled_verdict(system) -> dict | None:
    """The theory's verdict for the loop as scheduled (None where it has none)."""
    from ..pipo.summary import theory_of
    return (theory_of(system, margins=False) or {}).get("verdict")


def frequencies(band, n: int) -> list:
    """n frequencies (Hz) log-spaced over the band, both ends included."""
    lo, hi = band
    return [float(f) for f in np.geomspace(lo, hi, n)] if n > 1 else [float(math.sqrt(lo * hi))]


def theory_at(model, f_hz: float) -> dict:
    w = np.array([2 * math.pi * f_hz])
    return {"theory_continuous": [float(abs(v)) for v in model.transmissibility(w, delay=0.0)[:, 0]],
            "theory_delayed": [float(abs(v)) for v in model.transmissibility(w, delay=model.loop_delay)[:, 0]],
            "theory_sampled": [float(abs(v)) for v in model.transmissibility(w, sampled=True)[:, 0]]}


# ------------------------------------------------------------------ one run (in a worker)

def _run(doc, name, source, fmus):
    if fmus:
        os.environ["PIPO_COSIM_FMU_DIR"] = fmus
    from ..cosim.overrides import scenario_with_overrides
    scn = scenario_with_overrides(doc, name, Path(source) if source else None)
    return simulate(scn, build=False, reference=False, theory=False)


def sine_point(doc, name, source, plant, f_hz, fmus=None) -> dict:
    """One stepped-sine run: {"frequency_hz", "status", "error", "measured": [x_i/xg],
    "measured_phase_deg": [deg]}; never raises for a bad run."""
    out = {"frequency_hz": f_hz, "status": "failed", "error": ""}
    try:
        result = _run(doc, name, source, fmus)
        s = result.summary
        tr = (s.get("transmissibility") or {}).get(plant)
        out.update(status=s["status"], error=s.get("error") or "")
        if tr is None:
            out.update(status="failed", error=out["error"] or "no steady sine found")
        else:
            out.update(measured=tr["measured"], measured_phase_deg=tr["measured_phase_deg"])
    except (PipoError, ValueError, ArithmeticError) as exc:
        out["error"] = str(exc)
    return out


def chirp_point(doc, name, source, plant, floors, band, fmus=None) -> dict:
    """One chirp run and its H1 estimate per floor (module docstring)."""
    from scipy.signal import csd, welch
    out = {"status": "failed", "error": ""}
    try:
        result = _run(doc, name, source, fmus)
    except (PipoError, ValueError) as exc:
        out["error"] = str(exc)
        return out
    out.update(status=result.summary["status"], error=result.summary.get("error") or "")
    t, sig = result.time, result.signals
    if len(t) < 64:
        return out
    fs = 1.0 / float(t[1] - t[0])
    nperseg = int(2 ** math.ceil(math.log2(4.0 * fs / band[0])))
    nperseg = min(nperseg, len(t) // 4)
    xg = sig[f"{SOURCE}.y"]
    f, pxx = welch(xg, fs=fs, nperseg=nperseg)
    keep = (f >= band[0]) & (f <= band[1])
    out["frequency_hz"] = f[keep].tolist()
    for i in range(1, floors + 1):
        x = sig[f"{plant}.x{i}"]
        _, pxy = csd(xg, x, fs=fs, nperseg=nperseg)
        _, pyy = welch(x, fs=fs, nperseg=nperseg)
        out[f"x{i}"] = np.abs(pxy[keep] / pxx[keep]).tolist()
        out[f"coherence_x{i}"] = (np.abs(pxy[keep]) ** 2 / (pxx[keep] * pyy[keep])).tolist()
    return out


# ------------------------------------------------------------------ the measurement

def measure(system, n: int, band=None, workers: int | None = None, chirp: bool = True, log=print) -> Measured:
    """n stepped-sine points and (``chirp``) the chirp's H1 curve for the loop of an open
    ``System`` (module docstring)."""
    if n < 1:
        raise InputError(f"--cosim {n}: needs at least one point")
    p = plan(system, band)
    fmus = str(fmu_dir())
    measure_s = lambda f: max(MEASURE_PERIODS / f, MEASURE_S)   # noqa: E731
    tasks = []
    for f in frequencies(p.band, n):
        ex = {"kind": 1, "amplitude": AMPLITUDE, "frequency": f}
        doc = drive_document(p.doc, p.plant, p.step, ex, p.settle + measure_s(f), p.settle)
        tasks.append((("sine", f), sine_point, (doc, p.name, p.source, p.plant, f, fmus)))
    if chirp:
        ex = {"kind": 2, "amplitude": AMPLITUDE, "f_start": p.band[0], "f_stop": p.band[1], "duration": CHIRP_S, "sweep": 1}
        doc = drive_document(p.doc, p.plant, p.step, ex, CHIRP_S + p.settle, 0.0)
        tasks.append((("chirp", None), chirp_point, (doc, p.name, p.source, p.plant, p.floors, p.band, fmus)))
    measured = Measured(p.name, p.plant, p.floors, p.model.loop_delay, model=p.model)
    if log:
        log(f"transmissibility of {p.name}: {n} stepped-sine runs over {p.band[0]:.3g}-{p.band[1]:.3g} Hz "
            f"(settling {p.settle:.3g} s each)" + (" and one chirp" if chirp else ""))

    def finish(tag, row):
        kind, f = tag
        if kind == "chirp":
            measured.chirp = row
            return
        row.update(theory_at(p.model, f))
        measured.points.append(row)
        if log:
            ratio = row.get("measured")
            log(f"  {f:8.4g} Hz: {row['status']}" + (f", x1/xg = {ratio[0]:.4g} (theory, delayed loop: "
                                                   f"{row['theory_delayed'][0]:.4g})" if ratio else f" {row['error']}"))

    def died(tag, exc):
        return {"frequency_hz": tag[1], "status": "failed", "error": f"worker died: {type(exc).__name__}: {exc}"}

    try:
        run_in_pool(tasks, workers or os.cpu_count() or 1, finish, died)
    except KeyboardInterrupt:        # the points finished are kept: the caller writes them
        measured.interrupted = True
    measured.points.sort(key=lambda r: r["frequency_hz"])
    return measured


# ------------------------------------------------------------------ drawing

def draw_measured(ax, measured: Measured, floor: int = 1, color="C3") -> None:
    """The co-simulated dots (stepped sine) and the chirp's thin H1 line of one floor on an
    axis of |x_i/xg| against frequency (Hz)."""
    pts = [(p["frequency_hz"], p["measured"][floor - 1]) for p in measured.points if p.get("measured")]
    if measured.chirp and measured.chirp.get(f"x{floor}"):
        ax.plot(measured.chirp["frequency_hz"], measured.chirp[f"x{floor}"], color=color, lw=0.6, alpha=0.8,
                label=f"co-simulation, chirp (H1 estimate), x{floor}")
    if pts:
        ax.plot(*zip(*pts), "o", color=color, ms=5, mfc="white", mew=1.4,
                label=f"co-simulation, stepped sine, x{floor}")


def add_measured(out, system, n: int, workers: int | None = None, chirp: bool = True, log=print) -> list:
    """``frequency --cosim N``: measure (``measure``), write the CSVs and redraw
    ``transmissibility.png`` with the theory of ``pipo.frequency`` and the co-simulation on
    it; the names written."""
    from ..cosim.figures import save_figure
    from ..pipo.frequency import curves_on_grid
    from ..pipo.frequency_plots import transmissibility_figure
    from ..pipo.theory import loop_parts
    measured = measure(system, n, workers=workers, chirp=chirp, log=log)
    written = [p.name for p in measured.write(out)]
    if measured.interrupted:         # what finished is written; the figure is the theory's alone
        if log:
            log(f"  stopped: {len(measured.points)} of {n} points written to "
                f"{Path(out) / MEASURED_FILES[0]}")
        raise KeyboardInterrupt
    model, sl, _ = loop_parts(system)
    with np.errstate(all="ignore"):
        curves = curves_on_grid(model, sl)
    fig, axes, shown = transmissibility_figure(curves, model.n, system.scn.name)
    for ax, floor in zip(axes, shown):
        draw_measured(ax, measured, floor)
        ax.legend(fontsize=7, loc="lower left")
    save_figure(fig, Path(out) / "transmissibility.png")
    return written + ["transmissibility.png"]

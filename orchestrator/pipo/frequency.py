"""``pipo-cosim frequency``: the PIPO loop in the frequency domain, from the scenario's numbers.

``theory_curves(model, w, sl)`` returns complex arrays on any frequency grid w (rad/s), so
measured points can be drawn on the same axes:

- ``controller``: H(j w), eq. (5) summed over the modes (eq. 19); ``controller_sampled``:
  the FMU's own discretisation with its moving average at z = e^{j w T}
  (``LoopModel.sampled_controller_response``), NaN above the Nyquist frequency pi/T;
- ``loop``: L(j w) = H A P (positive feedback, critical point +1); ``loop_delayed``:
  L e^{-j w tau} with tau the schedule's loop delay; ``loop_sampled``: the exact lifted loop
  L(e^{j w T}) of ``sampled.py`` where it applies, else the digital controller with the loop
  delay (``LoopModel.loop_response(sampled=True)``), NaN above pi/T;
- ``x{i}_uncontrolled``, ``x{i}_continuous``, ``x{i}_delayed``, ``x{i}_sampled``: the
  transmissibility x_i/xg from ground motion under the actuator to floor i (eq. 1-5 with
  the base moving, ``LoopModel.transmissibility``): the plant alone, and the loop closed
  without delay, with the loop delay, and with the digital controller and the loop delay.

``margin_rows`` gives the margins (``margins.py``) of the continuous, delayed and sampled
loops as rows; ``write_frequency`` writes ``frequency.csv`` (magnitude and phase of every
curve), ``margins.csv`` and the figures (``frequency_plots.py``).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..cosim.results import atomic_write
from .margins import loop_margins

CURVES = ("controller", "controller_sampled", "loop", "loop_delayed", "loop_sampled")
FLOOR_CURVES = ("uncontrolled", "continuous", "delayed", "sampled")


PEAK_HALF_WIDTHS = 8      # a lightly damped pole's window reaches this many half-power half-widths each side
PEAK_POINTS = 129         # points across each such window: 16 per half-width
LIGHT_DAMPING = 0.1       # poles damped less than this get a window


def frequency_grid(model, points: int = 800) -> np.ndarray:
    """rad/s, sorted: ``points`` spaced logarithmically from a twentieth of the lowest chain
    or filter frequency to 20 times the highest, or to the Nyquist frequency pi/T when that
    is higher, and a window of ``PEAK_POINTS`` evenly spaced points around every lightly
    damped pole of the plant and of the closed loop (``light_poles``), so that a resonant
    peak (half-power width 2 zeta w) is drawn at its height and not between two points."""
    from .stability import chain_natural_frequencies
    chain = [w for w in chain_natural_frequencies(model.m, model.k) if w > 0]
    low = min(chain + [w for w, _ in model.modes] or [1.0])
    high = max(chain + [w for w, _ in model.modes] or [1.0])
    top = max(20.0 * high, math.pi / model.period if model.period else 0.0)
    grid = [np.geomspace(low / 20.0, top, points)]
    for w, zeta in light_poles(model):
        half = PEAK_HALF_WIDTHS * max(zeta, 1e-6) * w
        lo, hi = max(w - half, low / 20.0), min(w + half, top)
        if lo < hi:                          # a pole beyond the grid's ends gets none
            grid.append(np.linspace(lo, hi, PEAK_POINTS))
    return np.unique(np.concatenate(grid))


def curves_on_grid(model, sl) -> dict:
    """``theory_curves`` on ``frequency_grid``, less the frequencies that fall on a pole of
    the plant or of the sampled loop (an undamped plant's natural frequency, c1 = 0): the
    response is not defined there, and one such point made the whole solve fail."""
    grid = frequency_grid(model)
    try:
        return theory_curves(model, grid, sl)
    except np.linalg.LinAlgError:
        return theory_curves(model, grid[[_regular(model, sl, w) for w in grid]], sl)


def _regular(model, sl, w: float) -> bool:
    """Whether the plant's and the sampled loop's responses are defined at ``w`` (rad/s)."""
    try:
        model.plant_responses(np.array([w]))
        if sl is not None:
            sl.plant_transfer(np.exp(1j * w * sl.period) * np.ones(1))
        model.loop_response(np.array([w]))
    except (np.linalg.LinAlgError, ZeroDivisionError):
        return False
    return True


def light_poles(model) -> list:
    """[(w rad/s, zeta)] of the oscillating poles damped less than ``LIGHT_DAMPING``: the
    plant's alone (where the open loop L peaks) and the continuous closed loop's (where the
    transmissibility does)."""
    out = []
    for controlled in (False, True):
        with np.errstate(all="ignore"):
            roots = np.linalg.eigvals(model.state_matrix(controlled))
        for r in roots[(roots.imag > 0) & np.isfinite(roots)]:
            w, zeta = abs(r), -r.real / abs(r)
            if 0.0 <= zeta < LIGHT_DAMPING:
                out.append((float(w), float(zeta)))
    return out


def theory_curves(model, w, sl=None) -> dict:
    """{name: complex array on w} (see the module docstring); also "w_rad_s" and "f_hz"."""
    w = np.asarray(w, float)
    above = w > math.pi / model.period + 1e-12 if model.period else np.zeros(w.shape, bool)
    tau = model.loop_delay
    out = {"w_rad_s": w, "f_hz": w / (2 * math.pi),
           "controller": model.controller_response(w),
           "controller_sampled": model.sampled_controller_response(w),
           "loop": model.loop_response(w, delay=0.0),
           "loop_delayed": model.loop_response(w, delay=tau),
           "loop_sampled": sl.frequency_response(w) if sl is not None else model.loop_response(w, sampled=True)}
    for key in ("controller_sampled", "loop_sampled"):
        out[key] = np.where(above, np.nan, out[key])
    trans = {"uncontrolled": model.transmissibility(w, controlled=False),
             "continuous": model.transmissibility(w, delay=0.0),
             "delayed": model.transmissibility(w, delay=tau),
             "sampled": model.transmissibility(w, sampled=True)}
    for i in range(model.n):
        for kind, values in trans.items():
            out[f"x{i + 1}_{kind}"] = np.where(above, np.nan, values[i]) if kind == "sampled" else values[i]
    return out


def all_margins(model, sl=None) -> dict:
    """{"continuous", "delayed", "sampled"}: ``margins.Margins`` of each loop (sampled only
    where the lifted model applies); the delayed loop's transport delay is the verdict's
    (``verdict.delayed_tau``: the loop delay and the moving average's group delay), so that
    its margins are those ``analyze`` gives for the loop as scheduled."""
    from .verdict import delayed_tau
    out = {"continuous": loop_margins(model), "delayed": loop_margins(model, delay=delayed_tau(model)[0])}
    if sl is not None:
        out["sampled"] = loop_margins(model, sl)
    return out


def margin_rows(margins: dict, scheduled: str, stable: dict) -> list:
    """Rows (loop, quantity, value, unit, note) of every margin; ``scheduled`` names the
    loop the verdict comes from, ``stable`` {loop: bool} (no margins for an unstable one)."""
    rows = []
    for loop, mg in margins.items():
        tag = loop + (" (as scheduled)" if loop == scheduled else "")
        if not stable.get(loop, True):
            rows.append([tag, "stable", "false", "-", "unstable: no margins"])
            continue
        d = mg.to_dict()
        rows.append([tag, "gain_margin_upper", d["gain_margin_upper"], "-", "factor on every g_i (none: infinite)"])
        rows.append([tag, "gain_margin_lower", d["gain_margin_lower"], "-", "below 1; negative: gains reversed"])
        rows.append([tag, "delay_margin_s", d["delay_margin_s"], "s", "transport delay that may still be added"])
        for c in mg.crossovers:
            rows.append([tag, "crossover_hz", c["hz"], "Hz", f"|L| = 1; phase {c['phase_deg']:.3f} deg, "
                         f"phase lag to +1 {c['margin_deg']:.3f} deg"])
            rows.append([tag, "phase_margin_deg", c["margin_deg"], "deg", f"at {c['hz']:.6g} Hz"])
    return rows


def _write_table(path: Path, header: list, rows) -> None:
    def write(fh):
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in rows:
            writer.writerow(["" if v is None else (f"{v:.10g}" if isinstance(v, float) else v) for v in row])
    atomic_write(path, write)


def write_curves_csv(path: Path, curves: dict) -> None:
    """frequency.csv: f_hz, w_rad_s, then |.| and phase (deg) of every complex curve."""
    names = [k for k in curves if k not in ("w_rad_s", "f_hz")]
    header = ["f_hz", "w_rad_s"] + [f"{n}_{part}" for n in names for part in ("mag", "phase_deg")]
    rows = []
    for j in range(len(curves["w_rad_s"])):
        row = [float(curves["f_hz"][j]), float(curves["w_rad_s"][j])]
        for n in names:
            v = complex(curves[n][j])
            finite = math.isfinite(v.real) and math.isfinite(v.imag)
            row += [abs(v) if finite else None, math.degrees(math.atan2(v.imag, v.real)) if finite else None]
        rows.append(row)
    _write_table(path, header, rows)


def write_frequency(out: Path, model, sl, report: dict, title: str, helper=None) -> tuple:
    """frequency.csv, margins.csv and the figures into ``out``: (the names written, a
    ``wait()`` for the figures drawn on ``helper``, ``frequency_plots.draw_all``)."""
    from .frequency_plots import draw_all
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    curves = curves_on_grid(model, sl)
    write_curves_csv(out / "frequency.csv", curves)
    margins = all_margins(model, sl)
    v = report["verdict"]
    stable = {"continuous": report["continuous"]["stable"],
              "delayed": v["stable"] if v["model"] == "delayed" else None,
              "sampled": v["stable"] if v["model"] == "sampled" else None}
    if stable["delayed"] is None:
        from .delay import unstable_roots
        from .verdict import delayed_tau
        stable["delayed"] = unstable_roots(model, delayed_tau(model)[0]) == 0
    _write_table(out / "margins.csv", ["loop", "quantity", "value", "unit", "note"],
                 margin_rows(margins, v["model"], stable))
    names, wait = draw_all(out, curves, margins, model, title, helper)
    return ["frequency.csv", "margins.csv"] + names, wait


def frequency_command(system, out: Path, helper=None) -> tuple:
    """``pipo-cosim frequency``: (report, names written) for a system with a PIPO loop; the
    report is ``theory.analyze_system``'s (its margins are the ones printed). ``helper``
    (a ``cosim.helper.Helper``): three of the figures are drawn there while this process
    draws the others and works out the root locus."""
    from .rootlocus import write_root_locus
    from .theory import analyze_system, loop_parts
    parts = loop_parts(system)
    model, sl, _ = parts
    if model is None or not model.modes:
        return None, []
    report = analyze_system(system, parts)
    with np.errstate(all="ignore"):
        written, wait = write_frequency(out, model, sl, report, system.scn.name, helper)
        written += write_root_locus(out, model, system.scn.name)
        wait()
    return report, written

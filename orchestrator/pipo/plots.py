"""The run plot of a PIPO system: what a user needs to see of one co-simulation.

Panels, top to bottom, sharing the time axis:

- every floor's absolute displacement (a panel per floor up to ``MAX_FLOOR_PANELS``; for
  a taller chain the first, the last and the one with the largest peak), the
  co-simulation solid, the continuous reference dotted and the uncontrolled response
  dashed grey (a second co-simulation without control when there is one, else a plant
  instance of the scenario that has no actuator, else the linear model);
- the excitation (every Excitation instance's ``y``) when there is one;
- the actuator's displacement ``u`` and the controller's command ``u_cmd``;
- the largest ``|x1|`` from each instant on (``envelope``), on a log axis, when the
  response decays by more than ``LOG_DECADES`` decades, so that a limit cycle or a
  residual vibration shows;
- for a sine-driven run, the last ``STEADY_PERIODS`` periods on their own time axis.

The title gives the status (complete, interrupted at t, diverged at t) and the run's key
numbers. Axis limits come from the co-simulation and the uncontrolled response: a
reference that grows past ``CLIP`` times them (an unstable continuous loop) is clipped to
the axis rather than flattening everything else (``plot_draw``). ``signals``
(``run --plot``) draws chosen signals instead, one panel each, with their reference and
uncontrolled curves; a run that is not a PIPO loop gets every recorded signal
(``cosim.raster.plot_signals``).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..cosim.raster import plot_signals
from ..cosim.scenario import match_signals
from . import plot_draw
from .excitation import EXCITATION
from .plot_draw import STEADY_PERIODS, Curve, Panel

MAX_FLOOR_PANELS = 4
LOG_DECADES = 2.0
MAX_CHOSEN = 12
COSIM = dict(color="C0", lw=1.4, zorder=3)
REFERENCE = dict(color="k", lw=0.8, ls=":", zorder=4)
UNCONTROLLED = dict(color="0.55", lw=1.0, ls="--", zorder=2)
COMMAND = dict(color="C3", lw=0.8, zorder=2)
EXCITE = dict(color="C2", lw=0.9, zorder=1)


def _instance_is(scn, name: str, model: str) -> bool:
    return Path(scn.instances[name].fmu).stem == model


def _source(scn, port: str):
    return next((c.src for c in scn.connections if c.dst == port), None)


def _twin(result, plant: str):
    """A plant instance without an actuator, shaken like ``plant``: the uncontrolled chain."""
    scn = result.scenario
    for other in (result.summary.get("floors") or {}):
        if other != plant and _source(scn, f"{other}.u") is None \
                and _source(scn, f"{other}.xg") == _source(scn, f"{plant}.xg"):
            return other
    return None


def _uncontrolled(result, plant: str):
    """(signals with "time", instance name in them, label) of the uncontrolled response."""
    unc = result.uncontrolled
    source = (result.summary.get("uncontrolled") or {}).get("source", "")
    if unc is not None and source.startswith("co-simulation"):
        return unc, plant, "uncontrolled (co-simulation, g = 0)"
    twin = _twin(result, plant)
    if twin is not None:
        return dict(result.signals, time=result.time), twin, f"uncontrolled (co-simulated '{twin}')"
    if unc is not None:
        return unc, plant, "uncontrolled (linear model)"
    return None, None, None


def floors_to_show(peaks: list) -> list:
    """Floor numbers (1-based) to draw: all up to MAX_FLOOR_PANELS, else first, last, largest."""
    n = len(peaks)
    if n <= MAX_FLOOR_PANELS:
        return list(range(1, n + 1))
    return sorted({1, n, int(np.nanargmax(peaks)) + 1})


def _with(panel: Panel, t, y, label, style, sets_limits=True) -> None:
    if y is not None and len(t) == len(y) and len(t) > 1:
        panel.curves.append(Curve(np.asarray(t), np.asarray(y, float), label, style, sets_limits))


def _floor_panels(result, plant: str) -> list:
    t, sig, ref = result.time, result.signals, result.reference
    floors = [i for i in range(1, 11) if f"{plant}.x{i}" in sig]
    peaks = [float(np.nanmax(np.abs(sig[f"{plant}.x{i}"]))) if len(t) else 0.0 for i in floors]
    unc, unc_plant, unc_label = _uncontrolled(result, plant)
    panels = []
    for i in floors_to_show(peaks):
        name = f"{plant}.x{floors[i - 1]}" if i <= len(floors) else None
        if name is None:
            continue
        p = Panel(f"x{floors[i - 1]} (floor {floors[i - 1]})")
        _with(p, t, sig[name], f"co-simulation {name}", COSIM)
        if ref is not None and name in ref:
            _with(p, ref["time"], ref[name], "continuous reference", REFERENCE, sets_limits=False)
        if unc is not None:
            _with(p, unc.get("time", t), unc.get(f"{unc_plant}.x{floors[i - 1]}"), unc_label, UNCONTROLLED)
        panels.append(p)
    return panels


def _excitation_panel(result) -> Panel | None:
    scn = result.scenario
    names = [f"{n}.y" for n in scn.instances if _instance_is(scn, n, EXCITATION) and f"{n}.y" in result.signals]
    if not names:
        return None
    feeds_ground = any(c.src in names and c.dst.endswith(".xg") for c in scn.connections)
    p = Panel("ground xg" if feeds_ground else "excitation y", metres=feeds_ground)
    for name in names:
        _with(p, result.time, result.signals[name], f"excitation {name}", EXCITE)
    return p


def _actuator_panel(result, plant: str) -> Panel | None:
    scn, sig, ref = result.scenario, result.signals, result.reference
    u = _source(scn, f"{plant}.u")
    if u is None:
        return None
    p = Panel("actuator u")
    _with(p, result.time, sig.get(u), f"co-simulation {u}", COSIM)
    cmd = _source(scn, f"{u.split('.', 1)[0]}.u_cmd")
    if cmd is not None:
        _with(p, result.time, sig.get(cmd), f"command {cmd}", COMMAND)
        if ref is not None and cmd in ref:
            _with(p, ref["time"], ref[cmd], "continuous reference (ideal actuator)", REFERENCE, sets_limits=False)
    return p if p.curves else None


def decades(t, x, start: float) -> float:
    """How many decades |x| falls: its peak over the first tenth of the window from
    ``start`` (s) against its peak over the last tenth."""
    x = np.abs(np.asarray(x, float)[np.asarray(t) >= start])
    if len(x) < 20 or not np.all(np.isfinite(x)):
        return 0.0
    tenth = len(x) // 10
    head, tail = x[:tenth].max(), x[-tenth:].max()
    return math.log10(head / tail) if tail > 0 else math.inf


def envelope(t, x) -> tuple:
    """(times, values): the largest |x| from each instant on (s, unit of x), a monotone
    envelope that a log axis shows without the dips of every zero crossing; it stays flat
    where a limit cycle or a residual vibration remains."""
    a = np.abs(np.asarray(x, float))
    peaks = np.nonzero((a[1:-1] >= a[:-2]) & (a[1:-1] >= a[2:]))[0] + 1 if len(a) > 2 else []
    end = int(peaks[-1]) + 1 if len(peaks) else len(a)      # up to the last peak: no fall at the end
    return np.asarray(t)[:end], np.maximum.accumulate(a[:end][::-1])[::-1]


def _log_panel(result, floor_panel: Panel) -> Panel | None:
    start = float((result.summary.get("analysis") or {}).get("start") or 0.0)
    first = floor_panel.curves[0]
    if decades(first.t, first.y, start) <= LOG_DECADES:
        return None
    p = Panel(f"max |{floor_panel.name.split(' ')[0]}| from t on", log=True)
    for c in floor_panel.curves:
        p.curves.append(Curve(*envelope(c.t, c.y), c.label, c.style, c.sets_limits))
    return p


def _status(s: dict) -> str:
    status = s.get("status", "?")
    if status == "complete":
        return "complete"
    return f"{status} at t = {s.get('simulated_until', 0.0):.4g} s"


def _mm(v) -> str:
    return "n/a" if v is None else (f"{v * 1e6:.3g} um" if abs(v) < 1e-4 else f"{v * 1e3:.4g} mm")


def title(result) -> str:
    """The status and the run's key numbers, in two lines."""
    s = result.summary
    head = f"{s.get('scenario')}: {_status(s)}"
    if s.get("status") == "complete" and s.get("stable") is False:
        head += ", the response grows (not stable)" if not s.get("forced") else ", the response is not bounded"
    plant = (s.get("analysis") or {}).get("signal", "").split(".", 1)[0]
    trans = (s.get("transmissibility") or {})
    delay = s.get("loop_delay_s")
    tail = f"loop delay {delay * 1e3:.3g} ms" if delay is not None else ""
    if plant in trans:
        tr = trans[plant]
        parts = [f"x1/xg at {tr['frequency_hz']:.4g} Hz: {tr['measured'][0]:.4g} co-simulated, "
                 f"{tr['theory_delayed'][0]:.4g} theory (delayed loop)" if "theory_delayed" in tr else
                 f"x1/xg at {tr['frequency_hz']:.4g} Hz: {tr['measured'][0]:.4g}"]
        others = [f"{tr2['measured'][0]:.4g} uncontrolled ('{p}')" for p, tr2 in trans.items() if p != plant]
        return f"{head}\n" + "; ".join(parts + others + [tail])
    if s.get("forced"):
        floors = (s.get("floors") or {}).get(plant) or {}
        top = list(floors)[-1] if floors else None
        unc = ((s.get("uncontrolled") or {}).get("floors") or {}).get(top) if top else None
        twin = _twin(result, plant) if result.scenario is not None else None
        if twin is not None:
            unc = ((s.get("floors") or {}).get(twin) or {}).get(top)
        line = f"{top}: peak {_mm(floors[top]['peak_m'])}, RMS {_mm(floors[top]['rms_m'])}" if top else ""
        if unc:
            line += f" (uncontrolled: peak {_mm(unc['peak_m'])}, RMS {_mm(unc['rms_m'])})"
        return f"{head}\n{line}; {tail}"
    ref = (s.get("reference") or {}).get("damping_ratio")
    zeta = s.get("damping_ratio")
    line = f"decrement damping {zeta:.4f}" if zeta is not None else "decrement damping n/a"   # over every mode seen
    if ref is not None:
        line += f" (continuous reference {ref:.4f})"
    start = float((s.get("analysis") or {}).get("start") or 0.0)
    since = f" from {start:g} s" if start > 0 else ""
    return f"{head}\n{line}; peak |{plant}.x1|{since} {_mm(s.get('peak_abs'))}; {tail}"


def _steady_panel(result, plant: str, floor_panel: Panel, excitation: Panel | None) -> Panel | None:
    """The last ``STEADY_PERIODS`` periods of a sine-driven run: floor 1 controlled and
    uncontrolled with the ground, where amplitude and phase can be read."""
    drive = (result.summary.get("transmissibility") or {}).get(plant)
    if drive is None:
        return None
    t_end = float(result.time[-1])
    t0 = t_end - STEADY_PERIODS / drive["frequency_hz"]
    p = Panel(f"{floor_panel.name.split(' ')[0]}, xg", own_time=True)
    for c in floor_panel.curves + (excitation.curves if excitation else []):
        keep = c.t >= t0
        if c.sets_limits:
            p.curves.append(Curve(c.t[keep], c.y[keep], c.label, c.style))
    return p


def pipo_panels(result) -> list:
    plant = result.summary["analysis"]["signal"].split(".", 1)[0]
    panels = _floor_panels(result, plant)
    log = _log_panel(result, panels[0]) if panels else None
    excitation = _excitation_panel(result)
    steady = _steady_panel(result, plant, panels[0], excitation) if panels else None
    extra = [excitation, _actuator_panel(result, plant), log, steady]
    return panels + [p for p in extra if p is not None]


def chosen_panels(result, patterns) -> tuple:
    """One panel per recorded signal matching ``patterns``; (panels, note)."""
    names, unmatched = match_signals(result.signals, patterns)
    note = f"--plot: no recorded signal matches {', '.join(map(repr, unmatched))}" if unmatched else None
    units = result.summary.get("units") or {}
    panels = []
    for name in names[:MAX_CHOSEN]:
        p = Panel(f"{name} ({units[name]})" if name in units else name, metres=False)
        _with(p, result.time, result.signals[name], f"co-simulation {name}", COSIM)
        if result.reference is not None and name in result.reference:
            _with(p, result.reference["time"], result.reference[name], "continuous reference", REFERENCE, False)
        if result.uncontrolled is not None and name in result.uncontrolled:
            _with(p, result.uncontrolled.get("time", result.time), result.uncontrolled[name], "uncontrolled",
                  UNCONTROLLED)
        panels.append(p)
    if len(names) > MAX_CHOSEN:
        note = f"--plot: {len(names)} signals match; the first {MAX_CHOSEN} are drawn"
    return panels, note


def _pipo(result) -> bool:
    s = result.summary
    analysed = s.get("analysis", {}).get("signal")
    return "damping_ratio" in s and result.scenario is not None and analysed in result.signals


WARM_POINTS = 10_001        # per curve of the figure ``warm`` draws: a paper run's output grid


def warm() -> None:
    """Ready this process to draw run plots, a helper's job while the loop steps: the
    raster's marks (``cosim.raster.warm``), then a figure of a run plot's panels at its
    size (a decaying response with its reference and uncontrolled curves, an excitation,
    the actuator's displacement and command, a log envelope), its PNG made and thrown
    away, so that the run's own plot runs code already run (0.01-0.02 s less)."""
    from ..cosim import raster
    raster.warm()
    t = np.linspace(0.0, 10.0, WARM_POINTS)
    decay = np.exp(-0.3 * t) * np.cos(2 * math.pi * t)
    response = plot_draw.Panel("plant.x1", [Curve(t, 1e-3 * decay, "co-simulation", COSIM),
                                            Curve(t, 1e-3 * decay, "continuous reference", REFERENCE, False),
                                            Curve(t, 1e-3 * np.cos(2 * math.pi * t), "uncontrolled", UNCONTROLLED)])
    excitation = plot_draw.Panel("ground.y", [Curve(t, 1e-4 * np.sin(7 * t), "ground", EXCITE)])
    actuator = plot_draw.Panel("actuator.u", [Curve(t, 2e-4 * decay, "actuator u", COSIM),
                                              Curve(t, 2e-4 * decay, "command u_cmd", COMMAND)])
    envelope = plot_draw.Panel("|x1| from t on", [Curve(t, 1e-3 * np.exp(-0.3 * t), "envelope", COSIM)], log=True)
    panels, lay, heading = plot_draw.layout([response, excitation, actuator, envelope], "warm\nup")
    plot_draw.raster_figure(panels, lay, heading).png()


def plot_result(result, path=None, signals=None):
    """Draw a run (module docstring). With ``path``: write the PNG and return a note (None
    when drawn; a plot that cannot be drawn is a note too, never an exception that would
    lose the run's other files); without: return the Figure (or the note when there is
    nothing to draw)."""
    if path is None:
        return _drawn(result, None, signals)
    try:
        return _drawn(result, Path(path), signals)
    except Exception as exc:        # the run's results stand without their picture
        return f"no plot: it could not be drawn ({type(exc).__name__}: {exc})"


def _drawn(result, path, signals):
    s = result.summary
    if len(result.time) < 2:
        return "no plot: nothing recorded to plot"
    pipo = _pipo(result)
    note = None
    if not signals and not pipo:
        if path is None:
            return "no plot: not a PIPO system; write it to a file to get the signal plot"
        return plot_signals(path, result.time, result.signals, f"{s.get('scenario')}: {_status(s)}")
    if signals:
        panels, note = chosen_panels(result, signals)
        if not panels:
            return note or "no plot: nothing to draw"
        panels, lay, heading = plot_draw.layout(panels, f"{s.get('scenario')}: {_status(s)}")
    else:
        panels, lay, heading = plot_draw.layout(pipo_panels(result), title(result))
    if path is None:
        fig = plot_draw.figure(panels, lay)
        fig.axes[0].set_title(heading, fontsize=10)
        return fig
    plot_draw.render(panels, lay, heading, path)
    return note

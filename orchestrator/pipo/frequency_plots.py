"""Figures of ``pipo-cosim frequency`` from ``frequency.theory_curves`` (any grid).

- ``bode_controller.png``: the PIPO controller, continuous and as the FMU discretises it
  (the paper's Fig. 2 for the scenario's numbers);
- ``bode_loop.png``: the loop L continuous, with the loop delay and sampled (Fig. 4 and 13
  show the closed loop; this is the open loop the margins are read from), gain crossovers
  marked;
- ``nyquist.png``: the same three loops in the complex plane, with the critical point +1 of
  this positive-feedback loop and the unit circle;
- ``transmissibility.png``: |x_i/xg| of every floor (up to four panels), uncontrolled and
  controlled (continuous, delayed, sampled). ``draw_transmissibility`` draws one floor's
  curves on an axis of |x_i/xg| against frequency (Hz), where measured points can be added.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..cosim.figures import new_figure, save_figure

LOOPS = (("loop", "continuous", "C0", "-"), ("loop_delayed", "with the loop delay", "C1", "--"),
         ("loop_sampled", "sampled", "C2", ":"))
FLOORS = (("uncontrolled", "uncontrolled", "0.5", "-"), ("continuous", "controlled, continuous", "C0", "-"),
          ("delayed", "controlled, with the loop delay", "C1", "--"), ("sampled", "controlled, sampled", "C2", ":"))


def _bode(axes, f, series) -> None:
    """Magnitude (log) and unwrapped phase (deg) of each (values, label, colour, style)."""
    mag_ax, ph_ax = axes
    for values, label, color, style in series:
        ok = np.isfinite(values)
        mag_ax.loglog(f[ok], np.abs(values[ok]), style, color=color, label=label)
        ph_ax.semilogx(f[ok], np.degrees(np.unwrap(np.angle(values[ok]))), style, color=color, label=label)
    mag_ax.set_ylabel("magnitude (m/m)")
    ph_ax.set_ylabel("phase (deg)")
    ph_ax.set_xlabel("frequency (Hz)")
    mag_ax.grid(True, which="both", alpha=0.3)
    ph_ax.grid(True, which="both", alpha=0.3)
    mag_ax.legend(fontsize=8)


CONTROLLER_SPAN = 1e-4     # the controller's magnitude axis spans at most four decades below its peak


def draw_controller(path: Path, curves: dict, model, title: str) -> None:
    fig, axes = new_figure(2, 1, size=(8, 6), sharex=True)
    period = f"T = {model.period * 1e3:g} ms, moving average {model.ma_window}" if model.period else "continuous"
    _bode(axes, curves["f_hz"], [(curves["controller"], "continuous, eq. 5", "C0", "-"),
                                 (curves["controller_sampled"], f"the FMU's discretisation ({period})", "C2", "--")])
    axes[0].set_title(f"{title}: PIPO controller u_cmd/x1, zeta_f = {model.zeta_f:g}")
    mags = np.abs(np.concatenate([curves["controller"], curves["controller_sampled"]]))
    mags = mags[np.isfinite(mags) & (mags > 0)]
    if len(mags) and mags.min() < CONTROLLER_SPAN * mags.max():     # the Tustin zero at pi/T: cut, not drawn to 1e-18
        axes[0].set_ylim(bottom=CONTROLLER_SPAN * mags.max())
    save_figure(fig, path)


def draw_loop(path: Path, curves: dict, margins: dict, title: str) -> None:
    fig, axes = new_figure(2, 1, size=(8, 6), sharex=True)
    _bode(axes, curves["f_hz"], [(curves[k], label, c, s) for k, label, c, s in LOOPS])
    axes[0].axhline(1.0, color="k", lw=0.6)
    for (key, _, color, _), name in zip(LOOPS, ("continuous", "delayed", "sampled")):
        for c in getattr(margins.get(name), "crossovers", []):
            axes[0].plot([c["hz"]], [1.0], "o", color=color, ms=4)
    axes[0].set_title(f"{title}: open loop L = H A P (closes with +1: 1 - L = 0)")
    save_figure(fig, path)


def draw_nyquist(path: Path, curves: dict, title: str) -> None:
    fig, ax = new_figure(1, 1, size=(7, 6.5))
    theta = np.linspace(0, 2 * math.pi, 361)
    ax.plot(np.cos(theta), np.sin(theta), color="0.7", lw=0.6, label="|L| = 1")
    reach = 1.5
    for key, label, color, style in LOOPS:
        v = curves[key][np.isfinite(curves[key])]
        ax.plot(v.real, v.imag, style, color=color, label=label)
        ax.plot(v.real, -v.imag, style, color=color, lw=0.5, alpha=0.5)
        reach = max(reach, 1.1 * float(np.max(np.abs(v))) if len(v) else 0.0)
    ax.plot([1.0], [0.0], "rx", ms=10, mew=2, label="critical point +1 (positive feedback)")
    lim = min(reach, 3.0)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="k", lw=0.4)
    ax.axvline(0, color="k", lw=0.4)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.set_title(f"{title}: Nyquist plot of the loop")
    ax.legend(fontsize=8, loc="lower left")
    save_figure(fig, path)


def draw_transmissibility(ax, curves: dict, floor: int) -> None:
    """One floor's |x_floor/xg| curves on ``ax`` (frequency in Hz, log axes)."""
    f = curves["f_hz"]
    for kind, label, color, style in FLOORS:
        values = curves.get(f"x{floor}_{kind}")
        if values is None:
            continue
        ok = np.isfinite(values)
        ax.loglog(f[ok], np.abs(values[ok]), style, color=color, label=label, lw=1.2 if kind != "uncontrolled" else 1.0)
    ax.set_ylabel(f"|x{floor}/xg| (m/m)")
    ax.grid(True, which="both", alpha=0.3)


def transmissibility_figure(curves: dict, floors: int, title: str):
    """(figure, axes) with one panel per floor (at most four: the first three and the last)."""
    shown = list(range(1, floors + 1)) if floors <= 4 else [1, 2, 3, floors]
    fig, axes = new_figure(len(shown), 1, size=(8, 2.2 + 2.4 * len(shown)), sharex=True, squeeze=False)
    for ax, floor in zip(axes[:, 0], shown):
        draw_transmissibility(ax, curves, floor)
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_title(f"{title}: transmissibility from ground motion under the actuator")
    axes[-1, 0].set_xlabel("frequency (Hz)")
    return fig, [ax for ax in axes[:, 0]], shown


def _transmissibility(path: Path, curves: dict, margins: dict, model, title: str) -> None:
    fig, _, _ = transmissibility_figure(curves, model.n, title)
    save_figure(fig, path)


FIGURES = {        # file name: how it is drawn, from (path, curves, margins, model, title)
    "bode_controller.png": lambda path, curves, margins, model, title: draw_controller(path, curves, model, title),
    "bode_loop.png": lambda path, curves, margins, model, title: draw_loop(path, curves, margins, title),
    "nyquist.png": lambda path, curves, margins, model, title: draw_nyquist(path, curves, title),
    "transmissibility.png": _transmissibility,
}
ON_HELPER = ("bode_loop.png", "nyquist.png", "transmissibility.png")   # drawn on a helper process when there is one


def draw_figure(name: str, out: Path, curves: dict, margins: dict, model, title: str) -> None:
    """The figure ``name`` (one of ``FIGURES``) into ``out``."""
    FIGURES[name](Path(out) / name, curves, margins, model, title)


def draw_all(out: Path, curves: dict, margins: dict, model, title: str, helper=None):
    """Every figure of the module docstring into ``out``: (the names written, ``wait``).
    With ``helper`` (a ``cosim.helper.Helper``) the figures ``ON_HELPER`` are drawn there,
    the others here, and ``wait()`` returns once the helper's are written (any it failed
    to draw drawn here then); without, all are drawn here and ``wait`` does nothing."""
    from ..cosim.helper import HelperFailed, call
    names = list(FIGURES)
    args = (out, curves, margins, model, title)
    jobs = {name: helper.submit(call, f"{__name__}:draw_figure", name, *args)
            for name in ON_HELPER} if helper is not None else {}
    for name in names:
        if name not in jobs:
            draw_figure(name, *args)

    def wait() -> None:
        for name, job in jobs.items():
            try:
                job.result()
            except HelperFailed:
                draw_figure(name, *args)
    return names, wait

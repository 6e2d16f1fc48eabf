"""Root locus of the PIPO loop against each gain g_i and against zeta_f, with the loop delay.

For each parameter value the loop's roots are those of ``1 - L(s) e^{-s tau} = 0`` at the
schedule's loop delay tau, followed from the closed-loop eigenvalues at tau = 0
(``delay.follow_roots``; the delay's own roots far in the left half plane are not drawn),
the other parameters held at the scenario's values. Gains run over (0, 1], the range of
eq. (9); zeta_f over [0.05, 1]. ``rootlocus.csv`` has one row per parameter value and
root; ``rootlocus.png`` one panel per parameter, the roots coloured by the value and the
scenario's own roots marked.
"""
from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from ..cosim.figures import new_figure, save_figure
from ..cosim.results import atomic_write
from .delay import follow_roots
from .verdict import damping_of


def variant(model, name: str, value: float):
    """The model with one parameter changed: ``g{i}`` (i as in the controller, 1..4) or zeta_f."""
    if name == "zeta_f":
        return dataclasses.replace(model, zeta_f=float(value))
    gains = list(model.gains)
    gains[int(name[1:]) - 1] = float(value)
    return dataclasses.replace(model, gains=gains)


def roots_at(model, tau: float) -> np.ndarray:
    """The loop's roots (Im >= 0) at delay tau (s), from its eigenvalues at tau = 0."""
    eig = np.linalg.eigvals(model.state_matrix(True))
    followed = follow_roots(model, eig[eig.imag >= 0], tau)
    return followed.real + 1j * np.abs(followed.imag)     # a branch gone below the axis: its conjugate


def parameters(model) -> dict:
    """{name: values} to sweep: every active gain over (0, 1], and zeta_f over [0.05, 1]."""
    out = {f"g{i + 1}": np.linspace(0.025, 1.0, 40) for i, g in enumerate(model.gains) if g != 0.0}
    out["zeta_f"] = np.linspace(0.05, 1.0, 39)
    return out


def root_locus(model, tau: float | None = None) -> dict:
    """{name: (values, [roots per value])}; tau defaults to the model's loop delay."""
    tau = model.loop_delay if tau is None else tau
    out = {}
    for name, values in parameters(model).items():
        rows = []
        for v in values:
            try:
                rows.append(roots_at(variant(model, name, v), tau))
            except ValueError:            # a loop far faster than the delay: nothing to follow
                rows.append(np.array([]))
        out[name] = (values, rows)
    return out


def write_root_locus(out: Path, model, title: str) -> list:
    """rootlocus.csv and rootlocus.png into ``out``; the names written."""
    out = Path(out)
    locus = root_locus(model)
    try:
        own = roots_at(model, model.loop_delay)
    except ValueError:               # a delay far past the loop's time scale: no root to mark
        own = np.array([], complex)

    def write(fh):
        w = csv.writer(fh)
        w.writerow(["parameter", "value", "root", "real_1_s", "imag_1_s", "frequency_hz", "damping_ratio", "loop_delay_s"])
        for name, (values, rows) in locus.items():
            for v, roots in zip(values, rows):
                for j, s in enumerate(roots):
                    w.writerow([name, f"{v:.6g}", j, f"{s.real:.10g}", f"{s.imag:.10g}",
                                f"{abs(s) / (2 * math.pi):.10g}", f"{damping_of(s):.10g}", f"{model.loop_delay:.10g}"])
    atomic_write(out / "rootlocus.csv", write)
    fig, axes = new_figure(1, len(locus), size=(4.5 * len(locus), 4.5), squeeze=False)
    for ax, (name, (values, rows)) in zip(axes[0], locus.items()):
        sc = None
        for v, roots in zip(values, rows):
            if len(roots):
                sc = ax.scatter(roots.real, roots.imag / (2 * math.pi), c=[v] * len(roots), cmap="viridis",
                                vmin=values[0], vmax=values[-1], s=9)
        ax.plot(own.real, own.imag / (2 * math.pi), "kx", ms=8, label="the scenario's roots")
        ax.axvline(0.0, color="r", lw=0.8)
        ax.set_xlabel("Re s (1/s)")
        ax.set_ylabel("Im s / 2 pi (Hz)")
        ax.set_title(f"against {name}", fontsize=10)
        if sc is not None:
            fig.colorbar(sc, ax=ax, label=name)
        else:
            ax.text(0.5, 0.5, "no roots followed to this delay", transform=ax.transAxes, ha="center", fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{title}: root locus at the loop delay {model.loop_delay * 1e3:.4g} ms")
    save_figure(fig, out / "rootlocus.png")
    return ["rootlocus.csv", "rootlocus.png"]

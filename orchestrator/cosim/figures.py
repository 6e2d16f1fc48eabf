"""Figures: one way to make and save them, and the plot of a run's recorded signals.

matplotlib is imported only here and only when a figure is drawn (the Agg backend, no
pyplot), so nothing that does not draw pays for it.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAX_SIGNALS = 12            # a run with more recorded signals gets no signal plot
PNG_COMPRESS_LEVEL = 3      # zlib level: Pillow's default 6 costs about 10 % of drawing a run plot for a 6 % smaller file
DPI = 110                   # of the PNG files, and of the figure itself: the layout is computed once, at this size


@dataclass(frozen=True)
class Margins:
    """A fixed layout in inches (left, right, top, bottom of the figure; ``hspace`` between
    rows as a fraction of a row's height): for a figure whose texts a caller can bound,
    without measuring them."""
    left: float
    right: float
    top: float
    bottom: float
    hspace: float = 0.1

    def apply(self, fig) -> None:
        w, h = fig.get_size_inches()
        fig.subplots_adjust(left=self.left / w, right=1.0 - self.right / w, top=1.0 - self.top / h,
                            bottom=self.bottom / h, hspace=self.hspace)


def new_figure(rows: int = 1, cols: int = 1, size=(9, 6), **kwargs):
    """(figure, axes) on the Agg canvas, without pyplot's global state; ``rows = 0``: no
    axes (None), for a caller that lays them out itself."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, **kwargs) if rows else None   # rows = 0: the caller lays out
    return fig, axes


def save_figure(fig, path: Path, dpi: int = DPI, margins: "Margins | None" = None) -> None:
    """Lay out and write a PNG atomically (``NAME.part`` renamed into place).

    With ``margins`` the layout is those fixed margins; without, the tight layout, applied
    once by its engine, and the figure keeps no layout engine: ``Figure.tight_layout``
    leaves a placeholder engine behind, and with any engine set ``savefig`` draws the whole
    figure once more before drawing it into the file. The tight layout measures every tick
    label, which on a figure of several panels costs more than drawing it."""
    path = Path(path)
    part = path.with_name(path.name + ".part")
    if margins is not None:
        margins.apply(fig)
    else:
        from matplotlib.layout_engine import TightLayoutEngine
        TightLayoutEngine().execute(fig)
    fig.savefig(part, dpi=dpi, format="png", pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    os.replace(part, path)


def save_canvas(fig, path: Path) -> None:
    """Write what has been drawn on ``fig``'s Agg canvas as a PNG, atomically (``NAME.part``
    renamed into place), without drawing the figure again as ``savefig`` does."""
    from PIL import Image
    path = Path(path)
    part = path.with_name(path.name + ".part")
    rgba = np.asarray(fig.canvas.buffer_rgba())
    image = Image.fromarray(rgba)
    if rgba[..., 3].min() == 255:       # opaque: RGB, a quarter less to filter and compress (15 ms of 70)
        image = image.convert("RGB")
    image.save(part, format="png", compress_level=PNG_COMPRESS_LEVEL, dpi=(fig.dpi, fig.dpi))
    os.replace(part, path)


def plot_signals(path: Path, time, signals: dict, title: str) -> str | None:
    """Every recorded signal against time, one panel per instance; a note instead when
    there are more than ``MAX_SIGNALS`` signals or nothing to plot."""
    if len(time) < 2 or not signals:
        return "no plot: nothing recorded to plot"
    if len(signals) > MAX_SIGNALS:
        return f"no plot: {len(signals)} recorded signals (more than {MAX_SIGNALS}); see results.csv"
    groups: dict = {}
    for name in signals:
        groups.setdefault(name.split(".", 1)[0], []).append(name)
    fig, axes = new_figure(len(groups), 1, size=(9, 2.2 + 1.8 * len(groups)), sharex=True, squeeze=False)
    for ax, (instance, names) in zip(axes[:, 0], groups.items()):
        for name in names:
            ax.plot(time, signals[name], label=name)
        ax.set_ylabel(instance)
        ax.legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time (s)")
    save_figure(fig, path)
    return None

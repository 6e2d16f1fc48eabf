"""Figures of matplotlib: one way to make and save them, and the fixed layouts (``Margins``)
that they and ``raster``'s figures share.

matplotlib is imported only here and only when a figure is drawn (the Agg backend, no
pyplot), so nothing that does not draw pays for it. A run's plot is drawn by ``raster``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

PNG_COMPRESS_LEVEL = 3      # zlib level of the PNG files: 6, zlib's default, takes 2.7 times as long for a 14 % smaller run plot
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

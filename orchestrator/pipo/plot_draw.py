"""The run plot's layout and drawing: what each panel shows, then the picture.

- the **layout** (``layout``): per panel the y label, scale (m -> mm or um), y limits
  (its curves padded by ``PAD``; a reference beyond ``CLIP`` times their reach is clipped
  to the axis) and legend, the time axes' limits, the title's line count and margins that
  come from what the plot holds (the longest legend label, the title's lines) without
  measuring any text;
- the **picture** (``render``): the layout drawn and written as a PNG by
  ``cosim.raster`` (Pillow, about 0.15 s), a curve of more than four points per pixel
  column drawn through the first, lowest, highest and last of each column's points
  (``columns``: the M4 reduction of Jugel et al., "M4: A Visualization-Oriented Time
  Series Data Aggregation", PVLDB 7(10), 2014), which draws the same extent in every
  column. ``figure`` draws the same layout as a matplotlib Figure, every point kept, for
  a caller who asks for the Figure itself (``Result.plot()`` without a path).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cosim import raster
from ..cosim.figures import Margins, new_figure

CLIP = 3.0                  # a reference beyond CLIP times the co-simulation's range is clipped to the axis
PAD = 0.08                  # of a linear axis's range, above and below its curves
LOG_SPAN = 1e-7             # a log axis spans at most seven decades below its top
X_MARGIN = 0.05             # of the time span, before and after (matplotlib's default margin)
CLIPPED_NOTE = "(the continuous reference leaves the axis: clipped)"
STEADY_PERIODS = 3          # periods of a sine-driven run's zoom panel


@dataclass
class Curve:
    t: np.ndarray
    y: np.ndarray
    label: str
    style: dict
    sets_limits: bool = True      # False: may be clipped by the axis (a reference)


@dataclass
class Panel:
    name: str                     # what is plotted, for the axis label
    curves: list = field(default_factory=list)
    metres: bool = True           # scaled to mm or um
    log: bool = False
    own_time: bool = False        # its own time axis (a zoom), below the others


@dataclass(frozen=True)
class Look:
    """A panel's axes as the plot draws them (values in drawn units: ``factor`` times the
    curves' own, m -> mm or um)."""
    label: str
    factor: float
    log: bool
    own_time: bool
    ylim: tuple | None            # None: no finite value bounds the axis (the drawing finds limits of its own)
    xlim: tuple
    legend: tuple                 # (label, style) of each curve


@dataclass(frozen=True)
class Layout:
    """What a plot shows: its panels' looks (in drawing order), the title's line count
    and the margins (in)."""
    looks: tuple
    heading_lines: int
    margins: Margins


def ordered(panels: list) -> list:
    """Drawing order: the panels on the shared time axis, then those with their own."""
    return [p for p in panels if not p.own_time] + [p for p in panels if p.own_time]


def limits(panel: Panel):
    """(low, high) of the curves that set the axis (own units), widened by a reference
    within ``CLIP`` times their reach; None without a finite value."""
    values = [c.y[np.isfinite(c.y)] for c in panel.curves if c.sets_limits]
    values = [v for v in values if len(v)]
    if not values:
        return None
    lo, hi = min(v.min() for v in values), max(v.max() for v in values)
    for c in panel.curves:          # a reference within reach widens the axis; beyond CLIP it is clipped
        finite = c.y[np.isfinite(c.y)]
        within = len(finite) and max(abs(finite.min()), abs(finite.max())) <= CLIP * max(abs(lo), abs(hi))
        if not c.sets_limits and within:
            lo, hi = min(lo, finite.min()), max(hi, finite.max())
    return lo, hi


def scale(panel: Panel, lim) -> tuple:
    """(factor, unit) for a displacement panel: mm, or um for small motion."""
    if not panel.metres or lim is None:
        return 1.0, ""
    peak = max(abs(lim[0]), abs(lim[1]))
    return (1e6, "um") if peak < 1e-4 else (1e3, "mm")


def _positive_floor(panel: Panel, top: float, factor: float) -> float:
    """A log axis's bottom: the decade at or below the smallest positive value of the
    curves that set it, or at or below seven decades under the top if that is higher."""
    least = min((float(np.nanmin(np.where(c.y > 0, c.y, np.nan))) * factor for c in panel.curves
                 if c.sets_limits and np.any(c.y > 0)), default=top * LOG_SPAN)
    return _decade(max(top * LOG_SPAN, least))


def _ylim(panel: Panel, lim, factor: float):
    if lim is None:
        return None
    lo, hi = lim[0] * factor, lim[1] * factor
    if panel.log:
        return (_positive_floor(panel, hi, factor), hi * 2) if hi > 0 else None
    pad = PAD * (hi - lo) if hi > lo else max(abs(hi), 1e-12)
    return lo - pad, hi + pad


def _xlim(panels: list) -> tuple:
    ends = [(float(c.t[0]), float(c.t[-1])) for p in panels for c in p.curves if len(c.t)]
    lo, hi = min(e[0] for e in ends), max(e[1] for e in ends)
    span = hi - lo
    return lo - X_MARGIN * span, hi + X_MARGIN * span


def look(panel: Panel, xlim: tuple) -> Look:
    lim = limits(panel)
    factor, unit = scale(panel, lim)
    return Look(f"{panel.name} ({unit})" if unit else panel.name, factor, panel.log, panel.own_time,
                _ylim(panel, lim, factor), xlim, tuple((c.label, tuple(sorted(c.style.items()))) for c in panel.curves))


def looks(panels: list) -> list:
    timed = [p for p in panels if not p.own_time]
    shared = _xlim(timed) if timed else None
    return [look(p, _xlim([p]) if p.own_time else shared) for p in panels]


def _decade(value: float) -> float:
    return 10.0 ** math.floor(math.log10(value))


def clipped(panels: list, chosen: list) -> bool:
    """A reference leaves its (linear) axis."""
    for p, lk in zip(panels, chosen):
        if lk.log or lk.ylim is None:
            continue
        for c in p.curves:
            finite = c.y[np.isfinite(c.y)] * lk.factor
            if not c.sets_limits and len(finite) and (finite.max() > lk.ylim[1] or finite.min() < lk.ylim[0]):
                return True
    return False


def margins(panels: list, heading_lines: int) -> Margins:
    """The run plot's layout (``raster.margins``), with room between rows for a zoom
    panel's own time axis."""
    longest = max((len(c.label) for p in panels for c in p.curves), default=10)
    return raster.margins(longest, heading_lines, hspace=0.34 if any(p.own_time for p in panels) else 0.1,
                          width_in=size(panels)[0])


def layout(panels: list, heading: str) -> tuple:
    """(panels in drawing order, their Layout, heading with the clipping note if any)."""
    panels = ordered(panels)
    chosen = looks(panels)
    if clipped(panels, chosen):
        heading += "\n" + CLIPPED_NOTE
    lines = heading.count("\n") + 1
    return panels, Layout(tuple(chosen), lines, margins(panels, lines)), heading


def size(panels: list) -> tuple:
    """The figure's (width, height) in inches."""
    return 12.0, 1.3 + 2.1 * len(panels)


def figure(panels: list, lay: Layout):
    """The matplotlib Figure of ``panels`` (drawing order) laid out as ``lay``, every point
    drawn."""
    from matplotlib.ticker import LogFormatter, NullLocator
    fig, _ = new_figure(0, size=size(panels))
    grid = fig.add_gridspec(len(panels), 1)
    shared = None
    for row, (panel, lk) in enumerate(zip(panels, lay.looks)):
        ax = fig.add_subplot(grid[row, 0], sharex=None if lk.own_time else shared)
        if not lk.own_time:
            shared = shared or ax
        for c in panel.curves:
            (ax.semilogy if lk.log else ax.plot)(c.t, _drawn(c.y, lk), label=c.label, **c.style)
        if lk.log:          # decade labels as plain text (1e-05), not mathtext, and no minor ticks
            ax.yaxis.set_major_formatter(LogFormatter(labelOnlyBase=True))
            ax.yaxis.set_minor_locator(NullLocator())
        if lk.ylim is not None:
            ax.set_ylim(*lk.ylim)
        ax.set_xlim(*lk.xlim)
        ax.set_ylabel(lk.label)
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
        if lk.own_time:
            ax.set_xlabel(time_label(lk))
    timed = [ax for ax, lk in zip(fig.axes, lay.looks) if not lk.own_time]
    for ax in timed[:-1]:
        ax.tick_params(labelbottom=False)
    if timed:
        timed[-1].set_xlabel("time (s)")
    lay.margins.apply(fig)
    return fig


def _drawn(y, lk: Look):
    y = y * lk.factor
    return np.where(y > 0, y, np.nan) if lk.log else y


def columns(t, y, lo: float, hi: float, width: int) -> tuple:
    """(t, y) cut to the first, lowest, highest and last point of each of ``width`` pixel
    columns spanning ``lo``..``hi`` (s), in time order; points outside the span are kept.
    Unchanged when that would not halve it, when t is not sorted, or y has NaN (a gap)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if len(t) <= 8 * width or hi <= lo or not np.all(np.isfinite(y)) or np.any(np.diff(t) < 0):
        return t, y
    col = np.floor((t - lo) * (width / (hi - lo)))
    col = np.where((col >= 0) & (col < width), col, -1 - np.arange(len(t)))   # outside: a column each
    starts = np.concatenate(([0], np.flatnonzero(np.diff(col)) + 1))         # of each run of one column
    runs = np.diff(np.append(starts, len(t)))
    keep = (y == np.repeat(np.minimum.reduceat(y, starts), runs)) | (y == np.repeat(np.maximum.reduceat(y, starts), runs))
    keep[starts] = keep[starts + runs - 1] = True                       # first and last
    return t[keep], y[keep]


def time_label(look: Look) -> str:
    """The x label of a panel's time axis."""
    return f"time (s): the last {STEADY_PERIODS} periods" if look.own_time else "time (s)"


def _raster_axes(panel: Panel, lk: Look, width_px: int, bottom: bool) -> raster.Axes:
    """``panel`` as ``lk`` draws it: its curves cut to ``width_px`` columns (``columns``)."""
    lines = []
    for k, c in enumerate(panel.curves):
        t, y = columns(c.t, _drawn(c.y, lk), lk.xlim[0], lk.xlim[1], width_px)
        style = c.style
        lines.append(raster.Line(t, y, style.get("color", style.get("c", f"C{k}")),
                                 style.get("lw", style.get("linewidth", 1.5)),
                                 style.get("ls", style.get("linestyle", "-")), style.get("zorder", 2.0), c.label))
    shows_time = lk.own_time or bottom      # no ylim (no finite value): raster finds limits of its own
    return raster.Axes(lines, lk.xlim, lk.ylim, lk.log, lk.label, time_label(lk) if shows_time else "", shows_time)


def render(panels: list, lay: Layout, heading: str, path: Path) -> None:
    """Write the PNG of ``panels`` (drawing order) laid out as ``lay`` to ``path``."""
    raster_figure(panels, lay, heading).save(path)


def raster_figure(panels: list, lay: Layout, heading: str) -> raster.Figure:
    """The ``raster.Figure`` of ``panels`` (drawing order) laid out as ``lay``."""
    fig_size = size(panels)
    width_px = math.ceil((fig_size[0] - lay.margins.left - lay.margins.right) * raster.DPI * raster.SCALE)
    timed = [k for k, lk in enumerate(lay.looks) if not lk.own_time]
    last = timed[-1] if timed else -1
    axes = [_raster_axes(p, lk, width_px, k == last) for k, (p, lk) in enumerate(zip(panels, lay.looks))]
    return raster.Figure(axes, fig_size, lay.margins, heading)

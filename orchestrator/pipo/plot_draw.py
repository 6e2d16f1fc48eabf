"""The run plot drawn in two stages, so that most of it can be drawn before the run ends.

- the **frame**: the figure, its axes with their limits, ticks, grid, labels and legends,
  drawn with the curves hidden; it depends on the panels' ``Layout`` alone, not on the
  curves' data. It is most of a plot's cost (0.22 of 0.27 s for sdof-paper, 0.35 of 0.42 s
  for mdof-paper).
- the **ink**: the curves, drawn onto the frame in their z-order, and the title. A curve
  of more than four points per pixel column is drawn through the first, lowest, highest
  and last of each column's points (``columns``: the M4 reduction of Jugel et al., "M4: A
  Visualization-Oriented Time Series Data Aggregation", PVLDB 7(10), 2014), which draws
  the same extent in every column; a Figure returned to the caller keeps every point.

A ``Layout`` is what the frame shows (all of it once ``settled``: every axis has fixed
limits): per panel the y label, scale, y limits and legend entries, the time axes'
limits, the title's line count and the margins. The y limits are those of the run's
*stand-in* (``plots.stand_in``: each co-simulated curve replaced by the continuous
reference it should follow) wherever its axes are no wider than the run's own and every
co-simulated curve fits in them (``choose``), else the run's own. The frame of a stand-in
made before the run, from the references alone, is then the run's frame whenever the
co-simulation follows its reference; ``render`` draws on a frame only when its layout is
the run's, so the picture is the same, byte for byte, whether the frame was drawn ahead
on the helper process or here after the run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cosim.figures import Margins, new_figure, save_canvas

CLIP = 3.0                  # a reference beyond CLIP times the co-simulation's range is clipped to the axis
PAD = 0.08                  # of a linear axis's range, above and below its curves
LOG_SPAN = 1e-7             # a log axis spans at most seven decades below its top
X_MARGIN = 0.05             # of the time span, before and after (matplotlib's default margin)
LEGEND_CHAR_IN = 0.055      # width of a character of a 7-point legend label (DejaVu Sans, average), in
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
    """A panel's axes as the frame draws them (values in drawn units: ``factor`` times the
    curves' own, m -> mm or um)."""
    label: str
    factor: float
    log: bool
    own_time: bool
    ylim: tuple | None            # None: matplotlib's autoscale (no finite value to bound the axis)
    xlim: tuple
    legend: tuple                 # (label, style) of each curve


@dataclass(frozen=True)
class Layout:
    """What a frame shows: its panels' looks (in drawing order), the title's line count
    and the margins (in)."""
    looks: tuple
    heading_lines: int
    margins: Margins

    @property
    def settled(self) -> bool:
        """Every axis has fixed limits: a frame of this layout shows no curve's data."""
        return all(look.ylim is not None for look in self.looks)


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


def _fits(panel: Panel, lk: Look) -> bool:
    """Every curve of ``panel`` that sets its axis lies within ``lk``'s limits."""
    if lk.ylim is None:
        return False
    bottom, top = lk.ylim
    deepest = lk.log and bottom <= _decade(top / 2 * LOG_SPAN)     # the widest span: what is below is cut anyway
    for c in panel.curves:
        if not c.sets_limits:
            continue
        y = c.y[np.isfinite(c.y)] * lk.factor
        if lk.log:
            y = y[y > 0]
        if len(y) and ((y.min() < bottom and not deepest) or y.max() > top):
            return False
    return True


def _decade(value: float) -> float:
    return 10.0 ** math.floor(math.log10(value))


def _same_panels(panels: list, guess: list) -> bool:
    def shape(p):
        return p.name, p.metres, p.log, p.own_time, [(c.label, c.style, c.sets_limits) for c in p.curves]
    return len(panels) == len(guess) and all(shape(p) == shape(g) for p, g in zip(panels, guess))


def _no_wider(theirs: Look, own: Look) -> bool:
    """The stand-in's axis spans at most ``1 + 2 PAD`` times the run's own (in the curves'
    units; the tops of log axes): a reference that the run's axis clips (beyond ``CLIP``)
    must not flatten the run on the stand-in's."""
    if theirs.ylim is None or own.ylim is None:
        return False
    if theirs.log:
        return theirs.ylim[1] / theirs.factor <= (1 + 2 * PAD) * own.ylim[1] / own.factor
    span = (theirs.ylim[1] - theirs.ylim[0]) / theirs.factor
    return span <= (1 + 2 * PAD) * (own.ylim[1] - own.ylim[0]) / own.factor


def choose(panels: list, guess: list | None) -> list:
    """The looks of ``panels`` (in drawing order): the stand-in's ``guess`` (its panels,
    same order) where the run has the same panels on the same time axes, every curve that
    sets an axis fits in the stand-in's limits (on a log axis of the widest span, what falls
    below it is cut either way) and no stand-in axis is much wider than the run's own
    (``_no_wider``); else the run's own."""
    own = looks(panels)
    if guess is None or not _same_panels(panels, guess):
        return own
    theirs = looks(guess)
    same_time = all(a.xlim == b.xlim for a, b in zip(own, theirs))
    close = all(_fits(p, lk) and _no_wider(lk, mine) for p, lk, mine in zip(panels, theirs, own))
    return theirs if same_time and close else own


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
    """The run plot's layout, from what it holds: room on the right for the longest legend
    label, at the top for the title's lines, and between rows for a zoom panel's own time
    axis. The values are the tight layout's on the built-in scenarios (0.77-0.79 in left,
    2.55 in right for a 37-character label, 0.52 in top for two lines, 0.58 in bottom),
    given without measuring every tick label."""
    longest = max((len(c.label) for p in panels for c in p.curves), default=10)
    zoom = any(p.own_time for p in panels)
    return Margins(left=0.85, right=0.55 + LEGEND_CHAR_IN * longest, top=0.12 + 0.2 * heading_lines, bottom=0.58,
                   hspace=0.34 if zoom else 0.1)


def layout(panels: list, guess: list | None, heading: str) -> tuple:
    """(panels in drawing order, their Layout, heading with the clipping note if any)."""
    panels = ordered(panels)
    chosen = choose(panels, ordered(guess) if guess is not None else None)
    if clipped(panels, chosen):
        heading += "\n" + CLIPPED_NOTE
    lines = heading.count("\n") + 1
    return panels, Layout(tuple(chosen), lines, margins(panels, lines)), heading


def figure(panels: list, lay: Layout, show: bool = True):
    """The figure of ``panels`` (drawing order) laid out as ``lay``, its curves hidden
    unless ``show``."""
    from matplotlib.ticker import LogFormatter, NullLocator
    fig, _ = new_figure(0, size=(12, 1.3 + 2.1 * len(panels)))
    grid = fig.add_gridspec(len(panels), 1)
    shared = None
    for row, (panel, lk) in enumerate(zip(panels, lay.looks)):
        ax = fig.add_subplot(grid[row, 0], sharex=None if lk.own_time else shared)
        if not lk.own_time:
            shared = shared or ax
        lines = [(ax.semilogy if lk.log else ax.plot)(c.t, _drawn(c.y, lk), label=c.label, **c.style)[0]
                 for c in panel.curves]
        if lk.log:          # decade labels as plain text (1e-05), not mathtext, and no minor ticks
            ax.yaxis.set_major_formatter(LogFormatter(labelOnlyBase=True))
            ax.yaxis.set_minor_locator(NullLocator())
        if lk.ylim is not None:
            ax.set_ylim(*lk.ylim)
        ax.set_xlim(*lk.xlim)
        ax.set_ylabel(lk.label)
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
        for line in lines:          # after the legend, which copies each line's look into its own
            line.set_visible(show)
        if lk.own_time:
            ax.set_xlabel(f"time (s): the last {STEADY_PERIODS} periods")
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


def frame(panels: list, lay: Layout):
    """The figure with everything but its curves and title drawn on its canvas."""
    fig = figure(panels, lay, show=False)
    fig.axes[0].set_title(" ", fontsize=10)
    fig.canvas.draw()
    return fig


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


def ink(fig, panels: list, lay: Layout, heading: str) -> None:
    """Draw ``panels``' curves (in each axes' z-order, ``columns`` of them) and the title
    onto a frame."""
    for ax, panel, lk in zip(fig.axes, panels, lay.looks):
        lines = ax.get_lines()
        lo, hi = ax.get_xlim()
        width = max(1, math.ceil(ax.bbox.width))
        for line, c in zip(lines, panel.curves):
            line.set_data(*columns(c.t, _drawn(c.y, lk), lo, hi, width))
            line.set_visible(True)
        for line in sorted(lines, key=lambda a: a.get_zorder()):
            ax.draw_artist(line)
    top = fig.axes[0]
    top.set_title(heading, fontsize=10)
    top.draw_artist(top.title)


def render(panels: list, lay: Layout, heading: str, path: Path, ahead=None) -> bool:
    """Write the PNG of ``panels`` to ``path``: on ``ahead`` ((layout, frame) drawn before)
    when its layout is ``lay``, else on a frame drawn now. True when ``ahead`` was used."""
    used = ahead is not None and lay.settled and ahead[0] == lay
    fig = ahead[1] if used else frame(panels, lay)
    ink(fig, panels, lay, heading)
    save_canvas(fig, path)
    return used

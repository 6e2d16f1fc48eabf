"""A figure of stacked line plots drawn with Pillow and written as a PNG.

The plot of a run is drawn here, not with matplotlib: importing matplotlib and drawing a
figure of five panels cost about 1.1 s, more than the rest of a run's post-processing,
where this draws and writes the same panels in about 0.14 s. What it draws: rows of
``Axes`` sharing the figure's width, each with its curves (``Line``: colour, width, solid,
dashed or dotted), a linear or log y axis with ticks, grid and labels, an x axis whose
tick labels it shows where asked, and a legend to the right; a title above the first row.

Everything is drawn at ``SCALE`` times the size and reduced by a box filter, so lines and
text are anti-aliased. Sizes are in points (1/72 in) as in matplotlib, the colours and
dash patterns are matplotlib's defaults (facts from its documentation: the "tab10" cycle,
dashes of 3.7 and 1.6 line widths, dots of 1 and 1.65), and the text is its DejaVu Sans
where matplotlib is installed (Pillow's own font otherwise). The layout is fixed by the
caller (``figures.Margins``): no text is measured to place the axes. Lines are cut to
their axes (``clipped``) before they are dashed; limits that cannot be drawn (not
finite, of zero width, not positive on a log axis) are replaced (``_sane``); values that
are not finite are gaps. The PNG is written by ``png.png_bytes``.
"""
from __future__ import annotations

import functools
import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .figures import DPI, Margins
from .png import png_bytes
from .sets import sorted_once
from .results import atomic_write

SCALE = 2                     # drawn at twice the size, then reduced: anti-aliasing
TICK_PT, TICK_PAD_PT, LABEL_PAD_PT, TITLE_PAD_PT = 3.5, 3.5, 4.0, 6.0
FONT_PT, LEGEND_PT = 10.0, 7.0
SPINE_PT, GRID_PT = 0.8, 0.3
GRID_RGB = (208, 208, 208)    # matplotlib's grid colour (#b0b0b0) at alpha 0.6 on white
CYCLE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
         "#17becf")           # matplotlib's default colour cycle ("tab10"), C0..C9
DASHES = {"-": None, "--": (3.7, 1.6), ":": (1.0, 1.65), "-.": (6.4, 1.6, 1.0, 1.6)}   # in line widths
DASH_NAMES = {"solid": "-", "dashed": "--", "dotted": ":", "dashdot": "-."}
MINUS = "\u2212"
PX_LIMIT = 1e12               # pixel coordinates beyond this are clipped to it (far outside any axes)
MAX_LEGEND_SHARE = 0.4        # of the figure's width, at most, for the legends (longer labels are cut)


@dataclass
class Line:
    """A curve: ``x``, ``y`` in data units; ``width`` in points; ``dash`` a key of DASHES
    or of DASH_NAMES (another draws solid)."""
    x: np.ndarray
    y: np.ndarray
    color: str = "C0"
    width: float = 1.5
    dash: str = "-"
    zorder: float = 2.0
    label: str | None = None


@dataclass
class Axes:
    """One row: its lines, limits (data units; None or limits that cannot be drawn: the
    lines' own), labels, and whether its x tick labels show."""
    lines: list
    xlim: tuple | None
    ylim: tuple | None
    log_y: bool = False
    ylabel: str = ""
    xlabel: str = ""
    x_tick_labels: bool = True
    legend: bool = True


NAMED = {"k": "#000000", "w": "#ffffff", "r": "#ff0000", "g": "#008000", "b": "#0000ff", "c": "#00bfbf",
         "m": "#bf00bf", "y": "#bfbf00", "black": "#000000", "white": "#ffffff", "red": "#ff0000", "green": "#008000",
         "blue": "#0000ff", "grey": "#808080", "gray": "#808080",
         **{f"tab:{n}": c for n, c in zip(("blue", "orange", "green", "red", "purple", "brown", "pink", "gray", "olive",
                                           "cyan"), CYCLE)}}     # matplotlib's one-letter, basic and "tab:" names


def rgb(color) -> tuple:
    """(r, g, b) 0-255 of a matplotlib colour string: "C0", "C1", ... (the cycle), a name
    of ``NAMED``, a grey level "0.55", or "#rrggbb"; ValueError for anything else."""
    text = str(color)
    if len(text) >= 2 and text[0] == "C" and text[1:].isdigit():
        text = CYCLE[int(text[1:]) % len(CYCLE)]
    text = NAMED.get(text, text)
    if text.startswith("#") and len(text) == 7:
        return tuple(int(text[i:i + 2], 16) for i in (1, 3, 5))
    try:
        level = float(text)              # a grey level
    except ValueError:
        level = math.nan
    if not 0.0 <= level <= 1.0:
        raise ValueError(f"not a colour: {color!r}")
    return (round(level * 255),) * 3


@functools.lru_cache(maxsize=None)
def _font_file() -> str | None:
    """matplotlib's DejaVu Sans, found without importing matplotlib; None without it."""
    spec = importlib.util.find_spec("matplotlib")
    for place in (spec.submodule_search_locations or []) if spec else []:
        path = Path(place) / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"
        if path.is_file():
            return str(path)
    return None


_FONTS: dict = {}      # size (px) -> font, for the process: a font is read from its file once


def _font(size_px: float):
    if size_px not in _FONTS:
        from PIL import ImageFont
        file = _font_file()
        _FONTS[size_px] = ImageFont.truetype(file, size_px) if file else ImageFont.load_default(size_px)
    return _FONTS[size_px]


class _Painter:
    """The canvas at ``SCALE``: sizes in points converted to its pixels, fonts by size."""

    def __init__(self, size_in: tuple, dpi: int):
        from PIL import Image, ImageDraw
        self.dpi = dpi
        self.px_per_pt = dpi / 72.0 * SCALE
        self.width, self.height = (round(v * dpi * SCALE) for v in size_in)
        self.image = Image.new("RGB", (self.width, self.height), "white")
        self.draw = ImageDraw.Draw(self.image)

    def px(self, points: float) -> float:
        return points * self.px_per_pt

    def font(self, points: float):
        return _font(self.px(points))

    def text(self, xy, text: str, points: float, anchor: str, fill=(0, 0, 0)) -> None:
        self.draw.text(xy, text, font=self.font(points), anchor=anchor, fill=fill)

    def text_width(self, text: str, points: float) -> float:
        return self.font(points).getlength(text)

    def vertical_text(self, xy, text: str, points: float) -> None:
        """``text`` turned a quarter anticlockwise, centred at ``xy``."""
        from PIL import Image, ImageDraw
        font = self.font(points)
        left, top, right, bottom = font.getbbox(text)
        strip = Image.new("L", (max(1, math.ceil(right - left)), max(1, math.ceil(bottom - top))), 0)
        ImageDraw.Draw(strip).text((-left, -top), text, font=font, fill=255)
        strip = strip.rotate(90, expand=True)
        at = (round(xy[0] - strip.width / 2), round(xy[1] - strip.height / 2))
        self.image.paste((0, 0, 0), (*at, at[0] + strip.width, at[1] + strip.height), strip)

    def png(self) -> bytes:
        """Reduced to the figure's size, as a PNG file's bytes (``png_bytes``)."""
        return png_bytes(np.asarray(self.image.reduce(SCALE)), self.dpi)

    def save(self, path: Path) -> None:
        """``png()`` written atomically (``results.atomic_write``)."""
        data = self.png()
        atomic_write(path, lambda fh: fh.write(data), binary=True)


# ---------------------------------------------------------------------------- ticks

def linear_ticks(lo: float, hi: float, most: int) -> list:
    """Values in ``lo``..``hi`` at a step of 1, 2, 2.5 or 5 times a power of ten, the
    smallest step that gives at most ``most`` of them."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return []
    raw = (hi / 2 - lo / 2) / max(1, most - 1) * 2          # halves first: a span beyond the largest float
    if not math.isfinite(raw) or raw <= 0:
        return []
    power = 10.0 ** math.floor(math.log10(raw))
    for mult in (1.0, 2.0, 2.5, 5.0, 10.0, 20.0):
        step = mult * power
        first, last = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
        if last - first + 1 <= most:
            return [k * step for k in range(first, last + 1)]
    return [lo, hi]


def log_ticks(lo: float, hi: float, most: int = 8) -> list:
    """The decades in ``lo``..``hi`` (> 0), every n-th where more than ``most``; within less
    than two decades, 1, 2 and 5 times each power of ten."""
    if not (0 < lo < hi and math.isfinite(hi)):
        return []
    first, last = math.ceil(math.log10(lo) - 1e-9), math.floor(math.log10(hi) + 1e-9)
    if last - first < 1:
        return [m * 10.0 ** k for k in range(first - 1, last + 1) for m in (1.0, 2.0, 5.0)
                if lo * (1 - 1e-9) <= m * 10.0 ** k <= hi * (1 + 1e-9)]
    every = max(1, math.ceil((last - first + 1) / most))
    return [10.0 ** k for k in range(first, last + 1) if (k - first) % every == 0]


def tick_labels(values: list, log: bool = False) -> list:
    """Labels of tick ``values`` that tell them apart: on a linear axis as few decimals as
    give each exactly, or, below 1e-4 or from 1e5, scientific notation with as many digits
    as the step needs; decades as 0.01 .. 1000 or 1e-05 (2 and 5 times them where a log axis
    has those too)."""
    if log:
        return [_signed(f"{v:g}" if 1e-3 <= v <= 1e3 else f"{v:.0e}") for v in values]
    if not values:
        return []
    big = max(abs(v) for v in values)
    step = min((b - a for a, b in zip(values, values[1:])), default=big) or big or 1.0
    if big >= 1e5 or (0 < big and step < 1e-4):
        digits = max(1, math.ceil(math.log10(big / step) - 1e-9) + 1)
        return [_signed("0" if abs(v) < 1e-9 * step else f"{v:.{digits}g}") for v in values]
    for decimals in range(0, 8):
        if all(abs(round(v, decimals) - v) <= 1e-6 * step for v in values):
            break
    return [_signed(f"{0.0 if abs(v) < 1e-9 * step else v:.{decimals}f}") for v in values]


def _signed(text: str) -> str:
    return text.replace("-", MINUS)


# ---------------------------------------------------------------------------- curves

def _to_px(values, lo: float, hi: float, start: float, span: float, log: bool, flip: bool):
    """Pixel positions of ``values`` on an axis ``lo``..``hi`` (sane limits: ``_sane``);
    a value that is not finite (or not positive on a log axis) is NaN: a gap."""
    v = np.asarray(values, float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if log:
            v = np.where(v > 0, np.log10(np.where(v > 0, v, 1.0)), np.nan)
            lo, hi = math.log10(lo), math.log10(hi)
        v = np.where(np.isfinite(v), v, np.nan)
        frac = (v / 2 - lo / 2) / (hi / 2 - lo / 2)
        out = start + (1.0 - frac if flip else frac) * span
    return np.clip(out, -PX_LIMIT, PX_LIMIT)                 # NaN stays NaN


def _sane(lim, log: bool, values: list) -> tuple:
    """Limits an axis can draw: ``lim`` where it is finite (positive on a log axis), else
    those of ``values`` (arrays: ``value_limits``); a range of zero width widened as
    matplotlib does (5 % each side, or 1 around zero); (-1, 1) or (0.1, 10) without data."""
    ok = lim is not None and all(math.isfinite(v) for v in lim) and (min(lim) > 0 or not log)
    lo, hi = lim if ok else (value_limits(values, log) or ((0.1, 10.0) if log else (-1.0, 1.0)))
    if hi < lo:
        lo, hi = hi, lo
    if hi / 2 - lo / 2 <= 0.5e-12 * max(abs(lo), abs(hi)):      # halves: a span beyond the largest float
        if log:
            return lo / 2, lo * 2
        pad = 0.05 * abs(lo) if lo else 1.0
        return lo - pad, hi + pad
    return float(lo), float(hi)


def _runs(x, y) -> list:
    """The stretches of finite points of a curve: [(x, y), ...], two points or more each."""
    finite = np.isfinite(x) & np.isfinite(y)
    if finite.all():
        return [(x, y)] if len(x) > 1 else []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], finite.view(np.int8), [0]))))
    return [(x[a:b], y[a:b]) for a, b in zip(edges[::2], edges[1::2]) if b - a > 1]


def clipped(x, y, box: tuple) -> list:
    """The parts of a polyline (finite px) inside ``box`` (x0, y0, x1, y1): [(x, y), ...],
    each segment cut where it crosses the box (Liang and Barsky, "A new concept and method
    for line clipping", ACM TOG 3(1), 1984), the segments outside dropped."""
    x0, y0, x1, y1 = box
    ax, ay, dx, dy = x[:-1], y[:-1], np.diff(x), np.diff(y)
    enter, leave = np.zeros(len(dx)), np.ones(len(dx))
    visible = np.ones(len(dx), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for p, q in ((-dx, ax - x0), (dx, x1 - ax), (-dy, ay - y0), (dy, y1 - ay)):
            t = q / p
            enter = np.where(p < 0, np.maximum(enter, t), enter)
            leave = np.where(p > 0, np.minimum(leave, t), leave)
            visible &= ~((p == 0) & (q < 0))
    visible &= enter <= leave
    if visible.all() and not enter.any() and (leave == 1).all():
        return [(x, y)]
    idx = np.flatnonzero(visible)
    if not len(idx):
        return []
    sx, sy = ax[idx] + enter[idx] * dx[idx], ay[idx] + enter[idx] * dy[idx]
    ex, ey = ax[idx] + leave[idx] * dx[idx], ay[idx] + leave[idx] * dy[idx]
    joined = (np.diff(idx) == 1) & (leave[idx[:-1]] == 1) & (enter[idx[1:]] == 0)   # one run goes on
    starts = np.concatenate(([0], np.flatnonzero(~joined) + 1))
    ends = np.append(starts[1:], len(idx))
    return [(np.concatenate(([sx[a]], ex[a:b])), np.concatenate(([sy[a]], ey[a:b]))) for a, b in zip(starts, ends)]


def dashed(x, y, pattern: tuple) -> tuple:
    """A polyline (px) cut by a dash ``pattern`` (on, off, ... in px): (x, y, pieces) with
    the dashes' ends inserted among the points, and each drawn piece as a (first, last)
    index pair into them, from the start of a dash to its end along the line."""
    s = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    period = float(sum(pattern))
    if s[-1] <= 0 or period <= 0:
        return x, y, []
    offsets = np.cumsum((0.0,) + tuple(pattern))[:-1]              # where each on and off part starts
    periods = np.arange(math.ceil(s[-1] / period) + 1) * period
    bounds = (periods[:, None] + offsets[None, :]).ravel()
    at = sorted_once(np.concatenate((s, bounds[bounds < s[-1]])))   # np.union1d's values
    mids = (at[:-1] + at[1:]) / 2
    on = (np.searchsorted(offsets, np.mod(mids, period), side="right") - 1) % 2 == 0
    edges = np.flatnonzero(np.diff(np.concatenate(([0], on.view(np.int8), [0]))))
    return np.interp(at, s, x), np.interp(at, s, y), list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _stroke(draw, x, y, color: tuple, width_px: float, dash) -> None:
    width = max(1, round(width_px))
    if dash is None:
        pieces = [(0, len(x) - 1)]
    else:
        x, y, pieces = dashed(x, y, tuple(d * width_px for d in dash))
        if max(dash[0::2]) <= DOT_LENGTH and pieces:
            _dots(draw, x, y, pieces, color, width)
            return
    flat = np.empty(2 * len(x))
    flat[0::2], flat[1::2] = x, y
    flat = flat.tolist()
    for first, last in pieces:
        draw.line(flat[2 * first:2 * last + 2], fill=color, width=width)


DOT_LENGTH = 1.0         # line widths: a dash pattern whose every dash is this short or shorter draws dots


def _dots(draw, x, y, pieces: list, color: tuple, width: int) -> None:
    """A dotted line's dashes as blocks centred on each dash, ``width`` px across the line
    and one more along it (what Pillow inks for a line one width long), in one call: at
    twice the PNG's size the dots reduce to what a line per dash gives (a line per dash:
    2700 calls, 10 ms, on a three-floor run plot)."""
    first, last = np.array(pieces).T
    cx, cy = (x[first] + x[last]) / 2, (y[first] + y[last]) / 2
    along_x = np.abs(x[last] - x[first]) >= np.abs(y[last] - y[first])
    flat = [_block(cx[along_x], cy[along_x], width + 1, width), _block(cx[~along_x], cy[~along_x], width, width + 1)]
    draw.point(np.concatenate(flat).tolist(), fill=color)


def _block(cx, cy, nx: int, ny: int):
    """The pixels of an ``nx`` by ``ny`` block centred on each (cx, cy): x, y, x, y, ..."""
    ox, oy = np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2
    px = np.floor(cx[:, None, None] + ox[None, None, :] + 0.5) + np.zeros((1, ny, 1))
    py = np.floor(cy[:, None, None] + oy[None, :, None] + 0.5) + np.zeros((1, 1, nx))
    flat = np.empty(2 * px.size, np.int64)
    flat[0::2], flat[1::2] = px.ravel(), py.ravel()
    return flat


# ---------------------------------------------------------------------------- the figure

@dataclass
class _Box:
    left: float
    top: float
    width: float
    height: float

    @property
    def right(self) -> float:
        return self.left + self.width

    @property
    def bottom(self) -> float:
        return self.top + self.height


@dataclass
class Figure:
    """Rows of ``axes`` on a figure of ``size`` (in), laid out by ``margins``, with a
    ``title`` (lines separated by newlines) above the first row."""
    axes: list
    size: tuple
    margins: Margins
    title: str = ""
    dpi: int = DPI

    def boxes(self, scale: int = SCALE) -> list:
        """Each row's axes box in pixels of the figure drawn at ``scale`` (1: the PNG's)."""
        px = self.dpi * scale
        m = self.margins
        left, right = m.left * px, (self.size[0] - m.right) * px
        top, bottom = m.top * px, (self.size[1] - m.bottom) * px
        n = len(self.axes)
        row = (bottom - top) / (n + (n - 1) * m.hspace)
        if right - left < 1 or row < 1:
            raise ValueError(f"a figure of {self.size[0]:g} x {self.size[1]:g} in has no room for its axes "
                             f"inside its margins")
        return [_Box(left, top + k * row * (1 + m.hspace), right - left, row) for k in range(n)]

    def save(self, path: Path) -> None:
        """Draw the figure and write it to ``path`` (PNG)."""
        self._painted().save(path)

    def png(self) -> bytes:
        """Draw the figure: the bytes of its PNG file."""
        return self._painted().png()

    def _painted(self) -> _Painter:
        p = _Painter(self.size, self.dpi)
        boxes = self.boxes()
        for ax, box in zip(self.axes, boxes):
            _draw_axes(p, ax, box)
        if self.title and boxes:
            p.draw.multiline_text((boxes[0].left + boxes[0].width / 2, boxes[0].top - p.px(TITLE_PAD_PT)), self.title,
                                  font=p.font(FONT_PT), anchor="md", align="center", fill=(0, 0, 0))
        return p


KEPT_BLOCK_BYTES = 1 << 20     # Pillow's image memory in blocks of this size ...
KEPT_BLOCKS = 64               # ... and this many of them kept when an image is freed (64 MiB at most)


def keep_image_memory() -> None:
    """Have Pillow keep the memory of the images it frees for the next (its block
    allocator, ``KEPT_BLOCKS`` blocks of ``KEPT_BLOCK_BYTES``), in a process that draws
    more than one figure. Pillow frees an image's memory by default, and the next
    canvas, five megapixels at ``SCALE`` for a run plot, is new memory that the system
    supplies page by page as it is first painted. Blocks of one size serve any image of a
    figure's width, whatever its height: the run plot that follows ``warm``'s figure, and
    the run plot of a three-floor chain 75 -> 68 ms (one helper's first plot after
    ``plots.warm``)."""
    from PIL import Image
    if Image.core.get_blocks_max() < KEPT_BLOCKS:
        Image.core.set_block_size(KEPT_BLOCK_BYTES)
        Image.core.set_blocks_max(KEPT_BLOCKS)


def warm() -> None:
    """Draw a small figure of every kind of mark and throw it away: a process that will
    draw later (a helper, while the loop steps) then has the fonts read, the modules
    imported and the code paths run once, and its first real figure costs what any other
    does (0.02-0.04 s less); and it keeps Pillow's image memory (``keep_image_memory``)."""
    keep_image_memory()
    x = np.linspace(0.0, 1.0, 64)
    lines = [Line(x, np.sin(6 * x), "C0", label="a"), Line(x, np.cos(6 * x), "k", 0.8, ":", label="b"),
             Line(x, 0.5 * x, "0.55", 1.0, "--", label="c")]
    rows = [Axes(lines, (0.0, 1.0), None, ylabel="y (m)"),
            Axes([Line(x, np.exp(-4 * x))], (0.0, 1.0), None, log_y=True, xlabel="time (s)")]
    Figure(rows, (3.0, 2.5), margins(1, 2, width_in=3.0), "warm\nup").png()


def _draw_axes(p: _Painter, ax: Axes, box: _Box) -> None:
    from PIL import Image, ImageDraw
    layer = Image.new("RGB", (max(1, round(box.width)), max(1, round(box.height))), "white")
    draw = ImageDraw.Draw(layer)
    xlim = _sane(ax.xlim, False, [ln.x for ln in ax.lines])
    ylim = _sane(ax.ylim, ax.log_y, [ln.y for ln in ax.lines])
    xt = linear_ticks(*xlim, max(3, int(box.width / p.px(60))))
    yt = log_ticks(*ylim) if ax.log_y else linear_ticks(*ylim, max(3, int(box.height / p.px(28))))
    xs = _to_px(xt, *xlim, 0.0, layer.width, False, False)
    ys = _to_px(yt, *ylim, 0.0, layer.height, ax.log_y, True)
    grid = max(1, round(p.px(GRID_PT)))
    for x in xs:
        draw.line([x, 0, x, layer.height], fill=GRID_RGB, width=grid)
    for y in ys:
        draw.line([0, y, layer.width, y], fill=GRID_RGB, width=grid)
    for line in sorted(ax.lines, key=lambda ln: ln.zorder):
        width = p.px(line.width)
        lx = _to_px(line.x, *xlim, 0.0, layer.width, False, False)
        ly = _to_px(line.y, *ylim, 0.0, layer.height, ax.log_y, True)
        inside = (-width, -width, layer.width + width, layer.height + width)
        for rx, ry in _runs(lx, ly):
            for cx, cy in clipped(rx, ry, inside):
                _stroke(draw, cx, cy, rgb(line.color), width, _dash(line.dash))
    p.image.paste(layer, (round(box.left), round(box.top)))
    _spines_and_ticks(p, ax, box, xt, yt, xs, ys)
    if ax.legend:
        _legend(p, ax, box)


def _dash(style: str):
    return DASHES.get(DASH_NAMES.get(style, style))


def _spines_and_ticks(p: _Painter, ax: Axes, box: _Box, xt, yt, xs, ys) -> None:
    d, black = p.draw, (0, 0, 0)
    spine, tick = max(1, round(p.px(SPINE_PT))), p.px(TICK_PT)
    d.rectangle([round(box.left), round(box.top), round(box.right), round(box.bottom)], outline=black, width=spine)
    for x in xs:
        d.line([box.left + x, box.bottom, box.left + x, box.bottom + tick], fill=black, width=spine)
    for y in ys:
        d.line([box.left - tick, box.top + y, box.left, box.top + y], fill=black, width=spine)
    pad = tick + p.px(TICK_PAD_PT)
    below = box.bottom + pad
    if ax.x_tick_labels:
        for x, label in zip(xs, tick_labels(xt)):
            p.text((box.left + x, below), label, FONT_PT, "mt")
        below += p.px(FONT_PT * 1.2)
    widest = 0.0
    for y, label in zip(ys, tick_labels(yt, ax.log_y)):
        p.text((box.left - pad, box.top + y), label, FONT_PT, "rm")
        widest = max(widest, p.text_width(label, FONT_PT))
    if ax.ylabel:
        centre = max(box.left - pad - widest - p.px(LABEL_PAD_PT) - p.px(FONT_PT) / 2, p.px(FONT_PT) * 0.7)
        p.vertical_text((centre, box.top + box.height / 2), ax.ylabel, FONT_PT)
    if ax.xlabel:
        p.text((box.left + box.width / 2, below + p.px(LABEL_PAD_PT)), ax.xlabel, FONT_PT, "mt")


def _legend(p: _Painter, ax: Axes, box: _Box) -> None:
    """The labelled lines, top down, to the right of ``box`` (matplotlib's legend spacing:
    a border of 0.4, lines of 2 and a gap of 0.8 font sizes, rows 0.5 apart); a label
    longer than the room left is cut, with an ellipsis."""
    em = p.px(LEGEND_PT)
    x = box.right + 0.01 * box.width + 0.4 * em
    y = box.top + 0.4 * em + em / 2
    room = p.width - (x + 2.8 * em) - 0.2 * em
    for line in ax.lines:
        if not line.label:
            continue
        sx = np.array([x, x + 2.0 * em])
        _stroke(p.draw, sx, np.array([y, y]), rgb(line.color), p.px(line.width), _dash(line.dash))
        p.text((x + 2.8 * em, y), _fitted(p, line.label, room), LEGEND_PT, "lm")
        y += 1.5 * em


def _fitted(p: _Painter, label: str, room: float) -> str:
    if p.text_width(label, LEGEND_PT) <= room:
        return label
    keep = len(label)
    while keep > 1 and p.text_width(label[:keep] + "\u2026", LEGEND_PT) > room:
        keep = max(1, int(keep * 0.8)) if keep > 40 else keep - 1
    return label[:keep] + "\u2026"


def data_limits(lines: list, log: bool = False, margin: float = 0.05) -> tuple | None:
    """``value_limits`` of ``lines``' y."""
    return value_limits([ln.y for ln in lines], log, margin)


def value_limits(arrays: list, log: bool = False, margin: float = 0.05) -> tuple | None:
    """(low, high) of the finite values of ``arrays`` (positive on a log axis), widened by
    ``margin`` of the span on each side (of the decades on a log axis); None without a
    value."""
    values = [np.asarray(a, float) for a in arrays]
    values = [v[np.isfinite(v) & ((v > 0) if log else True)] for v in values]
    values = [v for v in values if len(v)]
    if not values:
        return None
    lo, hi = float(min(v.min() for v in values)), float(max(v.max() for v in values))
    if log:
        a, b = math.log10(lo), math.log10(hi)
        pad = margin * (b - a) if b > a else 0.5
        return 10.0 ** (a - pad), 10.0 ** (b + pad)
    span = hi / 2 - lo / 2                    # halves: a span beyond the largest float
    pad = 2 * margin * span if span > 0 else max(abs(hi), 1.0) * margin
    return max(lo - pad, -np.finfo(float).max), min(hi + pad, np.finfo(float).max)


# ---------------------------------------------------------------------------- a run's recorded signals

MAX_SIGNALS = 12              # a run with more recorded signals gets no signal plot
LEGEND_CHAR_IN = 0.055        # width of an average character of a 7-point legend label (DejaVu Sans), in


def plot_signals(path: Path, time, signals: dict, title: str) -> str | None:
    """Every recorded signal against ``time`` (s), one row per instance, written to
    ``path``; a note instead when there are more than ``MAX_SIGNALS`` signals or nothing
    to plot."""
    if len(time) < 2 or not signals:
        return "no plot: nothing recorded to plot"
    if len(signals) > MAX_SIGNALS:
        return f"no plot: {len(signals)} recorded signals (more than {MAX_SIGNALS}); see results.csv"
    groups: dict = {}
    for name in signals:
        groups.setdefault(name.split(".", 1)[0], []).append(name)
    t = np.asarray(time, float)
    span = t[-1] - t[0]
    xlim = (t[0] - 0.05 * span, t[-1] + 0.05 * span)            # matplotlib's default margins
    rows = []
    for k, (instance, names) in enumerate(groups.items()):
        lines = [Line(t, np.asarray(signals[n], float), f"C{j % len(CYCLE)}", label=n) for j, n in enumerate(names)]
        last = k == len(groups) - 1
        rows.append(Axes(lines, xlim, data_limits(lines) or (-1.0, 1.0), ylabel=instance,
                         xlabel="time (s)" if last else "", x_tick_labels=last))
    Figure(rows, (12.0, 1.3 + 1.8 * len(groups)), margins(max(map(len, signals)), title.count("\n") + 1), title).save(path)
    return None


def margins(longest_label: int, heading_lines: int, hspace: float = 0.1, width_in: float = 12.0) -> Margins:
    """The layout of a figure ``width_in`` wide of rows with legends on their right: room
    for the longest legend label (characters; at most ``MAX_LEGEND_SHARE`` of the width,
    a longer label is cut), the title's lines and the axis labels. The values are those of
    matplotlib's tight layout on figures of this kind (0.77-0.79 in left, 2.55 in right for
    a 37-character label, 0.52 in top for two lines, 0.58 in bottom), given without
    measuring any text."""
    right = min(0.55 + LEGEND_CHAR_IN * longest_label, MAX_LEGEND_SHARE * width_in)
    return Margins(left=0.85, right=right, top=0.12 + 0.2 * heading_lines, bottom=0.58, hspace=hspace)

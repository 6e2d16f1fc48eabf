"""The raster figure (orchestrator/cosim/raster.py): ticks, their labels, dashes, colours,
and what a drawn figure holds where."""
from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from orchestrator.cosim import png, raster
from orchestrator.cosim.figures import Margins


@pytest.mark.parametrize("lo, hi, most", [(0.0, 20.0, 9), (-0.7, 0.31, 6), (1e-6, 3.3e-6, 5), (-1234.0, 987.0, 7),
                                          (0.0, 1.0, 3), (12.5, 12.6, 6)])
def test_linear_ticks_are_round_steps_inside_the_range(lo, hi, most):
    ticks = raster.linear_ticks(lo, hi, most)
    assert 2 <= len(ticks) <= most
    assert lo - 1e-12 * abs(hi - lo) <= ticks[0] and ticks[-1] <= hi + 1e-12 * abs(hi - lo)
    step = ticks[1] - ticks[0]
    assert np.allclose(np.diff(ticks), step)
    mantissa = step / 10.0 ** math.floor(math.log10(step))
    assert min(abs(mantissa - m) for m in (1.0, 2.0, 2.5, 5.0)) < 1e-9
    finer = [m for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * 10.0 ** math.floor(math.log10(step)) < step * (1 - 1e-9)]
    for m in finer:                                   # the smallest step that fits: any finer gives too many
        s = m * 10.0 ** math.floor(math.log10(step))
        assert math.floor(hi / s + 1e-9) - math.ceil(lo / s - 1e-9) + 1 > most


def test_tick_labels_have_the_decimals_the_step_needs_and_a_true_minus():
    assert raster.tick_labels([0.0, 2.5, 5.0, 7.5]) == ["0.0", "2.5", "5.0", "7.5"]
    assert raster.tick_labels([-50.0, 0.0, 50.0]) == ["\u221250", "0", "50"]
    assert raster.tick_labels([-0.2, -0.1, 0.0, 0.1]) == ["\u22120.2", "\u22120.1", "0.0", "0.1"]
    assert raster.tick_labels([1e-5, 2e-5]) == ["1e\u221205", "2e\u221205"]
    assert raster.tick_labels([0.01, 0.1, 1.0, 10.0, 1e5], log=True) == ["0.01", "0.1", "1", "10", "1e+05"]
    assert raster.log_ticks(0.003, 200.0) == [0.01, 0.1, 1.0, 10.0, 100.0]
    assert len(raster.log_ticks(1e-12, 1.0, most=8)) <= 8


def test_dashes_cover_their_share_of_the_line():
    """A straight line of 1000 px under (on 10, off 5): 67 dashes of 10 px (the last cut at
    the end), 2/3 of the length drawn, each dash starting a period after the last."""
    x = np.linspace(0.0, 1000.0, 7)
    y = np.zeros_like(x)
    px, py, pieces = raster.dashed(x, y, (10.0, 5.0))
    lengths = [px[b] - px[a] for a, b in pieces]
    assert len(pieces) == 67 and np.allclose(lengths[:-1], 10.0) and lengths[-1] == pytest.approx(10.0)
    assert np.allclose([px[a] for a, _ in pieces], 15.0 * np.arange(67))
    assert sum(lengths) == pytest.approx(1000 * 2 / 3, abs=10)


class _Counting:
    """An ImageDraw that counts the calls of its ``line`` and ``point``."""

    def __init__(self, draw):
        self.draw, self.calls = draw, {"line": 0, "point": 0}

    def line(self, *args, **kwargs):
        self.calls["line"] += 1
        return self.draw.line(*args, **kwargs)

    def point(self, *args, **kwargs):
        self.calls["point"] += 1
        return self.draw.point(*args, **kwargs)


@pytest.mark.parametrize("slope", [0.0, 0.2, 1.0, 5.0])
def test_a_dotted_line_inks_what_a_line_per_dot_inks(slope):
    """A dotted line (the run plot's reference: 0.8 pt, 2.4 px on the canvas) is drawn in
    one ``point`` call against a Pillow line per dash: one dot per dash, each where its
    dash is, and about as much ink (blocks square to the axes: less on a slant)."""
    from PIL import Image, ImageDraw
    along = np.linspace(0.0, 480.0, 50)                  # px, on a line of that slope
    x, y = 10.0 + along / np.hypot(1.0, slope), 10.0 + along * slope / np.hypot(1.0, slope)
    pattern = raster.DASHES[":"]
    px, py, pieces = raster.dashed(x, y, tuple(d * 2.4 for d in pattern))
    images = []
    for per_dash in (False, True):
        image = Image.new("L", (500, 500), 0)
        draw = _Counting(ImageDraw.Draw(image))
        if per_dash:
            for a, b in pieces:
                draw.line([px[a], py[a], px[b], py[b]], fill=255, width=2)
        else:
            raster._stroke(draw, x, y, 255, 2.4, pattern)
            assert draw.calls == {"line": 0, "point": 1}
        images.append(np.asarray(image) > 0)
    dots, lines = images
    assert 0.7 < dots.sum() / lines.sum() < 1.15
    for a, b in pieces:                                   # every dash's centre is inked
        cx, cy = int(round((px[a] + px[b]) / 2)), int(round((py[a] + py[b]) / 2))
        assert dots[cy - 1:cy + 2, cx - 1:cx + 2].any()
    from scipy import ndimage
    assert ndimage.label(dots)[1] == len(pieces)          # one dot per dash, apart from the others


def test_colours_are_matplotlibs():
    assert raster.rgb("C0") == (0x1F, 0x77, 0xB4)
    assert raster.rgb("C3") == (0xD6, 0x27, 0x28)
    assert raster.rgb("k") == (0, 0, 0)
    assert raster.rgb("0.55") == (140, 140, 140)
    with pytest.raises(ValueError):
        raster.rgb("1.5")


def _figure(lines, ylim=(-1.0, 1.0), log=False):
    axes = raster.Axes(lines, (0.0, 1.0), ylim, log_y=log, ylabel="y (mm)", xlabel="time (s)")
    return raster.Figure([axes], (6.0, 3.0), Margins(left=0.8, right=1.5, top=0.4, bottom=0.6), "a title")


def test_a_line_is_drawn_where_its_values_are_and_clipped_to_its_axes(tmp_path):
    """y = 0.5 on (-1, 1) is drawn a quarter down the axes box, in its colour; a line at
    y = 3 (above the axis) leaves nothing in the box nor above it."""
    t = np.linspace(0.0, 1.0, 50)
    fig = _figure([raster.Line(t, np.full_like(t, 0.5), "C3", 1.0), raster.Line(t, np.full_like(t, 3.0), "C2", 1.0)])
    fig.save(tmp_path / "f.png")
    image = np.asarray(Image.open(tmp_path / "f.png").convert("RGB")).astype(int)
    assert image.shape == (330, 660, 3)
    (box,) = fig.boxes(scale=1)
    red, green = np.array(raster.rgb("C3")), np.array(raster.rgb("C2"))
    rows = np.flatnonzero((np.abs(image[:, round(box.left + box.width / 2)] - red).sum(axis=1) < 90))
    assert len(rows) and abs(rows.mean() - (box.top + box.height / 4)) < 1.5
    inside_and_above = image[:round(box.bottom), round(box.left):round(box.right)]
    assert not (np.abs(inside_and_above - green).sum(axis=2) < 90).any()


def test_a_log_axis_puts_each_decade_at_its_share_of_the_height(tmp_path):
    """y = 1 on a log axis from 0.01 to 100 is drawn halfway down."""
    t = np.linspace(0.0, 1.0, 50)
    fig = _figure([raster.Line(t, np.ones_like(t), "C0", 1.0)], ylim=(0.01, 100.0), log=True)
    fig.save(tmp_path / "f.png")
    image = np.asarray(Image.open(tmp_path / "f.png").convert("RGB")).astype(int)
    (box,) = fig.boxes(scale=1)
    rows = np.flatnonzero((np.abs(image[:, round(box.left + box.width / 3)] - np.array(raster.rgb("C0"))).sum(axis=1)
                           < 90))
    assert len(rows) and abs(rows.mean() - (box.top + box.height / 2)) < 1.5


def test_gaps_and_values_far_off_the_axis_are_drawn_without_error(tmp_path):
    t = np.linspace(0.0, 1.0, 200)
    y = np.sin(20 * t)
    y[50:60] = np.nan
    y[100] = 1e300
    y[101] = -np.inf
    fig = _figure([raster.Line(t, y, "C0", 1.4, ":"), raster.Line(t, -y, "0.55", 1.0, "--", label="dashed")])
    fig.save(tmp_path / "f.png")
    assert Image.open(tmp_path / "f.png").size == (660, 330)
    y[100] = 0.0
    assert raster.data_limits([raster.Line(t, y)]) == pytest.approx((-1.1, 1.1), rel=1e-3)   # NaN and inf left out
    assert raster.data_limits([raster.Line(t, np.full_like(t, np.nan))]) is None


def test_the_png_writer_is_lossless_and_carries_the_resolution(tmp_path):
    """Pillow (an independent PNG decoder) reads back every pixel of a random image and of
    one with long runs of equal rows, and the figure's resolution in dots per inch."""
    rng = np.random.default_rng(7)
    noisy = rng.integers(0, 256, size=(37, 53, 3), dtype=np.uint8)
    flat = np.repeat(np.repeat(rng.integers(0, 256, size=(5, 1, 3), dtype=np.uint8), 9, axis=0), 40, axis=1)
    for image in (noisy, flat):
        path = tmp_path / "i.png"
        path.write_bytes(png.png_bytes(image, 110))
        back = Image.open(path)
        assert back.mode == "RGB" and np.array_equal(np.asarray(back), image)
        assert back.info["dpi"] == pytest.approx((110, 110), abs=0.01)


@pytest.mark.parametrize("pieces", [1, 2, 3, 5])
def test_the_image_data_compressed_in_pieces_on_threads_is_one_zlib_stream(pieces):
    """``png.deflate``: parts compressed at once and joined (each but the last flushed to a
    byte boundary) give a zlib stream that zlib itself (an independent decoder) reads back
    as the data, with its checksum; data under a piece's worth is one part."""
    import zlib
    rng = np.random.default_rng(3)
    data = (np.repeat(rng.integers(0, 256, size=(300, 1), dtype=np.uint8), 12_000, axis=1)
            + rng.integers(0, 3, size=(300, 12_000), dtype=np.uint8)).tobytes()      # 3.6 MB
    stream = png.deflate(memoryview(data), 3, pieces)
    assert zlib.decompress(stream) == data
    assert int.from_bytes(stream[-4:], "big") == zlib.adler32(data)
    small = b"abc" * 1000
    assert png.deflate(memoryview(small), 3, pieces) == zlib.compress(small, 3)


def test_a_large_image_written_in_pieces_reads_back_pixel_for_pixel(tmp_path, monkeypatch):
    """An image whose data is compressed in two parts is one valid PNG: Pillow reads back
    every pixel."""
    monkeypatch.setattr(png, "_PIECE_BYTES", 1 << 12)
    rng = np.random.default_rng(11)
    image = np.repeat(rng.integers(0, 256, size=(400, 1, 3), dtype=np.uint8), 300, axis=1)
    image[::7] = rng.integers(0, 256, size=image[::7].shape, dtype=np.uint8)
    path = tmp_path / "big.png"
    path.write_bytes(png.png_bytes(image, 110))
    assert np.array_equal(np.asarray(Image.open(path)), image)


def test_a_segment_is_cut_where_it_crosses_the_box_and_dropped_outside():
    """Liang-Barsky: (-10, 5) -> (10, 5) in the box 0..4 x 0..10 keeps 0..4 at y = 5; a
    polyline that leaves and comes back gives two parts; one wholly outside, none."""
    (part,) = raster.clipped(np.array([-10.0, 10.0]), np.array([5.0, 5.0]), (0.0, 0.0, 4.0, 10.0))
    assert np.allclose(part[0], [0.0, 4.0]) and np.allclose(part[1], [5.0, 5.0])
    x = np.array([1.0, 2.0, 2.0, 3.0])
    y = np.array([5.0, 5.0, 50.0, 5.0])
    parts = raster.clipped(x, y, (0.0, 0.0, 4.0, 10.0))
    assert len(parts) == 2
    assert np.allclose(parts[0][0], [1.0, 2.0, 2.0]) and np.allclose(parts[0][1], [5.0, 5.0, 10.0])
    assert np.allclose(parts[1][0], [2.0 + 40.0 / 45.0, 3.0]) and np.allclose(parts[1][1], [10.0, 5.0])
    assert raster.clipped(np.array([5.0, 9.0]), np.array([-1.0, -3.0]), (0.0, 0.0, 4.0, 10.0)) == []


def test_a_dotted_curve_far_off_its_axis_is_dashed_only_where_it_shows(tmp_path, monkeypatch):
    """A reference growing to e^5 on an axis of +-1 (what an unstable continuous loop
    draws): only the part inside the axes is cut into dots, so their number is bounded by
    the box, not by the curve's swing off it (without clipping: millions)."""
    t = np.linspace(0.0, 1.0, 10001)
    dots = []
    plain = raster.dashed

    def counting(x, y, pattern):
        out = plain(x, y, pattern)
        dots.append(len(out[2]))
        return out
    monkeypatch.setattr(raster, "dashed", counting)
    _figure([raster.Line(t, np.exp(5 * t) * np.cos(200 * t), "k", 0.8, ":")]).save(tmp_path / "f.png")
    assert 0 < sum(dots) < 20000


@pytest.mark.parametrize("ylim, log, y", [
    (None, False, np.zeros(50)),                             # no limits given, a flat curve
    ((2.0, 2.0), False, np.full(50, 2.0)),                   # zero width
    ((0.0, 10.0), True, np.linspace(0.0, 10.0, 50)),         # a log axis from zero
    ((-np.inf, np.inf), False, np.linspace(-1.0, 1.0, 50)),  # not finite
    (None, False, np.array([-8.7e307, 8.7e307] * 25)),       # a span beyond the largest float
    (None, True, np.full(50, np.nan)),                       # nothing to draw
])
def test_degenerate_axes_are_drawn_not_raised(tmp_path, ylim, log, y):
    t = np.linspace(0.0, 1.0, 50)
    _figure([raster.Line(t, y, "C0", 1.0, label="x" * 200)], ylim=ylim, log=log).save(tmp_path / "f.png")
    assert Image.open(tmp_path / "f.png").size == (660, 330)
    lone = raster.Axes([raster.Line(np.array([3.0]), np.array([1.0]))], (3.0, 3.0), None)
    raster.Figure([lone], (6.0, 3.0), raster.margins(10, 1, width_in=6.0)).save(tmp_path / "g.png")


@pytest.mark.parametrize("lo, hi", [(101321.7, 101328.3), (1.2e-5, 1.3e-5), (12.5, 12.5001), (-3e-9, 7e-9),
                                    (0.0, 1e9)])
def test_tick_labels_tell_every_tick_apart(lo, hi):
    ticks = raster.linear_ticks(lo, hi, 7)
    labels = raster.tick_labels(ticks)
    assert len(ticks) >= 2 and len(set(labels)) == len(labels)


def test_a_legend_label_too_long_for_the_figure_is_cut():
    m = raster.margins(400, 1, width_in=12.0)
    assert m.right == pytest.approx(raster.MAX_LEGEND_SHARE * 12.0)
    assert raster.margins(10, 1).right == pytest.approx(0.55 + raster.LEGEND_CHAR_IN * 10)


def test_dash_ends_are_every_point_and_every_dash_boundary_once():
    """``dashed`` merges the line's own points with the dash boundaries as ``np.union1d``
    would (sorted, each value once), without importing numpy.ma."""
    x = np.array([0.0, 3.0, 3.0, 10.0, 10.0, 25.0])
    y = np.zeros_like(x)
    dx, _, pieces = raster.dashed(x, y, (2.0, 3.0))
    s = np.concatenate(([0.0], np.cumsum(np.abs(np.diff(x)))))
    bounds = np.array([k * 5.0 + o for k in range(6) for o in (0.0, 2.0)])
    assert dx.tolist() == np.union1d(s, bounds[bounds < s[-1]]).tolist()
    assert pieces[0] == (0, 1) and all(b > a for a, b in pieces)


def test_warming_up_draws_nothing_different(tmp_path):
    """``warm`` (a helper's job before the plot) reads the fonts and runs the drawing once;
    the figure drawn after it is the same, byte for byte, as one drawn cold in a new
    process, and the fonts are not read again. After it Pillow keeps freed image memory
    (``keep_image_memory``): a figure drawn on the blocks another figure painted and freed
    is the same too."""
    import subprocess
    import sys
    import textwrap
    code = textwrap.dedent("""
        import sys, numpy as np
        from orchestrator.cosim import raster
        from PIL import Image
        t = np.linspace(0, 2, 400)
        if sys.argv[1] == "warm":
            raster.warm()
            fonts = dict(raster._FONTS)
            other = raster.Axes([raster.Line(t, np.cos(9 * t), "C3", 6.0)], (0, 2), None, ylabel="y")
            raster.Figure([other, other], (8.0, 5.0), raster.margins(8, 1), "another").png()
            before = Image.core.get_stats()["reused_blocks"]
        ax = raster.Axes([raster.Line(t, np.exp(-t) * np.sin(20 * t), label="x1"),
                          raster.Line(t, np.exp(-t), "k", 0.8, ":", label="envelope")], (0, 2), None,
                         ylabel="x1 (m)", xlabel="time (s)")
        raster.Figure([ax], (8.0, 3.0), raster.margins(8, 1), "a run").save(sys.argv[2])
        if sys.argv[1] == "warm":
            assert Image.core.get_blocks_max() >= raster.KEPT_BLOCKS
            assert Image.core.get_stats()["reused_blocks"] > before, "drawn on new memory, not on kept blocks"
            assert fonts and set(raster._FONTS) == set(fonts), "the figure needed fonts the warm-up did not read"
            assert all(raster._FONTS[k] is v for k, v in fonts.items()), "fonts read again"
    """)
    for kind in ("cold", "warm"):
        proc = subprocess.run([sys.executable, "-c", code, kind, str(tmp_path / f"{kind}.png")],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "warm.png").read_bytes() == (tmp_path / "cold.png").read_bytes()

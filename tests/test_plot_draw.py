"""The run plot's layout and picture (orchestrator/pipo/plot_draw.py): the axes each panel
gets, the M4 reduction of its curves, and the PNG drawn from them."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from orchestrator import load_scenario, simulate
from orchestrator.cosim import raster
from orchestrator.pipo import plot_draw, plots


@pytest.fixture(scope="module")
def sdof_result(fmu_dir):
    """sdof-paper for 3 s, in this process."""
    return simulate(load_scenario("sdof-paper", stop_time=3.0))


def test_the_run_plot_is_a_png_of_the_layouts_size_with_every_panel_drawn(sdof_result, tmp_path):
    """The PNG is the figure's size at DPI; in each panel's box there are the
    co-simulation's blue (C0) and the reference's black, and the first panel's curve
    reaches the top of its y range (the axis is the curve's own, padded by PAD)."""
    result = sdof_result
    panels, lay, heading = plot_draw.layout(plots.pipo_panels(result), plots.title(result))
    assert plots.plot_result(result, tmp_path / "plot.png") is None
    image = np.asarray(Image.open(tmp_path / "plot.png").convert("RGB")).astype(int)
    width, height = plot_draw.size(panels)
    assert image.shape == (round(height * raster.DPI), round(width * raster.DPI), 3)
    boxes = raster.Figure([None] * len(panels), (width, height), lay.margins).boxes(scale=1)
    blue = np.array(raster.rgb("C0"))
    for box in boxes:
        inside = image[round(box.top) + 3:round(box.bottom) - 3, round(box.left) + 3:round(box.right) - 3]
        assert (np.abs(inside - blue).sum(axis=2) < 60).any()
        assert (inside.sum(axis=2) < 60).any()
    first = boxes[0]
    lo, hi = lay.looks[0].ylim
    peak = max(c.y.max() for c in panels[0].curves if c.sets_limits) * lay.looks[0].factor
    row = first.top + (hi - peak) / (hi - lo) * first.height        # where the peak is drawn (px)
    band = image[round(row) - 3:round(row) + 4, round(first.left) + 3:round(first.right) - 3]
    assert (np.abs(band - blue).sum(axis=2) < 60).any()
    above = image[round(first.top) + 3:round(row) - 6, round(first.left) + 3:round(first.right) - 3]
    assert not (np.abs(above - blue).sum(axis=2) < 60).any()         # nothing of the run above its peak


def test_a_run_that_is_not_a_pipo_loop_gets_its_signals_plotted(tmp_path):
    t = np.linspace(0.0, 2.0, 2001)
    signals = {"a.x": np.sin(3 * t), "a.v": 3 * np.cos(3 * t), "b.y": t ** 2}
    assert raster.plot_signals(tmp_path / "p.png", t, signals, "a run") is None
    image = Image.open(tmp_path / "p.png")
    assert image.size == (round(12 * raster.DPI), round((1.3 + 1.8 * 2) * raster.DPI))
    many = {f"a.s{k}": t for k in range(raster.MAX_SIGNALS + 1)}
    assert "more than" in raster.plot_signals(tmp_path / "q.png", t, many, "a run")
    assert not (tmp_path / "q.png").exists()


def _panel(y, ref=None):
    t = np.linspace(0.0, 1.0, 201)
    p = plot_draw.Panel("x1")
    p.curves.append(plot_draw.Curve(t, y(t), "co-simulation", plots.COSIM))
    if ref is not None:
        p.curves.append(plot_draw.Curve(t, ref(t), "continuous reference", plots.REFERENCE, sets_limits=False))
    return p


def test_a_log_axis_starts_at_a_decade():
    t = np.linspace(0.0, 1.0, 201)
    p = plot_draw.Panel("max |x1|", log=True)
    p.curves.append(plot_draw.Curve(t, 3e-3 * np.exp(-8 * t), "co-simulation", plots.COSIM))
    (lk,) = plot_draw.looks([p])
    assert lk.ylim == pytest.approx((1e-3, 6.0))    # mm: the least value 1.0e-3 mm (3 e^-8) floored to its decade


def test_a_reference_the_run_clips_keeps_the_runs_own_axis():
    """An unstable continuous loop: the reference grows to e^5 while the co-simulation
    decays. The run keeps its own axis, the reference clipped to it and the title saying
    so (CLIP)."""
    decay = lambda t: 1e-3 * np.exp(-2 * t) * np.cos(20 * t)      # noqa: E731
    grow = lambda t: 1e-3 * np.exp(5 * t) * np.cos(20 * t)        # noqa: E731
    run = [_panel(decay, grow)]
    _, lay, heading = plot_draw.layout(run, "title")
    assert lay.looks[0].ylim[1] < 2.0                               # mm: the run's swing, not e^5 mm
    assert heading == "title\n" + plot_draw.CLIPPED_NOTE and lay.heading_lines == 2


def test_a_panel_is_padded_by_pad_of_its_range():
    """A 1.2 mm swing: the axis spans it and PAD = 8 % of its 2.4 mm range on each side."""
    sine = lambda t: 1.2e-3 * np.sin(2 * np.pi * t)     # noqa: E731
    (lk,) = plot_draw.looks([_panel(sine, sine)])
    assert lk.ylim == pytest.approx((-1.2 - 0.192, 1.2 + 0.192), rel=1e-3)


def test_columns_keep_each_pixel_columns_first_lowest_highest_and_last_point():
    """``plot_draw.columns`` (M4): per pixel column the first, lowest, highest and last
    sample of the curve survive, in time order, so the column's drawn extent is the full
    curve's; points outside the axis are kept; a curve with a NaN (a gap) or of few points
    per column is left whole."""
    t = np.linspace(0.0, 10.0, 20001)
    y = np.sin(7.0 * t) * np.exp(-0.1 * t) + 0.01 * np.cos(313.0 * t)
    ct, cy = plot_draw.columns(t, y, 1.0, 9.0, 400)
    assert np.all(np.diff(ct) > 0) and np.sum((ct >= 1.0) & (ct < 9.0)) <= 4 * 400
    col = np.floor((t - 1.0) * (400 / 8.0))
    inside = (col >= 0) & (col < 400)
    assert set(t[~inside]) <= set(ct)                               # outside the axis: every point
    kept = dict(zip(ct, cy))
    for c in range(400):
        seg = np.flatnonzero(col == c)
        for k in (seg[0], seg[-1], seg[np.argmin(y[seg])], seg[np.argmax(y[seg])]):
            assert kept.get(t[k]) == y[k]
    gap = y.copy()
    gap[100] = np.nan
    assert len(plot_draw.columns(t, gap, 1.0, 9.0, 400)[0]) == len(t)
    assert len(plot_draw.columns(t, y, 1.0, 9.0, 4000)[0]) == len(t)


def test_a_plot_that_cannot_be_drawn_is_a_note_not_an_error(sdof_result, tmp_path, monkeypatch):
    def broken(*args):
        raise ValueError("no room")
    monkeypatch.setattr(plot_draw, "render", broken)
    note = plots.plot_result(sdof_result, tmp_path / "plot.png")
    assert note == "no plot: it could not be drawn (ValueError: no room)"


def test_the_run_plot_imports_no_matplotlib(fmu_dir, tmp_path):
    """The point of drawing with Pillow: a run's plot costs no matplotlib import (a new
    process, so that no other test has imported it)."""
    import subprocess
    import sys
    code = ("import sys; from orchestrator import load_scenario, simulate; from orchestrator.pipo import plots; "
            "r = simulate(load_scenario('sdof-paper', stop_time=0.5)); "
            f"assert plots.plot_result(r, {str(tmp_path / 'p.png')!r}) is None; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_a_figure_without_a_path_is_still_matplotlibs(sdof_result):
    fig = plots.plot_result(sdof_result)
    panels, _, heading = plot_draw.layout(plots.pipo_panels(sdof_result), plots.title(sdof_result))
    assert type(fig).__name__ == "Figure" and len(fig.axes) == len(panels)
    assert fig.axes[0].get_title() == heading


def test_warming_up_for_a_run_plot_draws_nothing_different_and_writes_nothing(fmu_dir, tmp_path):
    """``plots.warm`` (the helper's job while the loop steps) draws a run plot's panels at
    its size and keeps nothing of them: the run's plot drawn after it is the same, byte for
    byte, as one drawn cold in a new process, and the warm-up wrote no file."""
    import os
    import subprocess
    import sys
    code = ("import sys, os; from orchestrator import load_scenario, simulate; from orchestrator.pipo import plots; "
            "r = simulate(load_scenario('sdof-paper', stop_time=1.0)); "
            "before = sorted(os.listdir('.'))\n"
            "if sys.argv[1] == 'warm':\n"
            "    plots.warm()\n"
            "assert sorted(os.listdir('.')) == before, 'the warm-up wrote a file'\n"
            "assert plots.plot_result(r, sys.argv[2]) is None")
    for kind in ("cold", "warm"):
        work = tmp_path / kind
        work.mkdir()
        done = subprocess.run([sys.executable, "-c", code, kind, str(tmp_path / f"{kind}.png")], cwd=work,
                              capture_output=True, text=True, timeout=300, env=dict(os.environ))
        assert done.returncode == 0, done.stderr
        assert os.listdir(work) == []
    assert (tmp_path / "warm.png").read_bytes() == (tmp_path / "cold.png").read_bytes()


def test_the_plot_is_handed_over_before_the_modal_fit_and_draws_the_same(fmu_dir, tmp_path):
    """``simulate(drawing=...)`` (``run``'s helper gets the plot then): the hook has a copy of
    the result holding the uncontrolled response, without the modal fit and the
    expectations, made next; its plot is the final result's plot byte for byte, and the
    final summary is the one made without the hook, keys in the same order."""
    seen = []

    def drawing(early):
        seen.append((early.summary.get("modal_fit"), "expectations" in early.summary,
                     "uncontrolled" in early.summary))
        assert plots.plot_result(early, tmp_path / "early.png") is None

    scn = load_scenario("sdof-paper", stop_time=2.0)
    late = simulate(scn, drawing=drawing)
    plain = simulate(scn)
    assert seen == [(None, False, True)]
    assert late.summary["modal_fit"]["modes"] and late.summary["expectations"]
    assert plots.plot_result(late, tmp_path / "late.png") is None
    assert (tmp_path / "early.png").read_bytes() == (tmp_path / "late.png").read_bytes()
    strip = ("wall_time_s", "expectations")
    assert list(late.summary) == list(plain.summary)
    assert {k: v for k, v in late.summary.items() if k not in strip} == \
        {k: v for k, v in plain.summary.items() if k not in strip}
    untimed = [[{k: v for k, v in e.items() if k != "time_s"} for e in r.summary["expectations"]] for r in (late, plain)]
    assert untimed[0] == untimed[1]           # the one on the modal fit too: assessed after it
    assert any(e["what"] == "modal_least_damping" for e in untimed[0])


def test_with_a_second_co_simulation_the_plot_is_handed_over_at_the_end(fmu_dir):
    """``uncontrolled=True``: the plot shows the co-simulation without control, made after
    the summary, so the hook is called once that is in."""
    seen = []
    result = simulate(load_scenario("sdof-paper", stop_time=1.0), uncontrolled=True,
                      drawing=lambda early: seen.append(early.summary["uncontrolled"]["source"]))
    assert len(seen) == 1 and seen[0].startswith("co-simulation") and seen[0] == result.summary["uncontrolled"]["source"]


class _Job:
    def __init__(self, fails=False):
        self.fails, self.taken, self.cancelled = fails, 0, False

    def result(self):
        from orchestrator.cosim.helper import HelperFailed
        self.taken += 1
        if self.fails:
            raise HelperFailed("the helper process died")
        return None

    def cancel(self):
        self.cancelled = True


class _Helper:
    """Takes submissions and draws nothing: a second plot asked of it would show."""

    def __init__(self):
        self.submitted = []

    def submit(self, fn, *args):
        self.submitted.append(getattr(fn, "__name__", fn))
        return _Job()


def test_a_result_saved_with_its_plot_already_handed_over(sdof_result, tmp_path):
    """``Result.save(drawing=job)``: the job is waited for and no other plot is asked for;
    with ``plot=False`` it is cancelled; when the helper fails the plot is drawn here."""
    helper, job = _Helper(), _Job()
    assert sdof_result.save(tmp_path / "a", helper=helper, drawing=job) is None
    assert job.taken == 1 and "plot" not in helper.submitted and not (tmp_path / "a" / "plot.png").exists()
    job = _Job()
    assert sdof_result.save(tmp_path / "b", plot=False, helper=helper, drawing=job) == "no plot: --no-plot"
    assert job.cancelled and job.taken == 0
    job = _Job(fails=True)
    assert sdof_result.save(tmp_path / "c", helper=helper, drawing=job) is None
    assert job.taken == 1 and (tmp_path / "c" / "plot.png").stat().st_size > 1000
    assert "plot" not in helper.submitted

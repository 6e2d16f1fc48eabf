"""The run plot drawn in two stages (orchestrator/pipo/plot_draw.py): a frame drawn before
the run ends, from the references alone, gives the picture drawn after it, byte for byte,
and is used only when its layout is the run's."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from orchestrator import load_scenario, simulate
from orchestrator.api import System
from orchestrator.pipo import plot_draw, plots
from orchestrator.pipo.ahead import expected_result


@pytest.fixture(scope="module")
def sdof_run(fmu_dir):
    """sdof-paper for 3 s, in this process: its Result and its System."""
    scn = load_scenario("sdof-paper", stop_time=3.0)
    result = simulate(scn)
    system = System(load_scenario("sdof-paper", stop_time=3.0))
    yield result, system
    system.close()


def _frames_drawn(monkeypatch) -> list:
    drawn = []
    plain = plot_draw.frame

    def frame(panels, lay):
        drawn.append(lay)
        return plain(panels, lay)
    monkeypatch.setattr(plot_draw, "frame", frame)
    return drawn


def _ahead(result, system, path: Path) -> bool:
    """What the helper does while the loop steps: the frame of the expected run."""
    return plots.frame_ahead(expected_result(system, result.time, result.reference, result.uncontrolled), path)


def test_a_frame_drawn_ahead_gives_the_picture_drawn_after(sdof_run, tmp_path, monkeypatch):
    result, system = sdof_run
    drawn = _frames_drawn(monkeypatch)
    plots.plot_result(result, tmp_path / "after.png")
    assert len(drawn) == 1
    assert _ahead(result, system, tmp_path / "ahead.png") and len(drawn) == 2
    plots.plot_result(result, tmp_path / "ahead.png")
    assert len(drawn) == 2                         # the run was inked on the frame drawn ahead
    assert (tmp_path / "ahead.png").read_bytes() == (tmp_path / "after.png").read_bytes()


def test_a_run_that_leaves_its_references_axis_gets_a_frame_of_its_own(sdof_run, tmp_path, monkeypatch):
    """The co-simulation 1.5 times the reference's swing: the stand-in's limits would cut
    it, so the run's own limits are drawn, on a new frame; the picture is still the one
    drawn without a frame ahead."""
    result, system = sdof_run
    wild = dataclasses.replace(result, signals=dict(result.signals, **{"plant.x1": 1.5 * result.signals["plant.x1"]}))
    _, lay, _ = plots._pipo_layout(wild, plots.title(wild))
    _, calm, _ = plots._pipo_layout(result, plots.title(result))
    assert lay.looks[0].ylim != calm.looks[0].ylim
    plots.plot_result(wild, tmp_path / "after.png")
    drawn = _frames_drawn(monkeypatch)
    assert _ahead(result, system, tmp_path / "ahead.png")
    plots.plot_result(wild, tmp_path / "ahead.png")
    assert len(drawn) == 2 and drawn[0] != drawn[1]
    assert (tmp_path / "ahead.png").read_bytes() == (tmp_path / "after.png").read_bytes()
    assert str(tmp_path / "ahead.png") not in plots._AHEAD        # the unused frame is not kept


def _panel(y, ref=None):
    t = np.linspace(0.0, 1.0, 201)
    p = plot_draw.Panel("x1")
    p.curves.append(plot_draw.Curve(t, y(t), "co-simulation", plots.COSIM))
    if ref is not None:
        p.curves.append(plot_draw.Curve(t, ref(t), "continuous reference", plots.REFERENCE, sets_limits=False))
    return p


def test_the_stand_ins_limits_are_kept_while_the_run_fits_in_them():
    """A run 5 % above its stand-in stays inside the stand-in's axis (padded by PAD = 8 %
    of the range); 20 % above, it gets its own."""
    sine = lambda t: 1e-3 * np.sin(2 * np.pi * t)     # noqa: E731
    stand_in = [_panel(sine, sine)]
    close = plot_draw.choose([_panel(lambda t: 1.05 * sine(t), sine)], stand_in)
    far = plot_draw.choose([_panel(lambda t: 1.2 * sine(t), sine)], stand_in)
    assert close == plot_draw.looks(stand_in)
    assert far == plot_draw.looks([_panel(lambda t: 1.2 * sine(t), sine)])
    lo, hi = far[0].ylim                          # mm: 1.2 mm swing, padded by 8 % of 2.4 mm
    assert (lo, hi) == pytest.approx((-1.2 - 0.192, 1.2 + 0.192), rel=1e-3)


def test_a_log_axis_starts_at_a_decade():
    t = np.linspace(0.0, 1.0, 201)
    p = plot_draw.Panel("max |x1|", log=True)
    p.curves.append(plot_draw.Curve(t, 3e-3 * np.exp(-8 * t), "co-simulation", plots.COSIM))
    (lk,) = plot_draw.looks([p])
    assert lk.ylim == pytest.approx((1e-3, 6.0))    # mm: the least value 1.0e-3 mm (3 e^-8) floored to its decade


def test_a_reference_the_run_clips_keeps_the_runs_own_axis():
    """An unstable continuous loop: the reference grows to e^5 while the co-simulation
    decays. Its stand-in (co-simulation replaced by the reference) would span the growth
    and flatten the run; the run keeps its own axis, the reference clipped to it and the
    title saying so (CLIP)."""
    decay = lambda t: 1e-3 * np.exp(-2 * t) * np.cos(20 * t)      # noqa: E731
    grow = lambda t: 1e-3 * np.exp(5 * t) * np.cos(20 * t)        # noqa: E731
    run = [_panel(decay, grow)]
    stand_in = [_panel(grow, grow)]
    chosen = plot_draw.choose(run, stand_in)
    assert chosen == plot_draw.looks(run)
    assert chosen[0].ylim[1] < 2.0                                  # mm: the run's swing, not e^5 mm
    _, lay, heading = plot_draw.layout(run, stand_in, "title")
    assert heading == "title\n" + plot_draw.CLIPPED_NOTE and lay.heading_lines == 2


def test_ink_keeps_each_pixel_columns_first_lowest_highest_and_last_point():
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

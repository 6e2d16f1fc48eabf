"""Margins, frequency responses and transmissibility (orchestrator/pipo/margins.py,
frequency.py) against closed forms, the lifted sampled model and the co-simulation."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.pipo.delay import _loop_at, delay_margin, unstable_roots
from orchestrator.pipo.frequency import theory_curves
from orchestrator.pipo.linear import LoopModel
from orchestrator.pipo.margins import loop_margins
from orchestrator.pipo.sampled import SampledLoop
from orchestrator.pipo.stability import sdof_gain_bounds

WN, ZETA, ZF, G = 20.1, 0.01, 0.3, 0.1     # the paper's SDOF case (Sec. 2, Fig. 5)
M, K, C = 1.0, WN ** 2, 2 * ZETA * WN
MDOF = ([1.0] * 3, [100.0] * 3, [0.1] * 3)   # the paper's Sec. 5 chain


def sdof(g=G, **kw):
    return LoopModel([M], [K], [C], [WN], [g], ZF, **kw)


def test_continuous_margins_are_eq8s_bounds_and_the_delay_margin():
    mg = loop_margins(sdof())
    lo, hi = sdof_gain_bounds(ZETA, ZF)      # the Routh array of eq. (8)
    assert mg.gain_upper == pytest.approx(hi / G, rel=1e-9)          # g may grow tenfold: 1/g
    assert mg.gain_lower == pytest.approx(lo / G, rel=1e-9)          # -4 zeta zf / (1 - 4 zeta zf) / g
    assert mg.delay == pytest.approx(delay_margin(sdof())["tau"], rel=1e-9)
    assert mg.delay == pytest.approx(0.09306, rel=1e-4)               # sdof-paper's 93.06 ms
    for c in mg.crossovers:          # at each crossover the phase lag brings L to +1 exactly
        w = c["omega_rad_s"]
        assert abs(_loop_at(sdof(), 1j * w) * np.exp(-1j * math.radians(c["margin_deg"])) - 1) < 1e-9


@pytest.mark.parametrize("tau", [0.0, 0.06, 0.08])
def test_delayed_gain_margins_put_a_root_on_the_axis(tau):
    """Scaling every g by the margin, just inside it and just outside: the exact root count
    of the delayed loop goes from 0 to a positive number."""
    mg = loop_margins(sdof(), delay=tau)
    for k in (mg.gain_upper, mg.gain_lower):
        inside, outside = sdof(G * k * 0.999), sdof(G * k * 1.001)     # k < 0 too: 0.999 k is nearer 0
        assert unstable_roots(inside, tau) == 0
        assert unstable_roots(outside, tau) > 0


def test_upper_gain_margin_shrinks_with_latency():
    margins = [loop_margins(sdof(), delay=t).gain_upper for t in (0.0, 0.05, 0.06, 0.07, 0.08, 0.09)]
    assert margins[0] == pytest.approx(10.0, rel=1e-9)
    assert all(b <= a + 1e-12 for a, b in zip(margins, margins[1:]))
    assert margins[-1] < 0.2 * margins[0]


def test_sampled_margins_are_exact_on_the_lifted_model():
    """T = 1 ms, 60 ms latency: the lifted model's spectral radius crosses 1 at the gain
    margin, and the extra latency of the delay margin (whole plant steps around it)."""
    sl = SampledLoop([M], [K], [C], [(WN, G)], ZF, 1e-3, 1e-4, 0.06)
    mg = loop_margins(sdof(period=1e-3), sl)
    radius = lambda loop: float(np.max(np.abs(np.linalg.eigvals(loop.matrix()))))   # noqa: E731
    for k in (mg.gain_upper, mg.gain_lower):
        assert radius(sl.with_controller([(WN, G * k * 0.999)], ZF)) < 1.0
        assert radius(sl.with_controller([(WN, G * k * 1.001)], ZF)) > 1.0
    h = 1e-4
    assert radius(sl.with_latency(0.06 + math.floor(0.98 * mg.delay / h) * h)) < 1.0
    assert radius(sl.with_latency(0.06 + math.ceil(1.02 * mg.delay / h) * h)) > 1.0


def test_the_crossovers_refined_together_are_those_refined_one_by_one():
    """margins_of refines every crossover in lockstep (margins._solved: one loop evaluation a
    round for all): each search must end at the zero it finds alone, to 1e-12 (the lifted
    loop's matrix product over several frequencies may round differently in the last bits),
    in fewer rounds than a third of the evaluations alone (the MDOF chain's sampled loop)."""
    from orchestrator.pipo import margins as mg_mod
    model = LoopModel(*MDOF, [4.45, 12.47], [0.1, 0.1], ZF, period=1e-3)
    sl = SampledLoop(*MDOF, [(4.45, 0.1), (12.47, 0.1)], ZF, 1e-3, 5e-4, 0.02)
    calls = []

    def loop(w):
        calls.append(len(np.atleast_1d(w)))
        return sl.frequency_response(w)

    w = mg_mod.sampled_grid(model, sl.period, 4000)
    values = sl.frequency_response(w)
    mag = np.abs(values) - 1.0
    brackets = [(mg_mod._magnitude, i, mag) for i in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]]
    brackets += [(mg_mod._imaginary, i, values.imag)
                 for i in np.nonzero(np.sign(values.imag[:-1]) * np.sign(values.imag[1:]) < 0)[0][:6]]
    searches = lambda: [(f, mg_mod._refine(w[i], w[i + 1], v[i], v[i + 1])) for f, i, v in brackets]  # noqa: E731
    together = mg_mod._solved(loop, searches())
    rounds = len(calls)
    alone = [mg_mod._solved(loop, [s])[0] for s in searches()]
    assert len(brackets) >= 6 and together == pytest.approx(alone, rel=1e-12, abs=0)
    assert rounds < (len(calls) - rounds) / 3
    assert max(calls[:rounds]) > 1 and set(calls[rounds:]) == {1}


def test_transmissibility_is_g_over_one_minus_gh():
    """Eq. (1)-(5) with the base moving: x1/xg = G/(1 - G H e^{-s tau}), G = (c s + k)/(m s^2 + c s + k)."""
    tau = 0.02
    w = np.geomspace(1.0, 200.0, 60)
    s = 1j * w
    gp = (C * s + K) / (M * s ** 2 + C * s + K)
    h = G * (2 * ZF * WN * s + WN ** 2) / (s ** 2 + 2 * ZF * WN * s + WN ** 2)
    curves = theory_curves(sdof(loop_delay=tau), w)
    np.testing.assert_allclose(curves["x1_uncontrolled"], gp, rtol=1e-10)
    np.testing.assert_allclose(curves["x1_continuous"], gp / (1 - gp * h), rtol=1e-10)
    np.testing.assert_allclose(curves["x1_delayed"], gp / (1 - gp * h * np.exp(-s * tau)), rtol=1e-10)
    low = theory_curves(sdof(), np.array([1e-4]))["x1_continuous"][0]
    assert low == pytest.approx(1 / (1 - G), rel=1e-6)      # at w -> 0, G = H/g = 1: 1/(1 - g)


def test_transmissibility_of_a_chain_from_its_state_space():
    """3 floors, two filters: x_i/xg from (s I - Ac)^-1 with the ground entering where u does
    (k1, c1 on x1 - (xg + u)), against the loop formula P_i / (1 - L)."""
    from orchestrator.pipo.stability import chain_natural_frequencies
    w_modes = chain_natural_frequencies(*MDOF[:2])
    lm = LoopModel(*MDOF, list(w_modes[:2]), [0.1, 0.1], ZF)
    a = lm.state_matrix(True)
    _, b, _ = lm.plant()
    bg = np.zeros((a.shape[0], 2))
    bg[:b.shape[0]] = b
    w = np.geomspace(2.0, 40.0, 25)
    direct = np.array([np.linalg.solve(1j * wi * np.eye(a.shape[0]) - a, bg[:, 0] + 1j * wi * bg[:, 1])[:3] for wi in w]).T
    curves = theory_curves(lm, w)
    for i in range(3):
        np.testing.assert_allclose(curves[f"x{i + 1}_continuous"], direct[i], rtol=1e-8)


@pytest.mark.parametrize("method,ma", [(1, 1), (1, 3), (2, 1)])
def test_sampled_controller_is_the_discretised_filter(method, ma):
    """Tustin: H(s) at s = (2/Tp)(z - 1)/(z + 1), pre-warped Tp = 2 tan(w T / 2)/w; ZOH:
    scipy's ``cont2discrete``; each times the moving average (1 + ... + z^-(N-1))/N."""
    from scipy.signal import cont2discrete
    T = 2e-3
    lm = sdof(period=T, method=method, ma_window=ma)
    w = np.geomspace(1.0, 0.99 * math.pi / T, 50)
    z = np.exp(1j * w * T)
    num, den = [G * 2 * ZF * WN, G * WN ** 2], [1.0, 2 * ZF * WN, WN ** 2]
    if method == 1:
        tp = 2 * math.tan(WN * T / 2) / WN
        sz = 2 / tp * (z - 1) / (z + 1)
        direct = np.polyval(num, sz) / np.polyval(den, sz)
    else:
        nd, dd, _ = cont2discrete((num, den), T, method="zoh")
        direct = np.polyval(np.ravel(nd), z) / np.polyval(dd, z)
    direct = direct * sum(z ** -k for k in range(ma)) / ma
    np.testing.assert_allclose(theory_curves(lm, w)["controller_sampled"], direct, rtol=1e-9)


def _ground_sine_scenario(tmp_path, f_hz: float, latency: float):
    """sdof-paper at rest with 1 mm of sine ground motion (Excitation kind 1 on xg, vg)."""
    from orchestrator.api import read_document
    from orchestrator.cosim.scenario import to_toml
    doc = read_document("sdof-paper")[0]
    doc.pop("expect", None)
    doc["instances"]["plant"]["parameters"] = {"v1_start": 0.0}
    doc["instances"]["ground"] = {"fmu": "Excitation", "step_size": 1e-4,
                                  "parameters": {"kind": 1, "amplitude": 1e-3, "frequency": f_hz}}
    doc["connections"] += [{"from": "ground.y", "to": "plant.xg"}, {"from": "ground.dy", "to": "plant.vg"}]
    doc["connections"][0]["delay"] = latency
    doc["simulation"]["stop_time"] = 14.0
    path = tmp_path / f"ground-{f_hz:g}.toml"
    path.write_text(to_toml(doc))
    return path


def test_cosimulated_transmissibility_is_the_delayed_theory(fmu_dir, tmp_path):
    """20 ms of latency; at 2, 3.2 and 5 Hz the steady amplitude ratio |x1/xg| of the
    co-simulation (the last 6 s, whole periods) is the delayed theory's to 1 %, and at the
    resonance the delay-free theory is off by more than that."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.pipo.analysis import sine_amplitude
    from orchestrator.pipo.study import simulate
    from orchestrator.pipo.theory import loop_parts
    for f in (2.0, 3.2, 5.0):
        scn = load_scenario(str(_ground_sine_scenario(tmp_path, f, 0.02)))
        with System(scn) as system:
            lm, _, _ = loop_parts(system)
        res = simulate(scn, reference=False, theory=False)
        t = res.time
        ratio = sine_amplitude(t, res["plant.x1"], f, 8.0) / sine_amplitude(t, res["ground.y"], f, 8.0)
        curves = theory_curves(lm, np.array([2 * math.pi * f]))
        assert abs(ratio) == pytest.approx(abs(curves["x1_delayed"][0]), rel=0.01), f
        if f == 3.2:
            assert abs(abs(ratio) / abs(curves["x1_continuous"][0]) - 1) > 0.01


def test_frequency_command_and_analyze_json(fmu_dir, tmp_path, capsys):
    stale = tmp_path / "transmissibility_measured.csv"      # an earlier `frequency --cosim`'s in the same folder
    stale.write_text("frequency_hz,floor\n2.0,1\n")
    assert main(["frequency", "sdof-paper", "--delay", "controller.x=0.02", "--out", str(tmp_path)]) == 0
    assert not stale.exists()           # not this run's points: read as them, they would mislead
    assert "removed        transmissibility_measured.csv (an earlier --cosim's" in capsys.readouterr().out
    for name in ("frequency.csv", "margins.csv", "bode_controller.png", "bode_loop.png", "nyquist.png",
                 "transmissibility.png", "rootlocus.csv", "rootlocus.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    rows = list(csv.DictReader(open(tmp_path / "frequency.csv", encoding="utf-8")))
    assert {"f_hz", "loop_mag", "loop_delayed_phase_deg", "x1_delayed_mag", "controller_sampled_mag"} <= set(rows[0])
    margins = list(csv.DictReader(open(tmp_path / "margins.csv", encoding="utf-8")))
    cont = {r["quantity"]: r["value"] for r in margins if r["loop"] == "continuous"}
    assert float(cont["delay_margin_s"]) == pytest.approx(0.09306, rel=1e-4)
    assert any(r["loop"] == "sampled (as scheduled)" for r in margins)
    locus = list(csv.DictReader(open(tmp_path / "rootlocus.csv", encoding="utf-8")))
    assert {r["parameter"] for r in locus} == {"g1", "zeta_f"}
    capsys.readouterr()
    assert main(["analyze", "sdof-paper", "--delay", "controller.x=0.02", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    for key in ("gain_margin_upper", "gain_margin_lower", "delay_margin_s", "phase_margins_deg"):
        assert set(rep[key]) >= {"scheduled", "continuous"}, key
    assert rep["gain_margin_upper"]["continuous"] == pytest.approx(10.0, rel=1e-9)
    assert rep["delay_margin_s"]["continuous"] == pytest.approx(0.09306, rel=1e-4)
    # as scheduled: 20 ms of latency and 0.45 ms of sampling and master already spent
    assert rep["delay_margin_s"]["scheduled"] == pytest.approx(0.09306 - 0.02045, abs=1e-3)
    assert rep["gain_margin_upper"]["scheduled"] <= rep["gain_margin_upper"]["continuous"] * (1 + 1e-9)


@pytest.mark.parametrize("name", ["mdof-paper", "sdof-paper"])
def test_the_grid_draws_each_light_peak_at_its_height(fmu_dir, name):
    """``frequency.frequency_grid``: around each lightly damped pole (``light_poles``: the
    plant's, where |L| peaks, the closed loop's, where the transmissibility does) the grid's
    largest |L| and |x1/xg| are within 0.5 % of the largest on a grid a hundred times finer
    there (the logarithmic grid alone missed mdof-paper's first peak by 9 dB)."""
    from orchestrator.api import System, load_scenario
    from orchestrator.pipo.frequency import frequency_grid, light_poles
    from orchestrator.pipo.theory import loop_parts
    with System(load_scenario(name), build=False) as system:
        model = loop_parts(system)[0]
    grid = frequency_grid(model)
    assert np.all(np.diff(grid) > 0)
    responses = (lambda w: np.abs(model.loop_response(w, delay=0.0)),
                 lambda w: np.abs(model.transmissibility(w, delay=0.0)[0]))
    poles = light_poles(model)
    assert len(poles) >= model.n
    for w, zeta in poles:
        near = grid[np.abs(grid - w) <= 4 * zeta * w]
        fine = np.linspace(w * (1 - 4 * zeta), w * (1 + 4 * zeta), 100 * len(near))
        for response in responses:
            assert response(near).max() >= 0.995 * response(fine).max(), (w, zeta)


def test_solve_at_with_several_right_hand_sides_is_one_solve_each():
    """``linear.solve_at`` with an (m, n, 2) right-hand side: each column the same numbers,
    bit for bit, as its own solve (LAPACK's getrs treats each column alone), which
    ``SampledLoop.plant_transfer`` relies on to solve both command columns at once."""
    from orchestrator.pipo.linear import solve_at
    rng = np.random.default_rng(7)
    a = rng.standard_normal((6, 6))
    s = 1j * rng.uniform(1.0, 50.0, 3000)
    rhs = rng.standard_normal((3000, 6, 2)) + 1j * rng.standard_normal((3000, 6, 2))
    both = solve_at(s, a, rhs, block_bytes=1 << 16)
    for col in range(2):
        assert np.array_equal(both[..., col], solve_at(s, a, rhs[:, :, col], block_bytes=1 << 16))


def test_an_undamped_or_unsprung_plant_gets_its_curves_and_margins(fmu_dir, tmp_path, capsys):
    """c1 = 0 puts the plant's pole on the axis at 20.1 rad/s (a grid point), k1 = 0 at 0 Hz
    (the margins' first point): each made the whole solve fail (an internal error). The
    responses are left out where they are not defined, and the rest is written."""
    for name, value in (("c1", 0.0), ("k1", 0.0)):
        out = tmp_path / name
        assert main(["frequency", "sdof-paper", "--set", f"plant.{name}={value}", "--out", str(out)]) == 0, name
        rows = (out / "frequency.csv").read_text().splitlines()
        assert len(rows) > 500 and (out / "margins.csv").is_file(), name
    capsys.readouterr()
    assert main(["analyze", "sdof-paper", "--set", "plant.c1=0"]) == 0
    said = capsys.readouterr().out
    assert "stable gains: 0 < g < 1" in said and "loop phase not defined (a pole of the plant" in said


def test_the_margins_as_scheduled_are_analyzes_with_a_moving_average(fmu_dir, tmp_path, capsys):
    """sdof-experiment averages x over samples: the delayed loop as scheduled carries the
    average's group delay (N - 1) T / 2 with the loop delay, in frequency's margins.csv as in
    analyze (the first left it out: 2 ms more of delay margin)."""
    assert main(["analyze", "sdof-experiment", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    out = tmp_path / "f"
    assert main(["frequency", "sdof-experiment", "--out", str(out)]) == 0
    with open(out / "margins.csv", newline="") as fh:
        rows = {(r["loop"], r["quantity"]): r["value"] for r in csv.DictReader(fh)}
    for key in ("delay_margin_s", "gain_margin_lower"):
        assert rep[key]["model"] == "delayed"
        assert float(rows[("delayed (as scheduled)", key)]) == pytest.approx(rep[key]["scheduled"], rel=1e-9), key


def test_an_interrupted_cosim_keeps_the_points_it_measured(fmu_dir, tmp_path, monkeypatch):
    """Ctrl-C during frequency --cosim: the stepped-sine points finished are written to
    transmissibility_measured.csv before the stop goes on (nothing was written)."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.studies import transmissibility

    def first_then_stop(tasks, workers, finish, died):
        tag, fn, args = tasks[0]
        finish(tag, fn(*args))
        raise KeyboardInterrupt
    monkeypatch.setattr(transmissibility, "run_in_pool", first_then_stop)
    with System(load_scenario("sdof-paper")) as system, pytest.raises(KeyboardInterrupt):
        transmissibility.add_measured(tmp_path, system, 5, chirp=False, log=None)
    with open(tmp_path / "transmissibility_measured.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 and rows[0]["status"] == "complete" and float(rows[0]["measured"]) > 0


def test_cosimulated_transmissibility_waits_for_the_loop_as_scheduled(fmu_dir, tmp_path, capsys):
    """The settle time came from the continuous loop (eq. 23-24), which decays faster than
    the loop as scheduled, and a loop stable only without its delay was measured (points of a
    growing response, 100x the theory). Now: the scheduled verdict's slowest decay rate, and
    refused where the loop as scheduled is unstable."""
    from orchestrator.api import System, load_scenario
    from orchestrator.cli import main
    from orchestrator.pipo.linear import loop_model
    from orchestrator.pipo.roles import loop_delay_of
    from orchestrator.pipo.summary import theory_of
    from orchestrator.studies.transmissibility import SETTLE_FACTOR, settling_time
    with System(load_scenario("sdof-paper", delays={"controller.x": 0.08})) as system:
        model = loop_model(system.scn, system.loaded, loop_delay_of(system))
        verdict = theory_of(system)["verdict"]
        slowest = min(-m["real"] for m in verdict["modes"])      # 1/s, of the loop as scheduled
        assert settling_time(model, verdict) == pytest.approx(math.log(SETTLE_FACTOR) / slowest)
        assert settling_time(model, verdict) > settling_time(model)     # the continuous loop decays faster
    assert main(["frequency", "sdof-paper", "--delay", "controller.x=0.12", "--cosim", "2", "--no-chirp",
                 "--out", str(tmp_path / "f")]) == 2
    assert "the loop as scheduled is UNSTABLE (sampled model" in capsys.readouterr().err

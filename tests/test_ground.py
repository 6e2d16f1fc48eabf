"""Ground motion in the orchestrator: the linear model's transmissibility, the ground-motion
scenarios against closed forms, measured transmissibility, the Excitation's table file, the
run plot and the commands that describe a system (info, show, output options).

Closed forms: a floor on spring k and damper c whose base moves by xg has
``x1/xg = G = (c s + k) / (m s^2 + c s + k)`` (the base-excited oscillator), at its natural
frequency ``|G| = sqrt(1 + 1 / (2 zeta)^2)`` (about 50 for zeta = 0.01); under PIPO control
(eq. 1-5 with the base moving) ``x1/xg = G / (1 - G H e^{-s tau})``, H the filter of eq. (5)
and tau the loop delay. For a chain, ``(K + s C + s^2 M) X = (k1 + s c1) e1 Xg`` (eq. 10-13).
"""
from __future__ import annotations

import csv
import json
import math
import sys

import numpy as np
import pytest

from orchestrator import load_scenario, simulate
from orchestrator.api import System
from orchestrator.cli import main
from orchestrator.cosim.errors import InputError
from orchestrator.pipo import plot_draw, plots
from orchestrator.pipo.linear import LoopModel
from orchestrator.pipo.roles import loop_delay_of

SDOF = dict(m=1.0, k=404.01, c=0.402)        # the paper's SDOF case: wn = 20.1 rad/s, zeta = 0.01 (Fig. 5)


def base_excited(m, k, c, w):
    s = 1j * w
    return (c * s + k) / (m * s * s + c * s + k)


def pipo_filter(w, omega, g, zeta_f):
    s = 1j * w
    return g * (2 * zeta_f * omega * s + omega ** 2) / (s * s + 2 * zeta_f * omega * s + omega ** 2)


def controlled(w, tau, m=SDOF["m"], k=SDOF["k"], c=SDOF["c"], omega=20.1, g=0.1, zeta_f=0.3):
    """|G / (1 - G H e^{-s tau})|: the closed form the acceptance names."""
    gp = base_excited(m, k, c, w)
    return abs(gp / (1 - gp * pipo_filter(w, omega, g, zeta_f) * np.exp(-1j * w * tau)))


# ------------------------------------------------------------------ the linear model

@pytest.mark.parametrize("tau", [0.0, 0.01, 0.05])
def test_linear_transmissibility_is_the_closed_form(tau):
    w = np.geomspace(1.0, 200.0, 40)
    model = LoopModel([SDOF["m"]], [SDOF["k"]], [SDOF["c"]], [20.1], [0.1], 0.3)
    assert np.allclose(np.abs(model.transmissibility(w, delay=tau)[0]), controlled(w, tau), rtol=1e-12)
    assert np.allclose(model.transmissibility(w, controlled=False)[0], base_excited(SDOF["m"], SDOF["k"], SDOF["c"], w),
                       rtol=1e-12)
    wn = math.sqrt(SDOF["k"] / SDOF["m"])
    zeta = SDOF["c"] / (2 * math.sqrt(SDOF["k"] * SDOF["m"]))
    at_wn = abs(model.transmissibility(np.array([wn]), controlled=False)[0, 0])
    assert at_wn == pytest.approx(math.sqrt(1 + 1 / (2 * zeta) ** 2), rel=1e-12) and 49.9 < at_wn < 50.1


def test_chain_transmissibility_solves_the_chain_equations():
    m, k, c = [1.0, 2.0, 1.5], [100.0, 150.0, 80.0], [0.1, 0.3, 0.2]
    model = LoopModel(m, k, c)
    for w in (0.5, 7.0, 13.0, 40.0):
        s = 1j * w
        stiff = np.array([[k[0] + k[1], -k[1], 0], [-k[1], k[1] + k[2], -k[2]], [0, -k[2], k[2]]])
        damp = np.array([[c[0] + c[1], -c[1], 0], [-c[1], c[1] + c[2], -c[2]], [0, -c[2], c[2]]])
        rhs = np.array([k[0] + s * c[0], 0, 0])
        direct = np.linalg.solve(stiff + s * damp - w * w * np.diag(m), rhs)
        assert np.allclose(model.transmissibility(np.array([w]), controlled=False)[:, 0], direct, rtol=1e-10)


# ------------------------------------------------------------------ the scenarios

@pytest.fixture(scope="module")
def ground_sine(fmu_dir):
    scn = load_scenario("sdof-ground-sine")
    with System(scn) as system:
        tau = loop_delay_of(system)
    return simulate(scn), tau


def test_sdof_ground_sine_agrees_with_the_closed_form_to_one_percent(ground_sine):
    result, tau = ground_sine
    tr = result.summary["transmissibility"]
    f = tr["plant"]["frequency_hz"]
    w = 2 * math.pi * f
    assert w == pytest.approx(20.1, rel=1e-12)           # "mode:1@plant" in Hz: the plant's natural frequency
    assert tr["plant"]["measured"][0] == pytest.approx(controlled(w, tau), rel=0.01)
    bare = abs(base_excited(SDOF["m"], SDOF["k"], SDOF["c"], w))
    assert tr["bare"]["measured"][0] == pytest.approx(bare, rel=0.01) and 49.5 < tr["bare"]["measured"][0] < 50.5
    assert tr["plant"]["theory_delayed"][0] == pytest.approx(controlled(w, tau), rel=1e-9)
    # the continuous reference is driven by the same ground: within a few per cent of the response
    assert result.summary["reference"]["max_abs_error"] < 0.03 * result.summary["floors"]["plant"]["x1"]["peak_m"]
    assert result.summary["forced"] and result.summary["stable"]
    # steady over 25-40 s: the bare plant's transient (1/e in 5 s) leaves its amplitude still
    # growing by exp(-15 / 5) of it at most
    for plant in ("plant", "bare"):
        assert abs(tr[plant]["drift"][0]) < 0.01, plant


def test_a_sine_response_not_yet_steady_is_said_to_be(fmu_dir, tmp_path, capsys):
    """sdof-ground-sine measured from 1 s of a 3 s run: the bare plant's response is still
    building up (its time constant is 5 s), which ``run`` says beside its ratio; from
    2.9 s, less than one period: the ratio is not measured, and said so."""
    assert main(["run", "sdof-ground-sine", "--stop-time", "3", "--analysis-start", "1", "--no-plot",
                 "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    tr = json.loads((tmp_path / "a" / "summary.json").read_text())["transmissibility"]
    assert tr["bare"]["drift"][0] > 0.5                # the amplitude grows by half or more in 2 s
    assert "not steady yet: x1's amplitude changes by +" in out and "--analysis-start" in out
    assert main(["run", "sdof-ground-sine", "--stop-time", "3", "--analysis-start", "2.9", "--no-plot",
                 "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    f_hz = 20.1 / (2 * math.pi)                       # "mode:1@plant": the paper's SDOF wn (Fig. 5)
    assert f"x1/xg          bare: not measured: less than one period of {f_hz:g} Hz after t = 2.9 s" in out
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["transmissibility"] is None and set(summary["transmissibility_not_measured"]) == {"plant", "bare"}


def test_forced_run_plot_has_the_floor_the_ground_and_the_steady_state(ground_sine, tmp_path):
    result, _ = ground_sine
    panels = plots.pipo_panels(result)
    names = [p.name for p in panels]
    assert names[0].startswith("x1") and "ground xg" in names and any(p.own_time for p in panels)
    labels = [c.label for c in panels[0].curves]
    assert any("uncontrolled (co-simulated 'bare')" in lab for lab in labels)
    assert plots.title(result).splitlines()[0] == "sdof-ground-sine: complete"
    assert result.plot(tmp_path / "p.png") is None and (tmp_path / "p.png").stat().st_size > 20000


def test_mdof_earthquake_reports_peak_and_rms_with_and_without_control(fmu_dir):
    result = simulate(load_scenario("mdof-earthquake"))
    floors = result.summary["floors"]
    assert set(floors) == {"plant", "bare"} and result.summary["status"] == "complete"
    for who in ("plant", "bare"):
        for i in (1, 2, 3):
            x = result[f"{who}.x{i}"]
            assert floors[who][f"x{i}"]["peak_m"] == float(np.max(np.abs(x)))
            assert floors[who][f"x{i}"]["rms_m"] == pytest.approx(float(np.sqrt(np.mean(x * x))), rel=1e-12)
    for i in (1, 2, 3):            # control lowers every floor's RMS motion
        assert floors["plant"][f"x{i}"]["rms_m"] < 0.7 * floors["bare"][f"x{i}"]["rms_m"]
    # the linear model's uncontrolled chain agrees with the co-simulated one
    unc = result.summary["uncontrolled"]["floors"]
    assert unc["x3"]["rms_m"] == pytest.approx(floors["bare"]["x3"]["rms_m"], rel=1e-3)


def test_earthquake_is_seeded_and_repeatable(fmu_dir):
    a = simulate(load_scenario("mdof-earthquake", stop_time="3"))
    b = simulate(load_scenario("mdof-earthquake", stop_time="3", steps={"ground": "1e-3"}, output_interval="1e-3"))
    c = simulate(load_scenario("mdof-earthquake", stop_time="3", set={"ground.seed": 2}))
    # the same seed: the same motion whatever the step (to the rounding of the step's end time t + h)
    assert np.max(np.abs(a["ground.y"] - b["ground.y"])) < 1e-15 and np.max(np.abs(a["ground.y"])) > 1e-4
    assert np.array_equal(a["plant.x3"], simulate(load_scenario("mdof-earthquake", stop_time="3"))["plant.x3"])
    assert not np.allclose(a["ground.y"], c["ground.y"])


def test_dead_band_leaves_more_motion_than_the_linear_loop(fmu_dir):
    s = simulate(load_scenario("sdof-experiment-ground", stop_time="22", analysis_start="16")).summary
    tr = s["transmissibility"]
    zeta = 2.654 / (2 * math.sqrt(808.52 * 2.0))
    assert tr["bare"]["measured"][0] == pytest.approx(math.sqrt(1 + 1 / (2 * zeta) ** 2), rel=0.01)
    assert tr["plant"]["measured"][0] > 1.3 * tr["plant"]["theory_delayed"][0]      # the dead band's residual
    assert tr["plant"]["measured"][0] < 0.6 * tr["bare"]["measured"][0]              # control still acts


# ------------------------------------------------------------------ measured transmissibility

def test_frequency_cosim_points_lie_on_the_delayed_theory(fmu_dir, tmp_path):
    out = tmp_path / "freq"
    assert main(["frequency", "sdof-paper", "--cosim", "7", "--workers", "2", "--out", str(out)]) == 0
    with System(load_scenario("sdof-paper")) as system:
        tau = loop_delay_of(system)
    with open(out / "transmissibility_measured.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 7 and all(r["status"] == "complete" for r in rows)
    for r in rows:
        w = 2 * math.pi * float(r["frequency_hz"])
        assert float(r["measured"]) == pytest.approx(controlled(w, tau), rel=0.01), r["frequency_hz"]
    with open(out / "transmissibility_chirp.csv", newline="") as fh:
        chirp = [r for r in csv.DictReader(fh) if float(r["coherence_x1"]) > 0.99]
    assert len(chirp) > 10
    errors = [abs(float(r["x1"]) / controlled(2 * math.pi * float(r["frequency_hz"]), tau) - 1) for r in chirp]
    assert np.median(errors) < 0.05
    assert (out / "transmissibility.png").stat().st_size > 20000


# ------------------------------------------------------------------ the Excitation's file

def _table_scenario(folder, file):
    (folder / "sc.toml").write_text(f"""
[simulation]
stop_time = 0.5
[instances.src]
fmu = "Excitation"
step_size = 1e-3
parameters = {{ kind = 5, file = "{file}" }}
""")
    return folder / "sc.toml"


def test_a_table_file_is_relative_to_the_scenario(fmu_dir, tmp_path, monkeypatch):
    folder = tmp_path / "case"
    folder.mkdir()
    (folder / "table.csv").write_text("time,value\n0,0\n1,2\n")
    monkeypatch.chdir(tmp_path)               # not the scenario's folder
    result = simulate(load_scenario(str(_table_scenario(folder, "table.csv"))))
    assert result["src.y"][-1] == pytest.approx(1.0) and result["src.y"][250] == pytest.approx(0.5)
    with pytest.raises(InputError) as err:
        System(load_scenario(str(_table_scenario(folder, "missing.csv"))))
    assert "instances.src.parameters.file: 'missing.csv' does not exist" in str(err.value)
    assert str(folder / "missing.csv") in str(err.value)


# ------------------------------------------------------------------ plots

def test_floors_to_show_and_the_log_envelope():
    assert plots.floors_to_show([1, 2, 3]) == [1, 2, 3]
    assert plots.floors_to_show([1, 9, 2, 3, 4, 5]) == [1, 2, 6]
    assert plots.floors_to_show([9, 1, 2, 3, 4]) == [1, 5]
    t = np.linspace(0, 10, 10001)
    x = np.exp(-t) * np.sin(20 * t)
    assert plots.decades(t, x, 0.0) > 3
    te, env = plots.envelope(t, x)
    assert np.all(np.diff(env) <= 0) and env[0] == pytest.approx(np.max(np.abs(x)))
    assert te[-1] < 10 and env[-1] == pytest.approx(np.abs(x[len(te) - 1]))


def test_a_diverging_reference_is_clipped_to_the_axis():
    t = np.linspace(0, 5, 501)
    panel = plots.Panel("x1")
    panel.curves.append(plots.Curve(t, 1e-3 * np.sin(t), "co-simulation", plots.COSIM))
    panel.curves.append(plots.Curve(t, 1e-3 * np.exp(t) * np.sin(t), "reference", plots.REFERENCE, sets_limits=False))
    lo, hi = plot_draw.limits(panel)
    assert hi == pytest.approx(1e-3, rel=1e-3) and lo == pytest.approx(-1e-3, rel=1e-3)
    panel.curves[1] = plots.Curve(t, 1.5e-3 * np.sin(t), "reference", plots.REFERENCE, sets_limits=False)
    assert plot_draw.limits(panel)[1] == pytest.approx(1.5e-3, rel=1e-3)      # within reach: it widens the axis


def test_run_plot_options_and_compare_uncontrolled(fmu_dir, tmp_path):
    out = tmp_path / "cu"
    assert main(["run", "sdof-paper", "--stop-time", "2", "--compare-uncontrolled", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    alone = simulate(load_scenario("sdof-paper", stop_time="2", set={"controller.g1": 0.0}))
    x = alone["plant.x1"]
    assert s["uncontrolled"]["source"].startswith("co-simulation")
    assert s["uncontrolled"]["floors"]["x1"]["peak_m"] == float(np.max(np.abs(x)))
    assert main(["run", "sdof-paper", "--stop-time", "1", "--no-plot", "--out", str(tmp_path / "np")]) == 0
    assert not (tmp_path / "np" / "plot.png").exists()
    assert main(["run", "sdof-paper", "--stop-time", "1", "--plot", "plant.v*", "actuator.u",
                 "--out", str(tmp_path / "pl")]) == 0
    assert (tmp_path / "pl" / "plot.png").stat().st_size > 10000


def test_interrupted_title_names_the_time():
    from orchestrator.pipo.study import Result
    r = Result(np.linspace(0, 1, 11), {}, None, {"scenario": "x", "status": "interrupted", "simulated_until": 1.25,
                                                 "analysis": {"signal": "plant.x1"}, "damping_ratio": None})
    assert plots.title(r).splitlines()[0] == "x: interrupted at t = 1.25 s"


def test_to_dataframe_needs_pandas_and_says_so(monkeypatch):
    from orchestrator.pipo.study import Result
    r = Result(np.array([0.0, 1.0]), {"a.x": np.array([1.0, 2.0])}, None, {})
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match="pip install pandas"):
        r.to_dataframe()


def test_to_dataframe_with_pandas():
    pytest.importorskip("pandas")
    from orchestrator.pipo.study import Result
    r = Result(np.array([0.0, 1.0]), {"a.x": np.array([1.0, 2.0])}, None, {})
    frame = r.to_dataframe()
    assert list(frame.columns) == ["a.x"] and frame.index.name == "time" and frame["a.x"].iloc[1] == 2.0


# ------------------------------------------------------------------ describing a system

def test_info_lists_the_variables(fmu_dir, capsys):
    assert main(["info", "Excitation"]) == 0
    out = capsys.readouterr().out
    assert "model          Excitation" in out and "FMI version    2.0, co-simulation" in out
    assert "default experiment: start 0.0 s, stop 10.0 s, step size 0.001 s" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("frequency "))
    assert line.split()[:6] == ["frequency", "parameter", "fixed", "Real", "1", "Hz"]
    assert main(["info", "Plantt1DOF"]) == 2
    assert "did you mean 'Plant1DOF'" in capsys.readouterr().err


def test_show_lists_the_parameters_in_use(fmu_dir, capsys):
    assert main(["show", "sdof-experiment"]) == 0
    out = capsys.readouterr().out
    assert "g1 = 0.1*" in out and "zeta_f = 0.3*" in out         # dimensionless: no unit
    assert "discretization = 1," in out            # an FMU default, unmarked
    from orchestrator.api import System
    from orchestrator.cosim.fmu_access import variable_unit
    with System(load_scenario("sdof-experiment")) as system:      # each with the unit its FMU declares
        servo = system.loaded["actuator"]
        plant = system.loaded["plant"]
        units = {n: variable_unit(lf, lf.variables[n]) for lf, n in ((servo, "deadband"), (plant, "k1"), (plant, "m1"))}
    assert units == {"deadband": "m/s", "k1": "N/m", "m1": "kg"}
    assert "deadband = 0.0002 m/s*" in out and "k1 = 808.52 N/m*" in out and "m1 = 2 kg*" in out


def test_output_options(fmu_dir, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "sdof-paper", "--stop-time", "0.5", "--output-interval", "0.01", "--analysis-start", "0.1",
                 "--output-variables", "plant.x*", "actuator.u", "--no-plot", "--out", str(out)]) == 0
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0] == "time,plant.x1,actuator.u" and len(lines) == 1 + 51
    assert json.loads((out / "summary.json").read_text())["analysis"]["start"] == 0.1
    capsys.readouterr()
    assert main(["run", "sdof-paper", "--output-variables", "plant.q*", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--output-variables plant.q*: 'plant.q*' matches no recorded signal" in err[0]


@pytest.mark.parametrize("name", ["mdof-earthquake", "sdof-ground-sine", "sdof-experiment-ground"])
def test_the_references_ground_is_the_excitations_y_and_dy(fmu_dir, name):
    """``excitation.ground_motion``: where one Excitation's y drives ``xg`` and its dy
    ``vg`` the ground is one evaluation of its model for both, the same numbers as each
    input read from its own output."""
    import inspect
    from orchestrator.pipo.excitation import GROUND, excitation_model, ground_motion, source_of
    scn = load_scenario(name)
    with System(scn, build=False) as system:
        for plant in [n for n, f in system.loaded.items() if f.md.modelName.startswith("Plant")]:
            g = ground_motion(scn, system.loaded, plant)
            sources = [source_of(scn, f"{plant}.{var}") for var in GROUND]
            assert g is not None and all(src is not None for src in sources), (plant, sources)
            assert inspect.ismethod(g) and g.__name__ == "value"     # the model's own, called once
            for t in np.linspace(-0.5, float(scn.stop_time), 97):
                expected = []
                for src in sources:
                    inst, var = src.split(".", 1)
                    model = excitation_model(system.loaded[inst], scn.instances[inst].parameters)
                    expected.append(model.value(t)[("y", "dy").index(var)])
                assert tuple(g(t)) == tuple(expected), (plant, t)


def _sine_driven(a, bg, c, amplitude, omega, phase):
    """p' = a p + c + bg (A sin(W t + phase), A W cos(W t + phase)) as one linear system,
    the sine's own state [sin, cos] appended: its exact solution is ``exact_piece``'s."""
    size = len(a)
    big = np.zeros((size + 2, size + 2))
    big[:size, :size] = a
    big[:size, size:] = bg @ np.diag([amplitude, amplitude * omega])
    big[size:, size:] = [[0.0, omega], [-omega, 0.0]]
    return big, np.concatenate([c, [0.0, 0.0]]), np.array([math.sin(phase), math.cos(phase)])


@pytest.mark.parametrize("interval", [1e-3, 25e-3])
def test_driven_piece_is_the_exact_solution_of_a_sine_driven_oscillator(interval):
    """``reference.driven_piece`` (Gauss-Legendre on the ground's share) against the exact
    solution of the oscillator and the sine as one linear system (``exact_piece``, itself
    checked against the closed form): the paper's SDOF floor on its base, 3 Hz, a constant
    force too; on 1 ms outputs (one part per interval) and 25 ms (several)."""
    from orchestrator.pipo.reference import GAUSS_NODES, MAX_GROUND_NODES, STEP_RATE, driven_piece, exact_piece
    w, z = 20.1, 0.01
    a = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    bg = np.array([[0.0, 0.0], [w * w, 2 * z * w]])       # k1/m and c1/m per m and m/s of the base
    c = np.array([0.0, 0.5])
    amplitude, omega, phase = 1e-3, 2 * math.pi * 3.0, 0.7
    t0, t1 = 0.25, 6.0
    ts = np.arange(1, int((t1 - t0) / interval)) * interval + t0 + interval / 3   # first and last unlike the rest
    big, big_c, start = _sine_driven(a, bg, c, amplitude, omega, omega * t0 + phase)
    want, want_end = exact_piece(big, big_c, np.concatenate([[1e-3, 0.0], start]), t0, t1, ts)

    def ground(t):
        return amplitude * math.sin(omega * t + phase), amplitude * omega * math.cos(omega * t + phase)
    got, end = driven_piece(a, c, bg, ground, np.array([1e-3, 0.0]), t0, t1, ts, omega)
    scale = np.max(np.abs(want[:2]), axis=1)
    assert np.max(np.abs(got - want[:2]) / scale[:, None]) < 1e-10
    assert np.max(np.abs(end - want_end[:2]) / scale) < 1e-10
    # a ground too fast for MAX_GROUND_NODES quadrature nodes over the piece: left to the integrator
    too_fast = MAX_GROUND_NODES / (GAUSS_NODES * (len(ts) + 1)) * STEP_RATE / interval * 2
    assert driven_piece(a, c, bg, ground, np.zeros(2), t0, t1, ts, too_fast) is None


def test_reference_of_a_ground_that_starts_between_outputs(fmu_dir):
    """The continuous reference of sdof-ground-sine with its sine starting at 0.1234 s, at
    a phase of 0.7 rad (xg jumps there, between two outputs 1 ms apart): the loop at rest
    until then, then the closed loop of eq. (23)-(24) and the sine as one linear system,
    solved exactly (``exact_piece``). The start is a piece's end (``ground_with_smoothness``)."""
    from orchestrator.pipo.excitation import excitation_model
    from orchestrator.pipo.reference import build_closed_loop, exact_piece, simulate_reference
    scn = load_scenario("sdof-ground-sine", stop_time="2", analysis_start="1",
                        set={"floor.start_time": 0.1234, "floor.phase": 0.7})
    with System(scn, build=False) as system:
        t = system.tb.seconds_of(system.record_ticks)
        ref = simulate_reference(system.scn, system.loaded, t)
        sine = excitation_model(system.loaded["floor"], scn.instances["floor"].parameters)
        loop, _, _ = build_closed_loop(system.scn, system.loaded)
    amplitude, omega = sine.params["amplitude"], sine.shape.omega
    big, big_c, start = _sine_driven(loop.ac, loop.bg, np.zeros(len(loop.ac)), amplitude, omega, 0.7)
    on = t > 0.1234
    want, _ = exact_piece(big, big_c, np.concatenate([np.zeros(len(loop.ac)), start]), 0.1234, 2.0, t[on])
    x1 = ref["plant.x1"]
    assert np.all(x1[~on] == 0.0)
    assert np.max(np.abs(x1[on] - want[0])) < 1e-10 * np.max(np.abs(want[0]))



def test_reference_across_a_ramp_under_ground_motion_is_scipys(fmu_dir, monkeypatch):
    """sdof-ground-sine with its controller switched on over a 0.3 s ramp from the start:
    the ramp's piece under the moving ground (collocation, the ground in its force) and the
    rest (quadrature) against scipy's DOP853 at rtol 1e-12 over the same pieces."""
    import scipy.integrate
    from orchestrator.pipo import reference
    scn = load_scenario("sdof-ground-sine", stop_time="2", analysis_start="1", set={"controller.ramp_time": 0.3})
    with System(scn, build=False) as system:
        t = system.tb.seconds_of(system.record_ticks)
        got = reference.simulate_reference(system.scn, system.loaded, t)
        real = scipy.integrate.solve_ivp
        monkeypatch.setattr(scipy.integrate, "solve_ivp", lambda *a, **k: real(*a, **dict(k, rtol=1e-12, atol=1e-15)))
        monkeypatch.setattr(reference, "varying_piece", lambda *a, **k: None)
        monkeypatch.setattr(reference, "driven_piece", lambda *a, **k: None)
        want = reference.simulate_reference(system.scn, system.loaded, t)
    for key, values in want.items():
        assert np.max(np.abs(got[key] - values)) <= 1e-9 * np.max(np.abs(values)), key


def test_a_ramp_restarts_where_a_pulse_that_switched_it_off_ends():
    """``reference._ramp_starts``: the controller on from the start, switched off at 1 s for
    0.5 s (a pulse): its ramp starts again at 1.5 s, as the pieces' events start it, and a
    piece ends where that ramp ends."""
    from orchestrator.pipo.reference import _bounds, _Ramp, _ramp_starts
    changes = [(1.0, "enable", False), (1.5, "enable", None)]
    assert _ramp_starts(changes, {"enable": True}, _Ramp(0.3, 0.0)) == [1.5]
    starts, ends = _bounds(changes, 4.0, _Ramp(0.3, 0.0), {"enable": True})
    assert starts == [0.0, 0.3, 1.0, 1.5, 1.8] and ends == [0.3, 1.0, 1.5, 1.8, 4.0]


def test_ground_with_smoothness_of_one_driven_input(fmu_dir, tmp_path):
    """``excitation.ground_with_smoothness`` where an Excitation drives ``xg`` alone (``vg``
    left at its start value): the Excitation's own rate and corners; nothing moving: None."""
    from orchestrator.pipo.excitation import excitation_model, ground_with_smoothness
    text = open(load_scenario("sdof-ground-sine").source).read()
    text = text.replace('[[connections]]\nfrom = "floor.dy"\nto = "plant.vg"\n', "")
    assert 'to = "plant.vg"' not in text
    path = tmp_path / "xg-only.toml"
    path.write_text(text)
    scn = load_scenario(str(path), set={"floor.start_time": 0.25})
    with System(scn, build=False) as system:
        g, smooth = ground_with_smoothness(scn, system.loaded, "plant")
        model = excitation_model(system.loaded["floor"], scn.instances["floor"].parameters)
        assert g(0.5) == (model.value(0.5)[0], 0.0)
        assert smooth == model.smoothness() == (model.shape.omega, [0.25])
    with System(load_scenario("sdof-paper"), build=False) as system:
        assert ground_with_smoothness(system.scn, system.loaded, "plant") == (None, None)


def test_refused_excitation_parameters_come_before_anything_runs(fmu_dir, tmp_path, capsys):
    """An Excitation's refused parameters (``checks.check_model_parameters``) are bad input
    for every command, found before anything runs, in one line: a kind that does not exist
    and a negative ramp together, named by their overrides; a malformed table named by its
    file and line."""
    assert main(["frequency", "sdof-ground-sine", "--set", "floor.kind=7", "--set", "controller.ramp_time=-1",
                 "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2 problems" in err[0] and "--set floor.kind=7: kind = 7 must be one of" in err[0]
    assert "--set controller.ramp_time=-1: ramp_time = -1.0 s must be >= 0" in err[0]
    assert not (tmp_path / "f").exists()
    bad = tmp_path / "bad.csv"
    bad.write_text("time,value\n0,0\n0.5,abc\n")
    assert main(["run", "sdof-ground-sine", "--set", "floor.kind=5", "--set", f"floor.file={bad}",
                 "--out", str(tmp_path / "r")]) == 2
    out = capsys.readouterr()
    err = out.err.strip().splitlines()
    assert len(err) == 1 and f"file = '{bad}', line 3: not a number" in err[0]
    assert "instances:" not in out.out and not (tmp_path / "r").exists()      # nothing described or run


def test_reference_under_a_long_table_is_scipys(fmu_dir, tmp_path, monkeypatch):
    """A table of 300 rows at uneven times between the outputs (more corners than
    ``MAX_BREAKS``, so the output intervals with a row inside take their share part by part,
    ``_cornered_shares``): no integrator is called, and the reference is scipy's DOP853 at
    rtol 1e-12 to 1e-9 of each signal's peak."""
    import scipy.integrate
    from orchestrator.pipo import reference
    rows, t = ["time,value"], 0.0
    for i in range(300):
        rows.append(f"{t:.6f},{1e-3 * math.sin(7 * t) * (1 + 0.3 * math.cos(3 * t)):.6e}")
        t += 0.01 * (0.5 + (i * 0.618) % 1.0)
    table = tmp_path / "record.csv"
    table.write_text("\n".join(rows) + "\n")
    scn = load_scenario("sdof-ground-sine", stop_time="2", analysis_start="1",
                        set={"floor.kind": 5, "floor.file": str(table)})
    real = scipy.integrate.solve_ivp
    with System(scn, build=False) as system:
        times = system.tb.seconds_of(system.record_ticks)
        with monkeypatch.context() as mp:
            mp.setattr(scipy.integrate, "solve_ivp", lambda *a, **k: pytest.fail("integrated"))
            got = reference.simulate_reference(system.scn, system.loaded, times)
        monkeypatch.setattr(scipy.integrate, "solve_ivp", lambda *a, **k: real(*a, **dict(k, rtol=1e-12, atol=1e-15)))
        monkeypatch.setattr(reference, "driven_piece", lambda *a, **k: None)
        want = reference.simulate_reference(system.scn, system.loaded, times)
    assert reference.MAX_BREAKS < 300
    for key, values in want.items():
        assert np.max(np.abs(got[key] - values)) <= 1e-9 * np.max(np.abs(values)), key


def test_a_table_given_on_the_command_line_is_relative_to_the_working_directory(fmu_dir, tmp_path, monkeypatch,
                                                                                 capsys):
    """``--set floor.file=record.csv`` on a built-in scenario: the file is looked for in the
    working directory, not beside the scenario; a missing one named so, once."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "record.csv").write_text("time,value\n0,0\n1,0.001\n3,0\n")
    args = ["run", "sdof-ground-sine", "--stop-time", "3", "--analysis-start", "1", "--no-plot",
            "--set", "floor.kind=5"]
    assert main(args + ["--set", "floor.file=record.csv", "--out", str(tmp_path / "a")]) == 0
    capsys.readouterr()
    assert main(args + ["--set", "floor.file=missing.csv", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].count("does not exist") == 1
    assert f"looked for {tmp_path / 'missing.csv'}; a relative path is relative to the working directory" in err[0]


def test_a_table_without_a_file_and_a_sine_that_starts_late(fmu_dir, tmp_path, capsys):
    """kind 5 with no file named is bad input before anything runs; a sine that starts at
    5 s is measured from its start, not from analysis.start (the silent seconds before it
    would make the ratio and its drift meaningless)."""
    assert main(["run", "sdof-ground-sine", "--stop-time", "1", "--analysis-start", "0.5",
                 "--set", "floor.kind=5", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "kind 5 (table) needs a CSV file" in err[0]
    assert main(["run", "sdof-ground-sine", "--stop-time", "8", "--analysis-start", "1", "--no-plot",
                 "--set", "floor.start_time=5", "--out", str(tmp_path / "b")]) == 0
    text = (tmp_path / "b" / "summary.json").read_text()
    assert "Infinity" not in text
    tr = json.loads(text)["transmissibility"]
    assert all(d is not None for d in tr["bare"]["drift"])


def test_an_override_is_named_only_beside_its_own_instance():
    """``overrides.attribute``: a problem of the file's ``bare`` plant that mentions m1 is
    not blamed on ``--set plant.m1=2`` (another instance's), while one that mentions
    stop_time names ``--stop-time 3`` (the whole scenario's)."""
    from orchestrator.cosim.overrides import attribute
    origins = {"instances.plant.parameters.m1": "--set plant.m1=2", "simulation.stop_time": "--stop-time 3"}
    got = attribute(["instances.bare.parameters.m1: m1 = 0.0 kg must be > 0",
                     "instances.plant.parameters.k1: k1 = -1 N/m must be >= 0 (m1 too)",
                     "analysis.start: 25 s must be before stop_time (3 s)"], origins)
    assert got == ["instances.bare.parameters.m1: m1 = 0.0 kg must be > 0",
                   "instances.plant.parameters.k1: k1 = -1 N/m must be >= 0 (m1 too) (m1 set by --set plant.m1=2)",
                   "analysis.start: 25 s must be before stop_time (3 s) (stop_time set by --stop-time 3)"]


def test_a_ground_of_khz_gets_its_reference_in_seconds_or_none_not_minutes_of_integration(fmu_dir):
    """sdof-ground-sine with its sine at 1.5 kHz over 30 s (1 ms outputs): 38 quadrature parts
    of each interval, within ``MAX_GROUND_NODES`` and evaluated ``CHUNK_NODES`` at a time;
    before, more than 16 parts went to solve_ivp (393 s and 0.75 GB here). It matches the
    loop and the sine solved as one linear system (``exact_piece``). At 6 kHz over 100 s,
    beyond the nodes and beyond ``MAX_INTEGRATED_CYCLES``: no reference (None) at once;
    over 10 s it is made, and the run is warned that its 0.1 ms steps alias the sine."""
    from orchestrator.pipo.excitation import aliasing_warnings, excitation_model
    from orchestrator.pipo.reference import build_closed_loop, exact_piece, simulate_reference

    def reference_and_exact(frequency, stop):
        scn = load_scenario("sdof-ground-sine", stop_time=str(stop), analysis_start="1",
                            set={"floor.frequency": frequency})
        with System(scn, build=False) as system:
            t = system.tb.seconds_of(system.record_ticks)
            ref = simulate_reference(system.scn, system.loaded, t)
            sine = excitation_model(system.loaded["floor"], scn.instances["floor"].parameters)
            loop, _, _ = build_closed_loop(system.scn, system.loaded)
            said = aliasing_warnings(system.scn, system.loaded)
        if ref is None:
            return None, None, said
        big, big_c, start = _sine_driven(loop.ac, loop.bg, np.zeros(len(loop.ac)), sine.params["amplitude"],
                                         sine.shape.omega, 0.0)
        want, _ = exact_piece(big, big_c, np.concatenate([np.zeros(len(loop.ac)), start]), 0.0, float(stop), t[1:])
        return ref["plant.x1"][1:], want[0], said
    got, want, said = reference_and_exact(1500.0, 30)
    assert said == [] and np.max(np.abs(got - want)) < 1e-6 * np.max(np.abs(want))
    got, want, said = reference_and_exact(6000.0, 10)
    assert np.max(np.abs(got - want)) < 1e-6 * np.max(np.abs(want))
    assert said == ["instances.floor: its sine at 6000 Hz is above 5000 Hz, the Nyquist frequency of the 0.0001 s "
                    "steps at which plant.xg, plant.vg, bare.xg, bare.vg take it: what arrives is aliased"]
    assert reference_and_exact(6000.0, 100)[0] is None
    s = simulate(load_scenario("sdof-ground-sine", stop_time="100", analysis_start="1",
                               set={"floor.frequency": 6000.0}), theory=False).summary
    assert s["reference"] is None and s["reference_not_made"].startswith("the reference was not solved on this run's")

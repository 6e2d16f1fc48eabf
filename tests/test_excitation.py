"""The Excitation signal source against closed forms, spectra and files; its FMU against the
pure model; ground motion from it driving the plant FMU."""
from __future__ import annotations

import math
import shutil
import tempfile

import numpy as np
import pytest
import scipy.integrate
import scipy.signal
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from components import spectral
from components.errors import ParameterError
from components.excitation import Excitation
from components.fmu.wrappers import plant_defaults
from components.plant import ShearChain

TIMES = np.concatenate([[-0.5, 0.0, 0.3], np.random.default_rng(5).uniform(-1.0, 25.0, 2000)])


def values(ex, times):
    out = np.array([ex.value(float(t)) for t in times])
    return out[:, 0], out[:, 1]


def test_sine_closed_form():
    a, f, phase, t0, off = 0.002, 1.7, 0.4, 0.3, 0.01
    ex = Excitation(kind=1, amplitude=a, frequency=f, phase=phase, start_time=t0, offset=off)
    y, dy = values(ex, TIMES)
    tau = TIMES - t0
    on = tau >= 0
    assert np.max(np.abs(y - np.where(on, off + a * np.sin(2 * np.pi * f * tau + phase), off))) < 1e-12 * a
    assert np.max(np.abs(dy - np.where(on, a * 2 * np.pi * f * np.cos(2 * np.pi * f * tau + phase), 0.0))) < 1e-12 * a * 2 * np.pi * f


@pytest.mark.parametrize("sweep, method", [(0, "linear"), (1, "logarithmic")])
def test_chirp_against_scipy_chirp(sweep, method):
    """scipy.signal.chirp gives cos(theta + phi); ours is A sin(theta + phase). After the
    sweep the frequency stays at f_stop with a continuous phase."""
    a, f0, f1, dur, phase, t0 = 0.003, 0.5, 8.0, 12.0, 0.2, 1.0
    ex = Excitation(kind=2, amplitude=a, f_start=f0, f_stop=f1, duration=dur, sweep=sweep, phase=phase, start_time=t0)
    y, dy = values(ex, TIMES)
    tau = TIMES - t0
    inside, after = (tau >= 0) & (tau <= dur), tau > dur
    ref = a * scipy.signal.chirp(tau[inside], f0, dur, f1, method, phi=np.degrees(phase - np.pi / 2))
    cos_arg = scipy.signal.chirp(tau[inside], f0, dur, f1, method, phi=np.degrees(phase))
    f_inst = f0 + (f1 - f0) * tau[inside] / dur if sweep == 0 else f0 * (f1 / f0) ** (tau[inside] / dur)
    scale = 2 * np.pi * f1 * a
    assert np.max(np.abs(y[inside] - ref)) < 1e-12 * a
    assert np.max(np.abs(dy[inside] - a * 2 * np.pi * f_inst * cos_arg)) < 1e-12 * scale
    theta_end = 2 * np.pi * (f0 * dur + (f1 - f0) * dur / 2) if sweep == 0 else 2 * np.pi * f0 * dur * (f1 / f0 - 1) / np.log(f1 / f0)
    arg = theta_end + 2 * np.pi * f1 * (tau[after] - dur) + phase
    assert np.max(np.abs(y[after] - a * np.sin(arg))) < 1e-12 * a
    assert np.max(np.abs(dy[after] - scale * np.cos(arg))) < 1e-12 * scale
    assert np.all(y[tau < 0] == 0.0) and np.all(dy[tau < 0] == 0.0)


def test_half_sine_pulse_closed_form():
    a, dur, t0 = -0.004, 0.25, 2.0
    ex = Excitation(kind=6, amplitude=a, duration=dur, start_time=t0)
    times = np.concatenate([TIMES, t0 + dur * np.linspace(0, 1, 401)])
    y, dy = values(ex, times)
    tau = times - t0
    on = (tau >= 0) & (tau < dur)
    assert np.max(np.abs(y - np.where(on, a * np.sin(np.pi * tau / dur), 0.0))) < 1e-12 * abs(a)
    assert np.max(np.abs(dy - np.where(on, a * np.pi / dur * np.cos(np.pi * tau / dur), 0.0))) < 1e-12 * abs(a) * np.pi / dur


def test_spectral_process_is_the_cosine_sum():
    """At the nodes the FFT gives the cosine sum (Shinozuka-Deodatis eq. 45) to rounding; in
    between the cubic Hermite interpolant stays within its bound sum a_k (w_k dt)^4 / 384."""
    p = spectral.SpectralProcess(spectral.white_amplitudes(1.0, 300), 30.0, 11)
    k = np.arange(1, 301) * p.domega
    nodes = np.arange(0, p.nodes, 37)
    at_nodes = np.array([p.value(j * p.dt) for j in nodes])
    direct = np.array([p.direct(j * p.dt) for j in nodes])
    assert np.max(np.abs(at_nodes - direct)[:, 0]) < 1e-12
    assert np.max(np.abs(at_nodes - direct)[:, 1]) < 1e-12 * k[-1]
    times = np.random.default_rng(2).uniform(0, 90, 300)
    between = np.array([p.value(t)[0] - p.direct(t)[0] for t in times])
    bound = np.sum(np.array(p.amplitudes) * (k * p.dt) ** 4) / 384
    assert np.max(np.abs(between)) < bound
    assert p.value(12.5) == p.value(42.5)                             # period T0 = 30 s


def _welch(ex, fs, length, nperseg):
    t = np.arange(0.0, length, 1.0 / fs)
    y = values(ex, t)[0]
    f, psd = scipy.signal.welch(y, fs, nperseg=nperseg)
    return y, f, psd


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_noise_spectrum_is_flat_to_the_bandwidth(seed):
    """One-sided PSD amplitude^2 / B (per Hz) up to B, nothing above. Welch over one record
    (100 s) in 10 s Hann segments: a bin scatters by about 30 %, a 1 Hz band (10 bins) by
    about 8 %: tolerance 20 % per 1 Hz band, 3 % over the whole band."""
    a, b = 0.5, 20.0
    ex = Excitation(kind=3, amplitude=a, bandwidth=b, record_length=100.0, seed=seed)
    y, f, psd = _welch(ex, 200.0, 100.0, 2000)
    level = a * a / b
    bands = np.array([psd[(f >= lo) & (f < lo + 1)].mean() / level for lo in range(1, 19)])
    assert np.all(np.abs(bands - 1) < 0.2), bands
    assert abs(psd[(f > 0.5) & (f < b - 0.5)].mean() / level - 1) < 0.03
    assert psd[f > 1.1 * b].max() < 1e-6 * level
    assert abs(np.sqrt(np.mean(y ** 2)) / a - 1) < 1e-4          # RMS over a whole record


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_kanai_tajimi_spectrum(seed):
    """Stationary part (no envelope): Welch PSD against 2 * 2 pi * S(2 pi f) (one-sided, per
    Hz), S0 from the RMS and the integral of the shape up to the cut-off (scipy quad)."""
    wg, zg, a, b = 15.6, 0.6, 0.3, 25.0
    ex = Excitation(kind=4, amplitude=a, bandwidth=b, record_length=100.0, seed=seed,
                    omega_g=wg, zeta_g=zg, t_rise=0.0, t_strong=1e9)

    def shape(w):
        return (wg ** 4 + 4 * zg ** 2 * wg ** 2 * w ** 2) / ((wg ** 2 - w ** 2) ** 2 + 4 * zg ** 2 * wg ** 2 * w ** 2)
    s0 = a * a / (2 * scipy.integrate.quad(shape, 0.0, 2 * np.pi * b, limit=200)[0])
    y, f, psd = _welch(ex, 200.0, 100.0, 2000)
    expected = 4 * np.pi * s0 * shape(2 * np.pi * f)
    bands = np.array([psd[(f >= lo) & (f < lo + 1)].mean() / expected[(f >= lo) & (f < lo + 1)].mean()
                      for lo in range(1, 24)])
    assert np.all(np.abs(bands - 1) < 0.2), bands
    band = (f > 0.5) & (f < b - 0.5)
    assert abs(psd[band].sum() / expected[band].sum() - 1) < 0.03
    assert psd[f > 1.1 * b].max() < 1e-6 * expected.max()
    assert abs(np.sqrt(np.mean(y ** 2)) / a - 1) < 1e-4


def test_kanai_tajimi_envelope_and_its_rate():
    """y = e x with the Jennings-Housner-Tsai envelope (t/t1)^2, 1, exp(-(t - t2)/t_decay);
    x is the stationary process of the same seed; dy = e' x + e x'."""
    common = dict(kind=4, amplitude=0.2, bandwidth=15.0, record_length=40.0, seed=9, start_time=0.5)
    t1, ts, td = 2.0, 5.0, 3.0
    ex = Excitation(t_rise=t1, t_strong=ts, t_decay=td, **common)
    stationary = Excitation(t_rise=0.0, t_strong=1e9, **common)
    times = np.linspace(0.0, 20.0, 3001)
    y, dy = values(ex, times)
    x, dx = values(stationary, times)
    tau = times - 0.5
    e = np.where(tau < t1, (tau / t1) ** 2, np.where(tau <= t1 + ts, 1.0, np.exp(-(tau - t1 - ts) / td)))
    de = np.where(tau < t1, 2 * tau / t1 ** 2, np.where(tau <= t1 + ts, 0.0, -np.exp(-(tau - t1 - ts) / td) / td))
    e, de = np.where(tau < 0, 0.0, e), np.where(tau < 0, 0.0, de)
    assert np.max(np.abs(y - e * x)) < 1e-15 and np.max(np.abs(dy - (de * x + e * dx))) < 1e-13


def write_csv(folder, text, name="table.csv"):
    path = folder / name
    path.write_text(text)
    return str(path)


def test_table_interpolates_the_file(tmp_path):
    path = write_csv(tmp_path, "# ground record\ntime,value\n0.0,0.0\n0.5,0.002\n\n1.0,-0.001\n2.5,0.003\n")
    ex = Excitation(kind=5, file=path, start_time=1.0, offset=0.1)
    tt, vv = np.array([0.0, 0.5, 1.0, 2.5]), np.array([0.0, 0.002, -0.001, 0.003])
    y, dy = values(ex, TIMES)
    tau = TIMES - 1.0
    assert np.max(np.abs(y - np.where(tau < 0, 0.1, 0.1 + np.interp(tau, tt, vv)))) < 1e-15
    seg = np.clip(np.searchsorted(tt, tau, side="right") - 1, 0, 3)
    slopes = np.append(np.diff(vv) / np.diff(tt), 0.0)
    assert np.array_equal(dy, np.where((tau < 0) | (tau >= 2.5), 0.0, slopes[seg]))
    assert [ex.value(1.0 + t)[0] - 0.1 for t in tt] == pytest.approx(list(vv), abs=1e-17)


@pytest.mark.parametrize("text, line, words", [
    ("time,value\n0,1\n1,x\n", 3, "not a number"),
    ("0,1\n1,2,3\n", 2, "expected 2 columns"),
    ("0,1\n1,2\n1,3\n", 3, "is not after"),
    ("0,1\n2,nan\n", 2, "finite"),
    ("# only a comment\n\n", None, "no data rows"),
])
def test_bad_table_files_name_the_file_and_line(tmp_path, text, line, words):
    path = write_csv(tmp_path, text)
    with pytest.raises(ParameterError) as err:
        Excitation(kind=5, file=path)
    msg = str(err.value)
    assert path in msg and words in msg and (line is None or f"line {line}:" in msg)


def test_bad_parameters_are_all_named():
    with pytest.raises(ParameterError) as err:
        Excitation(kind=2, f_start=-1.0, f_stop=2.0, duration=0.0, sweep=3, start_time=math.nan)
    for part in ("f_start", "duration", "sweep", "start_time"):
        assert part in str(err.value)
    with pytest.raises(ParameterError, match="kind = 9 must be one of 1 \\(sine\\)"):
        Excitation(kind=9)
    with pytest.raises(ParameterError, match="spectral lines"):
        Excitation(kind=3, bandwidth=1000.0, record_length=1000.0)
    with pytest.raises(ParameterError, match="file = ''"):
        Excitation(kind=5)
    with pytest.raises(ParameterError, match="> 0 for a log sweep"):
        Excitation(kind=2, f_start=0.0, sweep=1)


KINDS = {
    "sine": dict(kind=1, amplitude=0.002, frequency=1.3, phase=0.5),
    "chirp-lin": dict(kind=2, f_start=0.2, f_stop=5.0, duration=3.0, start_time=0.2),
    "chirp-log": dict(kind=2, f_start=0.2, f_stop=5.0, duration=3.0, sweep=1),
    "noise": dict(kind=3, amplitude=0.001, bandwidth=10.0, record_length=20.0, seed=4),
    "ground": dict(kind=4, amplitude=0.5, bandwidth=10.0, record_length=20.0, seed=4, t_rise=0.5, t_strong=1.0, t_decay=0.5),
    "pulse": dict(kind=6, amplitude=0.003, duration=0.4, start_time=0.25, offset=-0.001),
}


@pytest.mark.parametrize("name", sorted(KINDS) + ["table"])
def test_dy_is_the_derivative_of_y(name, tmp_path):
    """Central differences of y (step 1e-6 s) at times away from the kinks of each kind."""
    params = dict(KINDS.get(name, {}))
    if name == "table":
        params = dict(kind=5, file=write_csv(tmp_path, "0,0\n0.3,0.001\n0.7,-0.002\n1.6,0.0005\n"))
    ex = Excitation(**params)
    rng = np.random.default_rng(8)
    times = rng.uniform(0.0, 4.0, 400)
    kinks = np.array([0.0, 0.2, 0.25, 0.3, 0.5, 0.65, 0.7, 1.5, 1.6, 3.0, 3.2])
    times = times[np.min(np.abs(times[:, None] - kinks[None, :]), axis=1) > 1e-4]
    d = 1e-6
    fd = np.array([(ex.value(t + d)[0] - ex.value(t - d)[0]) / (2 * d) for t in times])
    dy = values(ex, times)[1]
    assert np.max(np.abs(dy - fd)) < 1e-6 * np.max(np.abs(dy))


@pytest.mark.parametrize("name", sorted(KINDS) + ["table"])
def test_smoothness_names_every_corner(name, tmp_path):
    """``Excitation.smoothness``: on a grid of 0.1 ms over 4 s, every step where y or dy
    jumps (by more than five times what their rates allow: |dy| <= max|dy|, |dy'| <= rate
    max|dy| for a signal of angular frequency up to rate, Bernstein's inequality) spans one
    of the breaks it names."""
    params = dict(KINDS.get(name, {}))
    if name == "table":
        params = dict(kind=5, file=write_csv(tmp_path, "0,0\n0.3,0.001\n0.7,-0.002\n1.6,0.0005\n"), start_time=0.1)
    ex = Excitation(**params)
    rate, breaks = ex.smoothness()
    step = 1e-4
    t = np.arange(-0.5, 4.0, step)
    y, dy = values(ex, t)
    top = np.max(np.abs(dy))
    jumps = (np.abs(np.diff(y)) > 5 * top * step) | (np.abs(np.diff(dy)) > 5 * max(rate, 1.0) * top * step)
    assert jumps.any(), name                 # each starts with one: dy is 0 before the start time
    for i in np.flatnonzero(jumps):
        assert any(t[i] - 1e-9 <= b <= t[i + 1] + 1e-9 for b in breaks), (name, t[i], breaks)


def test_smoothness_of_each_kind():
    """The rates and corners of the module docstring's formulas: a sine's 2 pi f, a chirp's
    top frequency and end, a pulse's pi / T and end, the envelope's corners after the start
    time and the spectral process's top line k_N 2 pi / T0."""
    assert Excitation(kind=1, frequency=1.3, start_time=0.2).smoothness() == (2 * math.pi * 1.3, [0.2])
    assert Excitation(kind=2, f_start=7.0, f_stop=2.0, duration=3.0).smoothness() == (2 * math.pi * 7.0, [0.0, 3.0])
    assert Excitation(kind=6, duration=0.4, start_time=0.25).smoothness() == (math.pi / 0.4, [0.25, 0.25 + 0.4])
    rate, breaks = Excitation(kind=4, bandwidth=10.0, record_length=20.0, t_rise=0.5, t_strong=1.0, t_decay=0.5,
                              start_time=0.3).smoothness()
    assert breaks == [0.3, 0.3 + 0.5, 0.3 + 1.5]
    top_line = spectral.line_count(10.0, 20.0) * 2 * math.pi / 20.0
    assert rate == pytest.approx(top_line + max(2 / 0.5, 1 / 0.5))


@pytest.mark.parametrize("kind", [3, 4])
def test_same_seed_same_signal_whatever_the_step(kind):
    """Stepped with different step sizes, the values at every common end time are identical
    bit for bit; another seed gives another signal."""
    params = dict(kind=kind, amplitude=0.01, bandwidth=12.0, record_length=30.0, seed=21, t_rise=0.2)
    runs = {}
    for h in (1e-3, 4e-4, 2.5e-3):
        ex = Excitation(**params)
        out = {}
        for k in range(int(round(2.0 / h))):
            ex.step(k * h, h)
            out[k * h + h] = (ex.y, ex.dy)
        runs[h] = out
    common = set(runs[1e-3]) & set(runs[4e-4]) & set(runs[2.5e-3])
    assert len(common) > 100
    for t in common:
        assert runs[1e-3][t] == runs[4e-4][t] == runs[2.5e-3][t]
    other = Excitation(**dict(params, seed=22))
    assert all(other.value(t) != runs[1e-3][t] for t in list(common)[:50])


# ---------------------------------------------------------------- the FMU


def test_excitation_fmu_validates(fmu_paths):
    assert validate_fmu(str(fmu_paths["Excitation"])) == []
    md = read_model_description(str(fmu_paths["Excitation"]))
    types = {v.name: (v.type, v.causality, v.variability) for v in md.modelVariables}
    assert types["file"] == ("String", "parameter", "fixed")
    assert types["kind"] == ("Integer", "parameter", "fixed")
    assert types["y"] == ("Real", "output", "continuous") and types["dy"] == ("Real", "output", "continuous")


def fmu_end_times(time):
    """The end time the FMU computes: fmpy passes the previous point and the step to it."""
    return np.concatenate([[time[0]], time[:-1] + (time[1:] - time[:-1])])


@pytest.mark.parametrize("name", sorted(KINDS) + ["table"])
def test_fmu_gives_the_pure_model_values(fmu_paths, tmp_path, name):
    params = dict(KINDS.get(name, {}))
    if name == "table":
        params = dict(kind=5, file=write_csv(tmp_path, "t,x\n0,0\n0.3,0.001\n0.7,-0.002\n1.6,0.0005\n"), start_time=0.1)
    res = simulate_fmu(str(fmu_paths["Excitation"]), start_values=params, stop_time=3.0, output_interval=1e-3,
                       output=["y", "dy"])
    assert len(res) == 3001
    ex = Excitation(**params)
    y, dy = values(ex, fmu_end_times(res["time"]))
    assert np.array_equal(res["y"], y) and np.array_equal(res["dy"], dy)
    assert np.max(np.abs(res["y"])) > 0


def test_fmu_seed_identity_across_host_steps(fmu_paths):
    params = dict(kind=4, amplitude=0.5, bandwidth=10.0, record_length=20.0, seed=4, t_rise=0.5)
    runs = []
    for h in (1e-3, 2.5e-4, 2e-3):
        res = simulate_fmu(str(fmu_paths["Excitation"]), start_values=params, stop_time=2.0, output_interval=h,
                           output=["y", "dy"])
        runs.append({t: (y, dy) for t, y, dy in zip(fmu_end_times(res["time"]), res["y"], res["dy"])})
    common = set(runs[0]) & set(runs[1]) & set(runs[2])
    assert len(common) > 500
    assert all(runs[0][t] == runs[1][t] == runs[2][t] for t in common)


def test_fmu_bad_file_is_logged_with_file_and_line(fmu_paths, tmp_path, capsys):
    path = write_csv(tmp_path, "0,1\n1,2\n0.5,3\n")
    res = simulate_fmu(str(fmu_paths["Excitation"]), start_values=dict(kind=5, file=path), stop_time=1.0,
                       output_interval=0.1, debug_logging=True)
    text = capsys.readouterr().out
    assert "invalid parameters" in text and path in text and "line 3:" in text
    assert res["time"][-1] == 0.0                              # the first step failed: no step ran


class Slave:
    """One FMU instance driven directly through fmpy's FMU2Slave (always freed)."""

    def __init__(self, path, name, params=None):
        self.dir = tempfile.mkdtemp(prefix="pipo_exc_")
        extract(str(path), self.dir)
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for key, value in (params or {}).items():
            setter = self.fmu.setInteger if isinstance(value, int) else self.fmu.setReal
            setter([self.vr[key]], [value])
        self.fmu.exitInitializationMode()

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, **values):
        self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def close(self):
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


def test_excitation_fmu_drives_the_plant_ground(fmu_paths):
    """Excitation.y, dy -> Plant1DOF.xg, vg through the FMUs equals the pure models bit for bit,
    and equals the same motion given as the actuator's u, du."""
    params = dict(kind=4, amplitude=0.002, bandwidth=10.0, record_length=20.0, seed=3, t_rise=0.3, t_strong=1.0)
    h, n = 1e-3, 1500
    source, plant = Slave(fmu_paths["Excitation"], "ground", params), Slave(fmu_paths["Plant1DOF"], "plant")
    try:
        x_fmu = []
        for k in range(n):
            y, dy = source.get("y", "dy")
            plant.set(xg=y, vg=dy)
            plant.fmu.doStep(k * h, h)
            source.fmu.doStep(k * h, h)
            x_fmu.append(plant.get("x1")[0])
    finally:
        source.close()
        plant.close()
    ex = Excitation(**params)
    on_ground, on_actuator = (ShearChain(*plant_defaults(1)) for _ in range(2))    # the FMU's defaults
    x_model, x_actuator = [], []
    for k in range(n):
        on_ground.step(h, 0.0, 0.0, [0.0], ex.y, ex.dy)
        on_actuator.step(h, ex.y, ex.dy, [0.0])
        ex.step(k * h, h)
        x_model.append(on_ground.x[0])
        x_actuator.append(on_actuator.x[0])
    assert x_fmu == x_model == x_actuator
    assert max(map(abs, x_fmu)) > 1e-4

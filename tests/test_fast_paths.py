"""The FMUs' fast paths give the numbers of the plain code: the plant's compiled step, and
fmi2GetReal / fmi2SetReal answered from tables instead of pythonfmu's generic walk."""
from __future__ import annotations

import json
import math
import os
import random
import types

import pytest

from components.fmu.wrappers import plant_defaults
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from components.plant import ShearChain


@pytest.mark.parametrize("unit_masses", [True, False])
@pytest.mark.parametrize("n", [1, 2, 3, 10])
def test_compiled_step_is_the_plain_step_bit_for_bit(n, unit_masses):
    """ShearChain.compiled_step(h) against ShearChain.step on random inputs, step sizes and
    ground motion: every state and acceleration identical (the reference is the plain step
    itself, the arithmetic the stored bit-for-bit results were made with). Unit masses (the
    defaults) give acceleration entries of 1.0, which the compiled step does not multiply by."""
    m, k, c = plant_defaults(n)
    if not unit_masses:
        m = [0.7 + 0.45 * i for i in range(n)]
    plain = ShearChain(m, k, c, [0.01] * n, [0.02] * n)
    fast = ShearChain(m, k, c, [0.01] * n, [0.02] * n)
    rng = random.Random(n)
    state = list(fast.state)
    names = [f"p{j}" for j in range(3 * n + 4)], [f"r{j}" for j in range(3 * n)]
    bound = types.SimpleNamespace()
    for i in range(2000):
        h = rng.choice([1e-4, 1e-3, 1 / 700])
        u, du = rng.uniform(-1, 1), rng.uniform(-1, 1)
        d = [rng.uniform(-1, 1) for _ in range(n)]
        if i % 2:               # no force above the first floor: the branch without those terms
            d[1:] = [rng.choice([0.0, -0.0]) for _ in range(n - 1)]
        xg, vg = (0.0, 0.0) if i % 3 else (rng.uniform(-1e-2, 1e-2), rng.uniform(-1e-1, 1e-1))
        plain.step(h, u, du, d, xg, vg)
        args = [*state, u, du, *d, xg, vg]
        out = fast.compiled_step(h)(*args)
        for name, value in zip(names[0], args):        # the same step on an object's attributes
            setattr(bound, name, value)
        fast.compiled_step(h, (tuple(names[0]), tuple(names[1])))(bound)
        state = list(out[:2 * n])
        assert [x.hex() for x in out] == [x.hex() for x in plain.state + plain.acc], f"step {i}"   # -0.0 too
        assert [getattr(bound, r) for r in names[1]] == list(out)
    assert fast.compiled_step(1e-4) is fast.compiled_step(1e-4)      # compiled once per step size


def test_the_bound_step_is_the_attribute_step_and_hands_other_steps_on():
    """``compiled_step(h, attributes, (obj, other))``: a doStep-shaped function that, for a
    step of h, changes obj's attributes as the attribute form does and returns True; for
    another step size, or when the arithmetic raises, it returns ``other(t, dt)`` and
    leaves obj as it was."""
    n = 3
    m, k, c = plant_defaults(n)
    names = tuple(f"p{j}" for j in range(3 * n + 4)), tuple(f"r{j}" for j in range(3 * n))
    chain = ShearChain(m, k, c, [0.0] * n, [0.0] * n)
    one, two = types.SimpleNamespace(), types.SimpleNamespace()
    for j, name in enumerate(names[0]):
        setattr(one, name, 1e-3 * (j + 1))
        setattr(two, name, 1e-3 * (j + 1))
    passed = []
    bound = chain.compiled_step(1e-3, names, (two, lambda t, dt, *exc: passed.append((t, dt, *exc)) or "other"))
    chain.compiled_step(1e-3, names)(one)
    assert bound(0.5, 1e-3) is True and passed == []
    assert [getattr(two, r).hex() for r in names[1]] == [getattr(one, r).hex() for r in names[1]]
    before = dict(vars(two))
    assert bound(0.6, 2e-3) == "other" and passed == [(0.6, 2e-3)]
    two.p0 = "not a number"
    before["p0"] = "not a number"
    assert bound(0.7, 1e-3) == "other" and passed[-1][:2] == (0.7, 1e-3)
    assert isinstance(passed[-1][2], TypeError)
    assert vars(two) == before                       # nothing written by the step that raised
    with pytest.raises(ValueError, match="attributes"):
        chain.compiled_step(1e-3, None, (two, None))


def test_the_plant_fmu_steps_through_its_own_do_step_after_two_steps(fmu_paths, tmp_path):
    """The plant slave's doStep: the class's for a new step size, then its bound compiled
    step installed on the instance (replaced after two steps of another size, which go
    through the class's meanwhile); a failure and terminate put the class's back. The
    states are the model's, bit for bit, throughout."""
    from components.fmu.wrappers import make_slave_class, plant_spec
    slave = make_slave_class("Plant3DOF", plant_spec(3))(instance_name="p", resources=str(tmp_path))
    slave.x1_start = 0.01
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    model = ShearChain(*plant_defaults(3), [0.01, 0.0, 0.0], [0.0] * 3)
    installed = []
    for i, h in enumerate([1e-3, 1e-3, 1e-3, 1e-3, 5e-4, 5e-4, 5e-4, 1e-3, 1e-3]):
        slave.u, slave.du = 1e-4 * i, 1e-3
        assert slave.do_step(0.0, h) is True
        model.step(h, 1e-4 * i, 1e-3, [0.0] * 3)
        installed.append(slave.do_step)
        assert [slave.x1, slave.x2, slave.x3, slave.v1, slave.v2, slave.v3] == model.state
    own = [f is not slave.class_step for f in installed]
    assert own == [False] + [True] * 8
    first, second = installed[1], installed[5]
    assert installed[2] is installed[3] is installed[4] is first          # 5e-4's first step: through the class
    assert second is not first and installed[6] is installed[7] is second and installed[8] is first
    assert slave.do_step is first
    slave.v2 = None                                  # the next step raises inside the bound step
    assert slave.do_step(0.0, 1e-3) is False
    assert slave.failed and slave.do_step == slave.class_step
    assert "doStep failed" in slave.log_queue[-1].msg
    slave.terminate()
    assert slave.do_step == slave.class_step


def test_a_step_the_standard_forbids_fails_the_instance_with_its_reason(tmp_path):
    """FMI 2.0: doStep needs a communication step size > 0 and may not follow fmi2Terminate;
    a fixed parameter is set only before initialisation ends, an output never. Each is logged
    at error level and fails the instance (pythonfmu turns a raised exception into a corrupted
    host, so none is raised), and every later doStep fails."""
    from components.fmu.wrappers import make_slave_class, plant_spec
    cls = make_slave_class("Plant1DOF", plant_spec(1))

    def started():
        slave = cls(instance_name="p", resources=str(tmp_path))
        slave.setup_experiment(0.0)
        slave.exit_initialization_mode()
        return slave

    cases = {"step 0": lambda s: s.do_step(0.0, 0.0), "step NaN": lambda s: s.do_step(0.0, float("nan")),
             "step -1 ms": lambda s: s.do_step(0.0, -1e-3),
             "after terminate": lambda s: (s.terminate(), s.do_step(0.0, 1e-3)),
             "fixed m1": lambda s: s.set_real([0], [4.0]), "output x1": lambda s: s.set_real([10], [0.5]),
             "Integer of a Real": lambda s: s.get_integer([0]), "FMU state": lambda s: s._get_fmu_state(),
             "state from bytes": lambda s: s._set_fmu_state(s._fmu_state_from_bytes(b"not json")),
             "Integer 9999": lambda s: s.get_integer([9999])}
    reasons = {"step 0": "communication step size 0.0 s: it must be > 0", "step NaN": "step size nan s",
               "step -1 ms": "step size -0.001 s", "after terminate": "fmi2DoStep after fmi2Terminate",
               "fixed m1": "'m1' is a fixed parameter, set only before initialisation ends",
               "output x1": "'x1' is an output", "Integer of a Real": "fmi2GetInteger of value references [0]",
               "FMU state": "does not declare canGetAndSetFMUstate",
               "state from bytes": "fmi2SetFMUstate: this FMU does not declare canGetAndSetFMUstate",
               "Integer 9999": "value reference 9999 is not an Integer variable of this FMU"}
    for name, call in cases.items():
        slave = started()
        call(slave)
        assert slave.failed and reasons[name] in slave.log_queue[-1].msg, name
        assert slave.do_step(0.0, 1e-3) is False, name
    slave = cls(instance_name="p", resources=str(tmp_path))
    slave.set_real([0], [2.0])                   # a fixed parameter before initialisation: taken
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    slave.set_real([5], [1e-3])                  # an input (u), at any time
    assert not slave.failed and slave.m1 == 2.0 and slave.do_step(0.0, 1e-3) is True


class _Interrupting(float):
    """A float whose product raises KeyboardInterrupt (Ctrl-C inside the model's arithmetic)."""

    def __mul__(self, other):
        raise KeyboardInterrupt

    __rmul__ = __mul__


def test_an_interrupt_in_the_plants_own_do_step_is_raised_where_the_class_would(tmp_path):
    """Ctrl-C inside the bound compiled step: raised again from the class's do_step, so the
    orchestrator's guard, which wraps that method, holds it for the host (the step returns
    True); the state untouched and the instance not failed. Without the guard (a class
    made before it) the interrupt leaves do_step as it would from the class's own step."""
    from components.fmu.wrappers import make_slave_class, plant_spec
    from orchestrator.cosim import fmu_access
    fmu_access.install_pythonfmu_guard()
    slave = make_slave_class("Plant1DOF", plant_spec(1))(instance_name="p", resources=str(tmp_path))
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    slave.do_step(0.0, 1e-3)
    slave.do_step(1e-3, 1e-3)
    assert slave.do_step != slave.class_step
    slave.x1, before = _Interrupting(0.01), (slave.v1, slave.a1)
    assert slave.do_step(2e-3, 1e-3) is True
    assert fmu_access._PENDING_INTERRUPT[0] is True
    fmu_access._PENDING_INTERRUPT[0] = False
    assert (slave.v1, slave.a1) == before and not slave.failed
    unguarded = type(slave).do_step.__wrapped__          # the class's own method, as in another host
    with pytest.raises(KeyboardInterrupt):
        unguarded(slave, 2e-3, 1e-3, KeyboardInterrupt())


class _Fmu:
    """One instance through fmpy's own FMI 2 wrappers (another host than the orchestrator's
    call layer; fmpy prints what the FMU logs)."""

    def __init__(self, path, tmp):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(path), str(tmp)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="x",
                             fmiCallLogger=None)
        self.fmu.instantiate(loggingOn=True, callbacks=None)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()

    def start(self, **values):
        for name, v in values.items():
            self.fmu.setReal([self.vr[name]], [v])
        self.fmu.exitInitializationMode()
        return self

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, **values):
        self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def test_get_and_set_real_through_the_fmi_calls(fmu_paths, tmp_path):
    """The plant FMU reads back what was set, steps from its published state, and gives
    the same outputs as the model stepped directly."""
    fmu = _Fmu(fmu_paths["Plant1DOF"], tmp_path).start(x1_start=0.01)
    try:
        fmu.set(u=1e-3, du=2e-3, d1=0.5)
        assert fmu.get("u", "du", "d1") == [1e-3, 2e-3, 0.5]
        model = ShearChain(*plant_defaults(1), [0.01], [0.0])
        for i in range(5):
            fmu.fmu.doStep(i * 1e-4, 1e-4)
            model.step(1e-4, 1e-3, 2e-3, [0.5])
        assert fmu.get("x1", "v1", "a1") == model.state + model.acc
    finally:
        fmu.close()


def test_a_value_reference_of_another_type_fails_the_instance_without_raising(fmu_paths, tmp_path, capfd):
    """fmi2GetReal of the controller's Boolean ``enable``: an error logged and the next
    step refused (pythonfmu's own code would raise into its C++ side, which corrupts the
    host)."""
    fmu = _Fmu(fmu_paths["PIPOController"], tmp_path).start()
    try:
        assert fmu.fmu.getReal([fmu.vr["enable"]]) == [0.0]
        assert "not all are Real variables" in capfd.readouterr().out
        with pytest.raises(Exception, match="fmi2Discard|Discard|status"):
            fmu.fmu.doStep(0.0, 1e-3)
    finally:
        fmu.close()


def test_setting_a_tunable_gain_retunes_the_controller(fmu_paths, tmp_path):
    """g1 set through fmi2SetReal after initialisation changes the command (retune), as
    through pythonfmu's own setter before: with g1 = 0 the command is 0."""
    fmu = _Fmu(fmu_paths["PIPOController"], tmp_path).start()
    try:
        fmu.set(x=0.01)
        fmu.fmu.doStep(0.0, 1e-3)
        assert fmu.get("u_cmd")[0] != 0.0
        fmu.set(g1=0.0)
        fmu.fmu.doStep(1e-3, 1e-3)
        assert fmu.get("u_cmd") == [0.0]
    finally:
        fmu.close()


def test_exact_piece_is_the_closed_form():
    """reference.exact_piece on p' = a p + c against the closed form: a damped oscillator
    x'' + 2 z w x' + w^2 x = f under a constant force, from x = 0, x' = 0:
    x(t) = f/w^2 (1 - e^{-z w t} (cos wd t + z w / wd sin wd t)), wd = w sqrt(1 - z^2)."""
    import numpy as np
    from orchestrator.pipo.reference import exact_piece
    w, z, f = 20.1, 0.01, 3.0
    a = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    ts = np.arange(1, 10001) * 1e-3 + 0.25          # a first interval unlike the others
    ys, end = exact_piece(a, np.array([0.0, f]), np.zeros(2), 0.25, 10.5, ts)
    wd = w * np.sqrt(1 - z * z)

    def x(t):
        t = t - 0.25
        return f / w ** 2 * (1 - np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t)))
    assert np.max(np.abs(ys[0] - x(ts))) < 1e-12 * f / w ** 2 * 10
    assert abs(end[0] - x(10.5)) < 1e-12 * f / w ** 2 * 10


def test_varying_piece_is_the_closed_form():
    """reference.varying_piece (Gauss-Legendre collocation) against closed forms: a rotation
    at w whose decay rate a(t) = -0.5 + 0.3 sin 3t varies, p(t) = e^{int a} R(w (t - t0)) p0
    (the two parts commute); and y' = -y + cos t from y(0) = 2, y = (cos t + sin t) / 2 +
    1.5 e^{-t}."""
    import numpy as np
    from orchestrator.pipo.reference import varying_piece
    w, t0, t1 = 9.0, 0.3, 4.0
    ts = np.arange(1, 3700) * 1e-3 + t0 + 0.4e-3

    def matrix_at(t):
        a = -0.5 + 0.3 * np.sin(3 * t)
        return np.array([[a, w], [-w, a]])
    ys, end = varying_piece(matrix_at, lambda t: np.zeros(2), np.array([1.0, 0.5]), t0, t1, ts, w + 1.0)

    def want(t):
        grow = np.exp(-0.5 * (t - t0) - 0.1 * (np.cos(3 * t) - np.cos(3 * t0)))
        c, s = np.cos(w * (t - t0)), np.sin(w * (t - t0))
        return grow * np.array([c * 1.0 + s * 0.5, -s * 1.0 + c * 0.5])
    assert np.max(np.abs(ys - want(ts))) < 1e-12 and np.max(np.abs(end - want(t1))) < 1e-12
    ts = np.arange(1, 5000) * 1e-3
    ys, end = varying_piece(lambda t: np.array([[-1.0]]), lambda t: np.array([np.cos(t)]), np.array([2.0]),
                           0.0, 5.0, ts, 2.0)
    assert np.max(np.abs(ys[0] - ((np.cos(ts) + np.sin(ts)) / 2 + 1.5 * np.exp(-ts)))) < 1e-13


@pytest.mark.parametrize("name", ["sdof-experiment", "mdof-experiment"])
def test_reference_across_the_switch_on_ramp_is_scipys(fmu_dir, name, monkeypatch):
    """The reference of the experiments, whose controller switches on over a 0.3 s ramp
    (a time-varying loop, solved by collocation), against scipy's DOP853 at rtol 1e-12
    over the same pieces; no scipy.integrate is imported for it."""
    import subprocess
    import sys
    code = ("import sys, json, numpy as np\n"
            "from orchestrator.api import System, load_scenario\n"
            "from orchestrator.pipo.reference import simulate_reference\n"
            f"scn = load_scenario({name!r}, stop_time='2', analysis_start='1.5')\n"
            "system = System(scn, build=False)\n"
            "t = system.tb.seconds_of(system.record_ticks)\n"
            "ref = simulate_reference(system.scn, system.loaded, t)\n"
            "print(json.dumps(['scipy.integrate' in sys.modules, list(t), {k: list(v) for k, v in ref.items()}]))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    imported, t, got = json.loads(done.stdout)
    assert not imported
    import numpy as np
    import scipy.integrate
    from orchestrator.api import System, load_scenario
    from orchestrator.pipo import reference
    real = scipy.integrate.solve_ivp
    monkeypatch.setattr(scipy.integrate, "solve_ivp", lambda *a, **k: real(*a, **dict(k, rtol=1e-12, atol=1e-15)))
    monkeypatch.setattr(reference, "varying_piece", lambda *a, **k: None)
    with System(load_scenario(name, stop_time="2", analysis_start="1.5"), build=False) as system:
        want = reference.simulate_reference(system.scn, system.loaded, np.array(t))
    for key, values in want.items():
        assert np.max(np.abs(np.array(got[key]) - values)) <= 1e-10 * np.max(np.abs(values)), key


@pytest.mark.parametrize("argv", [["--help"], ["list"]])
def test_help_and_list_import_no_numpy_fmpy_or_matplotlib(argv):
    """`pipo-cosim --help` and `list` start without the heavy packages (their import time is
    what `bench` measures; this keeps the imports from coming back)."""
    import subprocess
    import sys
    # printed by an exit handler: the command ends its process itself (``cli._leave``)
    code = ("import atexit, sys, runpy; sys.argv = ['pipo-cosim'] + %r\n"
            "atexit.register(lambda: print(sorted(m for m in ('numpy', 'fmpy', 'scipy', 'matplotlib')"
            " if m in sys.modules)))\n"
            "runpy.run_module('orchestrator.cli', run_name='__main__')\n" % argv)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}      # stdout buffered, as usual
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert done.stdout.strip().splitlines()[-1] == "[]", done.stdout + done.stderr


@pytest.mark.parametrize("method", [1, 2])
def test_compiled_filter_bank_is_the_plain_loop_bit_for_bit(method):
    """PIPOController.sample with its compiled bank against the loop it replaced (written
    out here from the model's own discretisation), four filters, random samples."""
    from components.pipo import PIPOController, discretise
    omegas, gains, zf, period = [20.1, 8.0, 31.0, 0.0], [0.1, 0.05, 0.2, 0.0], 0.3, 1e-3
    ctrl = PIPOController(omegas, gains, zf, method)
    filters = [(i, discretise(w, g, zf, period, method)) for i, (w, g) in enumerate(zip(omegas, gains)) if g]
    q = [[0.0, 0.0] for _ in omegas]
    rng = random.Random(method)
    for k in range(2000):
        x = rng.uniform(-0.05, 0.05)
        ctrl.sample(k * period, period, x, True)
        u_sum = du_sum = 0.0
        for i, (phi, gamma, cd, dd) in filters:
            y = cd[0][0] * q[i][0] + cd[0][1] * q[i][1] + dd[0] * x
            dy = cd[1][0] * q[i][0] + cd[1][1] * q[i][1] + dd[1] * x
            q[i] = [phi[0][0] * q[i][0] + phi[0][1] * q[i][1] + gamma[0] * x,
                    phi[1][0] * q[i][0] + phi[1][1] * q[i][1] + gamma[1] * x]
            u_sum += y
            du_sum += dy
        assert (ctrl.u, ctrl.du, ctrl.q) == (u_sum, du_sum, q), f"sample {k}"


@pytest.mark.parametrize("params", [dict(kp=150.0, ki=40.0, kd=0.1, deadband=2e-3, v_max=0.05, stroke=0.004,
                                         internal_step=3e-5), {}])
def test_servo_step_is_the_plain_step_bit_for_bit(params):
    """Servo.step (a function written out per step size, parameters as constants) against
    the plain sub-step loop built from Servo.speed_command, through the dead band,
    saturation and stroke (and with the defaults: no dead band, one sub-step of 1e-4 s)."""
    import math
    from components.servo import Servo
    fast, plain = Servo(**params), Servo(**params)
    rng = random.Random(7)
    for k in range(3000):
        h = rng.choice([1e-4, 1e-3, 1 / 700])
        u_cmd, du_cmd = rng.uniform(-6e-3, 6e-3), rng.uniform(-0.1, 0.1)
        fast.step(h, u_cmd, du_cmd)
        n = max(1, int(math.ceil(h / plain.internal_step - 1e-9)))
        dt = h / n
        decay = math.exp(-dt / plain.tau_v)
        for _ in range(n):
            v_cmd = plain.speed_command(u_cmd, du_cmd)
            e = u_cmd - plain.u
            if v_cmd != 0.0 and abs(v_cmd) < plain.v_max:
                plain.integral += e * dt
            v_new = v_cmd + (plain.du - v_cmd) * decay
            u_new = plain.u + 0.5 * (plain.du + v_new) * dt
            if abs(u_new) >= plain.stroke:
                u_new, v_new = math.copysign(plain.stroke, u_new), 0.0
            plain.u, plain.du, plain.v_cmd = u_new, v_new, v_cmd
        assert (fast.u, fast.du, fast.integral, fast.v_cmd) == (plain.u, plain.du, plain.integral, plain.v_cmd), k


def test_run_records_where_its_time_went(fmu_dir, tmp_path, capsys):
    """summary.json's "timing": every phase of cosim.timing.PHASES and the total, the loop
    phase covering the stepping loop (wall_time_s), the phases adding up to at most the
    total; the last printed line says the same."""
    import json
    from orchestrator.cli import main
    from orchestrator.cosim.timing import PHASES
    assert main(["run", "sdof-paper", "--stop-time", "0.3", "--out", str(tmp_path / "o")]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    timing = s["timing"]
    assert set(timing) >= {f"{p}_s" for p in PHASES} | {"total_s"}
    assert timing["loop_s"] >= s["wall_time_s"] > 0
    assert all(timing[f"{p}_s"] > 0 for p in ("setup", "loop", "reference", "analysis", "theory", "files", "plot"))
    assert sum(timing[f"{p}_s"] for p in PHASES) <= timing["total_s"]
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith(f"time           {timing['total_s']:.2f} s in all")


def test_a_host_can_wrap_the_models_own_do_step(tmp_path):
    """``wrap_own_step`` (a class attribute): what the class installs as the instance's
    doStep passes through it, so a host timing the FMU's Python (the bench's clock) sees
    the own steps as well as the class's."""
    from components.fmu.wrappers import make_slave_class, plant_spec
    cls = make_slave_class("Plant1DOF", plant_spec(1))
    counted = []

    def wrap(own):
        def counting(*args):
            counted.append(args)
            return own(*args)
        return counting
    cls.wrap_own_step = staticmethod(wrap)
    slave = cls(instance_name="p", resources=str(tmp_path))
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    for k in range(5):
        assert slave.do_step(k * 1e-3, 1e-3) is True
    assert counted == [(k * 1e-3, 1e-3) for k in range(2, 5)]       # the first two through the class


def test_a_measurement_that_is_not_finite_is_refused_and_the_command_held(tmp_path):
    """One NaN sample of x made u_cmd and du_cmd NaN for good, with every status OK (the
    filters hold it; min/max saturation does not bound NaN): in another host a bad sensor
    sample sent NaN commands for the rest of the run. The sample is refused with a warning
    (once for a run of them), the command held, and the next finite sample goes on from the
    state as it was. (Failing the step instead hid a diverging plant's 'diverged' behind the
    controller's refusal, under Gauss-Seidel.)"""
    from components.fmu.wrappers import controller_spec, make_slave_class
    cls = make_slave_class("PIPOController", controller_spec())
    for bad in (float("nan"), float("inf")):
        slave, twin = (cls(instance_name=n, resources=str(tmp_path)) for n in ("c", "twin"))
        for s in (slave, twin):
            s.setup_experiment(0.0)
            s.exit_initialization_mode()
            s.x = 1e-3
            assert s.do_step(0.0, 1e-3) is True
        held = slave.u_cmd
        slave.x = bad
        logged = len(slave.log_queue)
        assert slave.do_step(1e-3, 1e-3) is True and slave.do_step(2e-3, 1e-3) is True and not slave.failed
        assert (slave.u_cmd, slave.du_cmd) == (held, 0.0)         # held still: its rate 0
        said = [m.msg for m in slave.log_queue[logged:]]
        assert len(said) == 1 and f"the measured x = {bad!r} m is not finite: the sample is refused" in said[0]
        slave.x = twin.x = 2e-3           # the state as the twin's, which never saw the bad samples
        assert slave.do_step(3e-3, 1e-3) is True and twin.do_step(1e-3, 1e-3) is True
        assert (slave.u_cmd, slave.du_cmd) == (twin.u_cmd, twin.du_cmd)
        slave.x, slave.enable = bad, False          # switched off while refusing: off
        assert slave.do_step(4e-3, 1e-3) is True and (slave.u_cmd, slave.du_cmd) == (0.0, 0.0)


def test_initialization_mode_reads_the_outputs_they_start_at(tmp_path):
    """FMI 2.0 lets a host read its calculated outputs (the initial unknowns) in
    Initialization Mode: they read 0 there (x1_start = 0.01 gave x1 = 0), so a master that
    passes initial values on before leaving it fed the controller x = 0. And the plant's
    first a1 ignored its inputs: u = x1_start leaves spring k1 unstretched, a1 = 0, where it
    read -k1 x1_start / m1 (paper eq. 1: m1 a1 = -k1 (x1 - xg - u) - c1 (v1 - vg - du))."""
    from components.fmu.wrappers import make_slave_class, plant_spec
    cls = make_slave_class("Plant1DOF", plant_spec(1))
    names = [v.name for v in plant_spec(1).variables]
    vr = {n: names.index(n) for n in names}
    slave = cls(instance_name="p", resources=str(tmp_path))
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.set_real([vr["x1_start"]], [0.01])
    x1, a1 = slave.get_real([vr["x1"], vr["a1"]])
    assert x1 == 0.01 and a1 == pytest.approx(-slave.k1 * 0.01 / slave.m1, rel=1e-12)
    slave.set_real([vr["u"], vr["xg"]], [0.004, 0.006])            # the spring's base where x1 is
    assert slave.get_real([vr["a1"]]) == [0.0]
    assert slave.model is None and not slave.failed               # nothing kept: a fixed parameter still settable
    slave.set_real([vr["m1"]], [2.0])
    slave.exit_initialization_mode()
    assert slave.get_real([vr["x1"], vr["a1"]]) == [0.01, 0.0]
    assert slave.get_real == slave.class_get_real

"""Model classes against analytical solutions and scipy, without building an FMU."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from components import linalg
from components.errors import ParameterError
from components.pipo import TUSTIN, ZOH, PIPOController, discretise, filter_state_space, smooth_ramp
from components.plant import ShearChain, chain_matrices
from components.servo import Servo

WN, ZETA = 20.1, 0.01  # the paper's SDOF case (Fig. 5-6)


def test_expm_matches_scipy():
    rng = np.random.default_rng(1)
    for scale in (0.01, 1.0, 30.0):
        a = rng.normal(size=(6, 6)) * scale
        ours = np.array(linalg.expm(a.tolist()))
        assert np.allclose(ours, scipy.linalg.expm(a), rtol=1e-12, atol=1e-12 * np.abs(ours).max())


def sdof_free(t, x0, v0, wn=WN, zeta=ZETA):
    """Analytical free vibration of m x'' + c x' + k x = 0 (underdamped)."""
    wd = wn * math.sqrt(1 - zeta ** 2)
    s = zeta * wn
    return np.exp(-s * t) * (x0 * np.cos(wd * t) + (v0 + s * x0) / wd * np.sin(wd * t))


@pytest.mark.parametrize("h", [1e-4, 1e-3, 1e-2])
def test_sdof_free_vibration_is_exact(h):
    plant = ShearChain([1.0], [WN ** 2], [2 * ZETA * WN], [0.01], [1.0])
    n = int(round(2.0 / h))
    xs = []
    for _ in range(n):
        plant.step(h, 0.0, 0.0, [0.0])
        xs.append(plant.x[0])
    t = h * np.arange(1, n + 1)
    expected = sdof_free(t, 0.01, 1.0)
    assert np.max(np.abs(np.array(xs) - expected)) / np.max(np.abs(expected)) < 1e-9


def test_linear_input_hold_is_exact_against_lsim():
    """u(t) = 0.01 sin-free ramp: under the stated hold (u extrapolated with slope du) a
    ramp input is reproduced exactly; reference: scipy.signal.lsim of eq. (1)."""
    m, k, c = 1.0, WN ** 2, 2 * ZETA * WN
    plant = ShearChain([m], [k], [c])
    h, slope = 0.01, 0.02
    for i in range(200):
        plant.step(h, slope * i * h, slope, [0.5])
    t = np.linspace(0, 2.0, 2001)
    sys_u = scipy.signal.lti([c, k], [m, c, k])
    sys_d = scipy.signal.lti([1.0], [m, c, k])
    x = scipy.signal.lsim(sys_u, slope * t, t)[1][-1] + scipy.signal.lsim(sys_d, 0.5 * np.ones_like(t), t)[1][-1]
    assert plant.x[0] == pytest.approx(x, rel=1e-8)


@pytest.mark.parametrize("n", [2, 3, 10])
def test_chain_natural_frequencies_match_eigh(n):
    rng = np.random.default_rng(n)
    m, k = rng.uniform(0.5, 2.0, n), rng.uniform(50, 200, n)
    plant = ShearChain(m, k, [0.0] * n)
    lam = np.linalg.eigvals(np.array(plant.a))
    ours = np.sort(np.abs(lam.imag))[::2]
    mass, stiff, _ = chain_matrices(m, k, [0.0] * n)
    expected = np.sqrt(scipy.linalg.eigh(np.array(stiff), np.array(mass), eigvals_only=True))
    assert np.allclose(ours, np.sort(expected), rtol=1e-10)


def test_chain_rejects_bad_parameters_all_at_once():
    with pytest.raises(ParameterError) as err:
        ShearChain([1.0, -1.0], [-5.0, 1.0], [0.1, float("nan")])
    text = str(err.value)
    assert "m2" in text and "k1" in text and "c2" in text


def eq5(s, w, g, zf):
    return g * (2 * zf * w * s + w * w) / (s * s + 2 * zf * w * s + w * w)


def discrete_response(phi, gamma, cd, dd, z, row=0):
    a, b = np.array(phi), np.array(gamma).reshape(2, 1)
    c, d = np.array(cd)[row], np.array(dd)[row]
    return c @ np.linalg.solve(z * np.eye(2) - a, b)[:, 0] + d


def test_continuous_filter_matches_eq5():
    w, g, zf = 20.1, 0.1, 0.3
    a, b, c, d = (np.array(x, float) for x in filter_state_space(w, g, zf))
    for omega in (1.0, 10.0, 20.1, 60.0):
        s = 1j * omega
        h = np.array(c)[0] @ np.linalg.solve(s * np.eye(2) - a, b)[:, 0]
        hdu = np.array(c)[1] @ np.linalg.solve(s * np.eye(2) - a, b)[:, 0] + d[1]
        assert h == pytest.approx(eq5(s, w, g, zf), rel=1e-12)
        assert hdu == pytest.approx(s * eq5(s, w, g, zf), rel=1e-12)   # du is the filter's own rate


@pytest.mark.parametrize("T", [1e-3, 1e-2])
def test_tustin_prewarped_is_exact_at_target(T):
    w, g, zf = 20.1, 0.1, 0.3
    disc = discretise(w, g, zf, T, TUSTIN)
    assert discrete_response(*disc, np.exp(1j * w * T)) == pytest.approx(eq5(1j * w, w, g, zf), rel=1e-10)


def test_zoh_matches_scipy_cont2discrete():
    w, g, zf, T = 20.1, 0.1, 0.3, 1e-3
    disc = discretise(w, g, zf, T, ZOH)
    num, den, _ = scipy.signal.cont2discrete(([2 * g * zf * w, g * w * w], [1, 2 * zf * w, w * w]), T, "zoh")
    for omega in (1.0, 20.1, 300.0):
        z = np.exp(1j * omega * T)
        assert discrete_response(*disc, z) == pytest.approx(np.polyval(num[0], z) / np.polyval(den, z), rel=1e-9)


def test_zoh_controller_equals_continuous_filter_at_samples():
    """Staircase input: the ZOH controller's u and du equal the continuous filter's
    (scipy.signal.lsim with interp=False) at every sample."""
    w, g, zf, T = 20.1, 0.1, 0.3, 1e-3
    ctrl = PIPOController([w, 0, 0, 0], [g, 0, 0, 0], zf, ZOH)
    t = T * np.arange(300)
    x = 0.01 * np.sin(15.0 * t) + 0.002
    us, dus = [], []
    for tk, xk in zip(t, x):
        ctrl.sample(tk, T, xk, True)
        us.append(ctrl.u)
        dus.append(ctrl.du)
    u_ref = scipy.signal.lsim(([2 * g * zf * w, g * w * w], [1, 2 * zf * w, w * w]), x, t, interp=False)[1]
    assert np.allclose(us, u_ref, atol=1e-12)
    # du at sample k (right after it) = C_du q[k] + D_du x[k]; compare with finite differences of u
    du_fd = (u_ref[2:] - u_ref[:-2]) / (2 * T)
    assert np.max(np.abs(np.array(dus[1:-1]) - du_fd)) < 0.05 * np.max(np.abs(du_fd))


def test_ramp_enable_saturation_and_moving_average():
    ctrl = PIPOController([20.1, 0, 0, 0], [0.5, 0, 0, 0], 0.3, TUSTIN, ma_window=4, ramp_time=0.1, u_limit=0.002)
    T = 1e-3
    ctrl.sample(0.0, T, 0.01, False)
    assert ctrl.u == 0.0 and ctrl.du == 0.0
    outs = []
    for k in range(1, 400):
        ctrl.sample(k * T, T, 0.01, True)
        outs.append(ctrl.u)
    assert outs[0] == 0.0                       # ramp starts from zero at the rising edge
    assert max(abs(u) for u in outs) == pytest.approx(0.002)  # saturated at u_limit
    assert smooth_ramp(0.0) == (0.0, 0.0) and smooth_ramp(1.0) == (1.0, 0.0)
    ma = PIPOController([20.1, 0, 0, 0], [0.1, 0, 0, 0], 0.3, ma_window=4)
    vals = [ma._average(x) for x in (0.0, 4.0, 4.0, 4.0, 4.0)]
    assert vals == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_controller_rejects_bad_parameters():
    with pytest.raises(ParameterError) as err:
        PIPOController([20.1, -1, 0, 0], [0.1, 0.2, 0, 0], zeta_f=0.0, ma_window=0, u_limit=-1)
    text = str(err.value)
    for name in ("zeta_f", "ma_window", "u_limit", "omega2"):
        assert name in text


def test_servo_dead_band_gives_no_motion():
    servo = Servo(kp=100.0, deadband=0.01)     # 1e-4 m error -> 0.01 m/s command: inside the band
    for _ in range(100):
        servo.step(1e-3, 0.9e-4, 0.0)
    assert servo.u == 0.0 and servo.du == 0.0
    servo.step(1e-3, 2e-4, 0.0)                # outside the band: it moves
    assert servo.u > 0.0


def test_servo_step_response_matches_second_order():
    """No feed-forward, no saturation: tau u'' + u' = kp (r - u); analytic step response."""
    kp, tau = 50.0, 0.005
    servo = Servo(kp=kp, kff=0.0, tau_v=tau, v_max=100.0, internal_step=1e-6)
    r = 0.01
    h = 1e-3
    t, u = [], []
    for k in range(1, 201):
        servo.step(h, r, 0.0)
        t.append(k * h)
        u.append(servo.u)
    resp = scipy.signal.step(([kp], [tau, 1.0, kp]), T=np.array([0.0] + t))[1][1:] * r
    assert np.max(np.abs(np.array(u) - resp)) < 1e-3 * r


def test_servo_stroke_and_speed_limits():
    servo = Servo(kp=1000.0, v_max=0.05, stroke=0.02)
    for _ in range(2000):
        servo.step(1e-3, 1.0, 0.0)
        assert abs(servo.du) <= 0.05 + 1e-12
    assert servo.u == pytest.approx(0.02)


# ---------------------------------------------------------------- ground motion under the actuator

def _motion(t):
    """A smooth test motion (m) and its rate (m/s)."""
    return 0.01 * math.sin(7.0 * t) + 0.003 * math.cos(23.0 * t), 0.07 * math.cos(7.0 * t) - 0.069 * math.sin(23.0 * t)


@pytest.mark.parametrize("n", [1, 3])
def test_ground_motion_acts_like_the_same_actuator_motion(n):
    """Only the base position xg + u enters (plant module docstring): a ground motion equal
    to an actuator motion gives the same response bit for bit; split between the two, the
    same response to rounding."""
    m, k, c = [1.0] * n, [100.0 + 10 * i for i in range(n)], [0.1 + 0.05 * i for i in range(n)]
    by_u, by_ground, split = (ShearChain(m, k, c, [0.001] * n, [0.0] * n) for _ in range(3))
    h = 1e-3
    for i in range(1500):
        w, dw = _motion(i * h)
        d = [0.2 * math.sin(3.0 * i * h)] + [0.0] * (n - 1)
        by_u.step(h, w, dw, d)
        by_ground.step(h, 0.0, 0.0, d, w, dw)
        split.step(h, 0.25 * w, 0.25 * dw, d, w - 0.25 * w, dw - 0.25 * dw)
        assert by_ground.state == by_u.state and by_ground.acc == by_u.acc
    assert np.allclose(split.state, by_u.state, rtol=1e-11, atol=1e-14)


def test_zero_ground_motion_takes_the_path_without_it():
    a, b = ShearChain([1.0], [WN ** 2], [2 * ZETA * WN], [0.01], [0.3]), ShearChain([1.0], [WN ** 2], [2 * ZETA * WN], [0.01], [0.3])
    for i in range(300):
        a.step(1e-3, 1e-4 * i, 0.1, [0.5])
        b.step(1e-3, 1e-4 * i, 0.1, [0.5], 0.0, -0.0)
        assert a.state == b.state and a.acc == b.acc


@pytest.mark.parametrize("ratio", [0.5, 1.0, 2.0])
def test_sdof_ground_sine_steady_state_is_the_transmissibility(ratio):
    """Uncontrolled SDOF (u = 0) on a sine ground motion xg = X sin(w t): after the transient
    x1 = |G| X sin(w t + arg G), G(s) = (c s + k) / (m s^2 + c s + k) (base excitation).

    zeta = 0.05: the transient (rate zeta wn = 1 /s) is below 2e-8 after 18 s. The ground is
    sampled with its exact rate vg; under the plant's hold vg is held over a step, which
    lags the damper force by h/2: a relative error of about (w h / 2) |c w| / |c s + k|
    (4e-4 at w = 2 wn, h = 1e-4; it is first order in h, measured 4e-3 at h = 1e-3)."""
    m, zeta = 1.0, 0.05
    k, c = m * WN ** 2, 2.0 * zeta * WN * m
    w, amp, h = ratio * WN, 0.002, 1e-4
    plant = ShearChain([m], [k], [c])
    n = int(round(22.0 / h))
    t = h * np.arange(1, n + 1)
    x = np.empty(n)
    for i in range(n):
        ti = i * h
        plant.step(h, 0.0, 0.0, [0.0], amp * math.sin(w * ti), amp * w * math.cos(w * ti))
        x[i] = plant.x[0]
    last = t > 18.0
    basis = np.column_stack([np.sin(w * t[last]), np.cos(w * t[last])])
    (a_sin, a_cos), *_ = np.linalg.lstsq(basis, x[last], rcond=None)
    s = 1j * w
    g = (c * s + k) / (m * s * s + c * s + k)
    measured = complex(a_sin, a_cos) / amp     # X |G| sin(w t + phi) = X |G| (cos phi sin + sin phi cos)
    assert abs(abs(measured) / abs(g) - 1.0) < 1e-3
    assert abs(measured - g) < 1e-3 * abs(g)


def test_parameters_that_would_exhaust_the_host_are_refused():
    """An internal step of 1e-13 s is 1e10 sub-steps in a 1 ms step (hours of one doStep);
    a moving average of 2**31 - 1 samples a 17 GB list: each refused with its bound."""
    from components.servo import MAX_SUBSTEPS, Servo
    servo = Servo(internal_step=1e-13)
    with pytest.raises(ParameterError) as err:
        servo.step(1e-3, 0.0, 0.0)
    assert "internal_step = 1e-13 s makes 10000000000 sub-steps" in str(err.value)
    Servo(internal_step=1e-3 / MAX_SUBSTEPS).step(1e-3, 0.0, 0.0)          # at the bound: taken
    with pytest.raises(ParameterError) as err:
        PIPOController([20.1], [0.1], ma_window=2 ** 31 - 1)
    assert "ma_window = 2147483647 samples must be an integer from 1 to 1000000" in str(err.value)

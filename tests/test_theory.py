"""Stability analysis, linear loop model, modal fit and "mode:N" targets (paper eq. 8-9, 23-24)."""
from __future__ import annotations

import math
import warnings

from pathlib import Path

import numpy as np
import pytest

from components.servo import Servo
from orchestrator.pipo.analysis import log_decrement, modal_fit, sine_amplitude
from orchestrator.pipo.linear import LoopModel
from orchestrator.pipo.reference import ClosedLoop
from orchestrator.pipo.stability import (chain_natural_frequencies, closed_loop_matrix, is_stable, modal_table,
                                    routh_hurwitz, sdof_gain_bounds, sdof_polynomial)
from orchestrator.pipo.theory import analyze_model, sdof_characteristic

WN, ZETA, ZF = 20.1, 0.01, 0.3          # the paper's SDOF case (Sec. 2, Fig. 5)
SDOF = ([1.0], [WN ** 2], [2 * ZETA * WN])
MDOF = ([1.0] * 3, [100.0] * 3, [0.1] * 3)   # the paper's Sec. 5 example


@pytest.mark.parametrize("g", np.concatenate([np.linspace(-0.05, 0.05, 41), np.linspace(0.95, 1.05, 41)]))
def test_routh_hurwitz_agrees_with_the_eigenvalues(g):
    rh = routh_hurwitz(sdof_polynomial(WN, ZETA, ZF, g))
    assert rh.stable == is_stable(closed_loop_matrix(*SDOF, [WN], [g], ZF))
    lo, hi = sdof_gain_bounds(ZETA, ZF)
    if abs(g - lo) > 1e-9 and abs(g - hi) > 1e-9:
        assert rh.stable == (lo < g < hi)
    if 0.0 < g < 1.0:                       # eq. (9) is sufficient
        assert rh.stable


def test_gain_bounds_are_where_the_roots_cross():
    # the exact lower bound from the Routh array: the s^1 row vanishes there, a pair of
    # roots sits on the imaginary axis (analytical: the determinant of eq. 8 at g_min)
    lo, _ = sdof_gain_bounds(ZETA, ZF)
    assert lo == pytest.approx(-4 * ZETA * ZF / (1 - 4 * ZETA * ZF))
    roots = np.roots(sdof_polynomial(WN, ZETA, ZF, lo))
    assert np.min(np.abs(roots.real)) < 1e-8 * WN
    assert sdof_gain_bounds(0.0, ZF) == (0.0, 1.0)          # undamped plant: exactly eq. (9)


def test_closed_loop_polynomial_is_eq8():
    ac = closed_loop_matrix(*SDOF, [WN], [0.1], ZF)
    np.testing.assert_allclose(np.poly(ac), sdof_polynomial(WN, ZETA, ZF, 0.1), rtol=1e-10)
    np.testing.assert_allclose(sdof_characteristic(1.0, WN ** 2, 2 * ZETA * WN, WN, 0.1, ZF),
                               sdof_polynomial(WN, ZETA, ZF, 0.1), rtol=1e-12)


def test_sdof_modal_damping_matches_the_roots_of_eq8():
    roots = np.roots(sdof_polynomial(WN, ZETA, ZF, 0.1))
    upper = sorted((r for r in roots if r.imag > 0), key=abs)
    modes = modal_table(closed_loop_matrix(*SDOF, [WN], [0.1], ZF))
    assert len(modes) == 2
    for md, r in zip(modes, upper):
        assert md.damping_ratio == pytest.approx(-r.real / abs(r), rel=1e-9)
        assert md.frequency_hz == pytest.approx(abs(r) / (2 * math.pi), rel=1e-9)


def test_three_realisations_of_ac_agree():
    w = chain_natural_frequencies(MDOF[0], MDOF[1])
    paper = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(*MDOF, w[:2], [0.1, 0.1], ZF)))
    model = np.sort_complex(np.linalg.eigvals(LoopModel(*MDOF, list(w[:2]), [0.1, 0.1], ZF).state_matrix()))
    ref = np.sort_complex(np.linalg.eigvals(ClosedLoop(*MDOF, list(w[:2]), [0.1, 0.1], ZF).ac))
    np.testing.assert_allclose(model, paper, atol=1e-10)
    np.testing.assert_allclose(ref, paper, atol=1e-10)


def test_uniform_chain_frequencies():
    # analytical: fixed-free uniform chain, w_j = 2 sqrt(k/m) sin((2j - 1) pi / (2 (2n + 1)))
    n = 3
    w = chain_natural_frequencies(*MDOF[:2])
    exact = [2 * 10.0 * math.sin((2 * j - 1) * math.pi / (2 * (2 * n + 1))) for j in range(1, n + 1)]
    np.testing.assert_allclose(w, exact, rtol=1e-12)


def test_mdof_targeted_modes_gain_damping():
    w = chain_natural_frequencies(*MDOF[:2])
    rep = analyze_model(LoopModel(*MDOF, list(w[:2]), [0.1, 0.1], ZF))
    assert rep["stable"]
    m1, m2, m3 = rep["chain_modes"]
    assert m1["targeted"] and m2["targeted"] and not m3["targeted"]
    assert m1["gain_factor"] >= 10.0       # the ten-fold
    # mode 2 gains 7.5x with the paper's g2 = 0.1: x1 sees it less (its least-damped
    # closed-loop pole 0.047; see the closing note of issue 4)
    assert m2["gain_factor"] >= 7.0
    assert m3["closed_loop_damping"] > m3["open_loop_damping"]


def test_sdof_closed_loop_response_is_eq7():
    lm = LoopModel(*SDOF, [WN], [0.1], ZF)
    w = np.array([5.0, 18.0, 20.1, 23.0, 60.0])
    s = 1j * w
    exact = WN ** 2 * (s ** 2 + 2 * ZF * WN * s + WN ** 2) / np.polyval(sdof_polynomial(WN, ZETA, ZF, 0.1), s)
    np.testing.assert_allclose(lm.closed_loop_response(w) * WN ** 2, exact, rtol=1e-10)
    # positive feedback: 1 - L vanishes at the closed-loop poles
    poles = np.roots(sdof_polynomial(WN, ZETA, ZF, 0.1))
    p = poles[0]
    l_at_p = (0.1 * (2 * ZF * WN * p + WN ** 2) / (p ** 2 + 2 * ZF * WN * p + WN ** 2)
              * (2 * ZETA * WN * p + WN ** 2) / (p ** 2 + 2 * ZETA * WN * p + WN ** 2))
    assert abs(1 - l_at_p) < 1e-8


def test_sampled_controller_at_the_target_and_the_moving_average():
    lm = LoopModel(*SDOF, [WN], [0.1], ZF, period=1e-3)
    # Tustin pre-warped at wn: exact there (components/pipo.py)
    assert lm.sampled_controller_response([WN])[0] == pytest.approx(lm.controller_response([WN])[0], rel=1e-9)
    ma = LoopModel(*SDOF, [WN], [0.1], ZF, period=1e-3, ma_window=5)
    ratio = ma.sampled_controller_response([WN])[0] / lm.sampled_controller_response([WN])[0]
    assert np.angle(ratio) == pytest.approx(-WN * 4 * 1e-3 / 2, rel=1e-9)   # linear phase, (N-1) T / 2
    delayed = LoopModel(*SDOF, [WN], [0.1], ZF, period=1e-3, loop_delay=0.45e-3)
    cost = np.angle(delayed.loop_response([WN], sampled=True)[0] / delayed.loop_response([WN])[0])
    assert cost == pytest.approx(-WN * 0.45e-3, rel=1e-9)


def test_linear_servo_matches_the_servo_model():
    """u/u_cmd of the linearised servo against the Servo model driven by a sine (5 Hz)."""
    params = dict(kp=100.0, ki=1000.0, kd=0.2, kff=0.0, tau_v=0.002)
    lm = LoopModel(*SDOF, [WN], [0.1], ZF, actuator=params)
    w = 2 * math.pi * 5.0
    expected = lm.actuator_response([w])[0]
    servo = Servo(**params, deadband=0.0, v_max=100.0, stroke=10.0, internal_step=1e-5)
    h = 1e-4
    t = np.arange(0, 4.0, h)
    u = np.empty_like(t)
    for i, ti in enumerate(t):
        servo.step(h, 1e-3 * math.sin(w * ti), 1e-3 * w * math.cos(w * ti))
        u[i] = servo.u
    tt = t + h
    tail = tt > 2.0
    basis = np.column_stack([np.sin(w * tt[tail]), np.cos(w * tt[tail])])
    a, b = np.linalg.lstsq(basis, u[tail], rcond=None)[0]
    measured = complex(a, b) / 1e-3        # u = Re(G e^{jwt}) for a sine input: a + jb = G
    assert abs(measured) == pytest.approx(abs(expected), rel=0.01)
    assert np.angle(measured) == pytest.approx(np.angle(expected), abs=0.01)


def test_modal_fit_recovers_two_modes():
    t = np.arange(0, 20, 1e-3)
    z1, f1, z2, f2 = 0.05, 1.0, 0.02, 3.0
    x = (0.7 * np.exp(-z1 * 2 * np.pi * f1 * t) * np.cos(2 * np.pi * f1 * math.sqrt(1 - z1 ** 2) * t + 0.3)
         + 0.3 * np.exp(-z2 * 2 * np.pi * f2 * t) * np.sin(2 * np.pi * f2 * math.sqrt(1 - z2 ** 2) * t))
    fit = modal_fit(t, x)
    osc = sorted((m for m in fit["modes"] if m["oscillating"]), key=lambda m: m["frequency_hz"])
    assert len(osc) == 2 and fit["residual"] < 1e-8
    assert osc[0]["damping_ratio"] == pytest.approx(z1, rel=1e-6)
    assert osc[1]["damping_ratio"] == pytest.approx(z2, rel=1e-6)
    assert osc[0]["frequency_hz"] == pytest.approx(f1, rel=1e-6)
    # the decrement of the same two-mode response is neither mode's damping
    zd = log_decrement(t, x)["damping_ratio"]
    assert abs(zd - z1) > 0.005 and abs(zd - z2) > 0.005


def test_modal_fit_of_a_fast_growing_response_neither_overflows_nor_hangs():
    # a growing mode over many samples: z^k of its pole is far beyond the largest double;
    # the fit of x = e^(sigma t) cos(w t) still gives sigma (analytical: -zeta*wn = sigma)
    t = np.arange(0, 3, 1e-4)
    sigma, wd = 300.0, 2 * np.pi * 5.0
    with np.errstate(over="ignore"):
        x = np.exp(sigma * (t - t[-1])) * np.cos(wd * t)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = modal_fit(t, x)
    mode = max((m for m in fit["modes"] if m["oscillating"]), key=lambda m: abs(m["damping_ratio"]))
    wn = math.hypot(sigma, wd)
    assert mode["damping_ratio"] == pytest.approx(-sigma / wn, rel=1e-6)
    assert fit["residual"] < 1e-6


def test_non_finite_responses_are_refused_before_lapack():
    t = np.linspace(0, 2, 2001)
    x = np.sin(2 * np.pi * 3 * t) * np.exp(-t)
    x[1500] = np.inf
    assert log_decrement(t, x)["damping_ratio"] is None
    x[1500] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        sine_amplitude(t, x, 3.0)
    fit = modal_fit(t, x)
    assert fit["modes"] == [] and "not finite" in fit["method"]


def test_the_fits_median_and_normal_numbers():
    """``analysis.median`` is ``np.median`` (odd and even counts); ``lowrank.gaussian`` is
    reproducible from its seed, differs between seeds and has the normal law's moments
    (mean 0, variance 1, 0.27 % beyond 3 sigma) over 200 000 numbers."""
    import numpy as np
    from orchestrator.pipo import analysis, lowrank
    rng = np.random.default_rng(1)
    for n in (1, 2, 7, 10, 1001):
        x = rng.standard_normal(n)
        assert analysis.median(x) == float(np.median(x))
    g = lowrank.gaussian((400, 500), seed=3)
    assert g.shape == (400, 500) and np.array_equal(g, lowrank.gaussian((400, 500), seed=3))
    other = lowrank.gaussian((400, 500), seed=4).ravel()
    flat = g.ravel()
    for shift in (0, 1, 2):                      # another seed: not the same stream, nor shifted
        assert abs(np.corrcoef(flat[shift:], other[:len(other) - shift])[0, 1]) < 0.01
        assert abs(np.corrcoef(other[shift:], flat[:len(flat) - shift])[0, 1]) < 0.01
    assert abs(g.mean()) < 0.01 and abs(g.var() - 1.0) < 0.01
    assert abs(np.mean(np.abs(g) > 3.0) - 0.0027) < 0.0006


def test_modal_fit_of_real_poles_one_of_them_negative():
    """All poles real, one negative (a sign flip every sample, as a sampled loop at its
    Nyquist frequency): eigvals gives a real array, whose log of the negative pole the fit
    takes in complex; x[k] = 0.5 0.99^k + 0.3 (-0.97)^k is recovered (misfit below 1e-9)."""
    import numpy as np
    from orchestrator.pipo.analysis import modal_fit
    k = np.arange(600)
    x = 0.5 * 0.99 ** k + 0.3 * (-0.97) ** k
    fit = modal_fit(k * 1e-3, x)
    assert "not finite" not in fit["method"] and fit["residual"] < 1e-9
    assert sorted(round(m["amplitude"], 9) for m in fit["modes"]) == [0.3, 0.5]


def test_small_problems_hold_every_blas_to_one_thread_and_scan_the_libraries_once():
    """``summary.small_problems``: inside, every loaded BLAS (numpy's, and scipy's once
    scipy.linalg has loaded it) runs on one thread; after, the thread counts are back; the
    loaded libraries are scanned once per set of BLAS libraries, not on every block. In a
    new process with two BLAS threads (the test session has scipy loaded already)."""
    import os
    import subprocess
    import sys
    import textwrap
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one usable core: OpenBLAS runs one thread whatever it is asked")
    code = textwrap.dedent("""
        import numpy
        from threadpoolctl import threadpool_info
        from orchestrator.pipo import summary
        def blas():
            return sorted((i["filepath"], i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas")
        before = blas()
        with summary.small_problems():
            inside = blas()
        with summary.small_problems():
            pass
        print(len(summary._CONTROLLERS), all(n > 1 for _, n in before), all(n == 1 for _, n in inside),
              blas() == before)
        import scipy.linalg
        grew = len(blas()) > len(before)
        before = blas()
        with summary.small_problems():
            inside = blas()
        print(len(summary._CONTROLLERS) == 1 + grew, len(inside) == len(before),
              all(n == 1 for _, n in inside), blas() == before)
    """)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["1", "True", "True", "True", "True", "True", "True", "True"]


@pytest.mark.parametrize("floors", [1, 3, 10])
def test_the_plants_response_from_its_second_order_form_is_the_state_space_ones(floors):
    """``LoopModel.plant_at`` solves (s^2 M + s C + K) x = (k1 + c1 s) u e1 (eq. 11-12); the
    first-order system (sI - A) z = B [1, s] of the same chain (``plant``) gives the same
    x_i/u to 1e-12 on and off the imaginary axis, across the blocks it is solved in."""
    from orchestrator.pipo.linear import solve_at
    rng = np.random.default_rng(floors)
    m, k, c = rng.uniform(0.5, 2.0, floors), rng.uniform(50.0, 200.0, floors), rng.uniform(0.05, 2.0, floors)
    model = LoopModel(list(m), list(k), list(c), [10.0], [0.1], 0.3)
    s = np.concatenate([1j * np.geomspace(0.1, 300.0, 250), rng.uniform(-5, 5, 50) + 1j * rng.uniform(0, 60, 50)])
    a, b, _ = model.plant()
    first_order = solve_at(s, a, b[:, 0][None, :] + s[:, None] * b[:, 1][None, :])[:, :floors].T
    got = model.plant_at(s, block_bytes=16 * floors * floors * 7)          # blocks of 7 frequencies
    assert np.array_equal(got, model.plant_at(s))                           # the blocks change nothing
    assert got.shape == (floors, len(s))
    assert np.allclose(got, first_order, rtol=1e-12, atol=1e-14 * np.abs(first_order).max())
    grid = s[:60].reshape(3, 20)                                             # any shape, as _narrow asks
    assert np.array_equal(model.plant_at(grid), got[:, :60].reshape(floors, 3, 20))
    assert model.plant_at(np.zeros(0, complex)).shape == (floors, 0)


def test_a_frequency_at_an_exact_pole_is_refused_for_one_floor_as_for_several():
    """At a pole of the chain (s = 0 with a floor held by no spring) ``plant_at`` raises
    numpy's LinAlgError for one floor as LAPACK does for several, so that the callers'
    ``except`` turns it into an error entry rather than infinities in summary.json."""
    from numpy.linalg import LinAlgError
    for m, k, c in (([1.0], [0.0], [0.0]), ([1.0, 1.0], [4.0, 0.0], [0.1, 0.0])):
        with pytest.raises(LinAlgError):
            LoopModel(m, k, c, [10.0], [0.1], 0.3).plant_at(np.array([0.0, 1j]))


def test_the_hankel_products_are_the_dense_products_and_the_fit_is_the_dense_fits():
    """``lowrank.Hankel``'s FFT products are the dense matrix's to rounding (relative to the
    largest entry, numpy's products the reference), at every shape the FFT length has to
    cover; ``leading_singular`` on it gives the singular values and vectors of the dense
    range finder, which ``Dense`` still runs, to rounding; the test matrix comes from a
    per-shape cache that cannot be written to."""
    from orchestrator.pipo import lowrank
    t = np.arange(3001) * 1e-3
    y = np.exp(-0.4 * t) * np.cos(20.1 * t) + 0.3 * np.exp(-1.1 * t) * np.sin(61.0 * t + 0.2)
    rng = np.random.default_rng(5)
    for rows, cols in ((2001, 1001), (7, 5), (1000, 501), (4, 1), (5, 4), (1000, 537)):   # the last two: L = rows + cols - 1
        h = lowrank.Hankel(y, rows, cols)
        dense = np.lib.stride_tricks.sliding_window_view(y, cols)[:rows]
        assert h.length >= rows + cols - 1 and np.array_equal(h.dense(), dense)
        for x, ours, theirs in ((rng.standard_normal((cols, 3)), h.times, dense.__matmul__),
                                (rng.standard_normal((rows, 3)), h.t_times, dense.T.__matmul__)):
            want = theirs(x)
            assert np.max(np.abs(ours(x) - want)) < 1e-13 * np.max(np.abs(want))
    with pytest.raises(ValueError, match="needs 3001 samples"):
        lowrank.Hankel(y[:3000], 2001, 1001)
    pencil = len(y) // 3
    h = lowrank.Hankel(y, len(y) - pencil, pencil + 1)
    k = 2 * 8 + 16
    for _ in range(2):                        # the second call takes the cached test matrix
        sing, vh = lowrank.leading_singular(h, k)
        sing_d, vh_d = lowrank.leading_singular(lowrank.Dense(h.dense()), k)
        assert np.max(np.abs(sing - sing_d)) < 1e-13 * sing_d[0]
        for ours, theirs in zip(vh[:4], vh_d[:4]):      # the 2 modes' 4 vectors, each up to its sign
            assert min(np.max(np.abs(ours - theirs)), np.max(np.abs(ours + theirs))) < 1e-10
    cached = lowrank._test_matrix(pencil + 1, k, 0)
    assert not cached.flags.writeable and np.array_equal(cached, lowrank.gaussian((pencil + 1, k), 0))


def test_fast_length_is_the_least_product_of_twos_and_threes_at_or_above():
    """``lowrank.fast_length`` against the sorted list of 2^a 3^b."""
    from orchestrator.pipo.lowrank import fast_length
    smooth = sorted(2 ** a * 3 ** b for a in range(14) for b in range(9))
    for n in range(1, 5000):
        assert fast_length(n) == next(m for m in smooth if m >= n)


def test_the_loop_at_one_point_is_the_array_calls_and_a_far_newton_start_is_no_root():
    """``plant_first_at`` (Python's complex arithmetic for one floor, the array call for
    more) gives ``plant_at``'s x1/u to rounding at points around the chain's poles; Newton's
    method on the delayed loop's determinant from a start far out, where e^{-s tau}
    overflows, ends unconverged rather than raising, and from a pole of the plant (a free
    mass: s = 0), where ``1 - L e^{-s tau}`` has none to offer, it converges to a root."""
    from orchestrator.pipo import delay
    for m, k, c in (([1.0], [404.01], [0.402]), ([1.0, 1.0, 1.0], [100.0] * 3, [0.1] * 3)):
        model = LoopModel(m, k, c, [20.1], [0.1], 0.3)
        poles = np.linalg.eigvals(model.state_matrix(False)[:2 * len(m), :2 * len(m)])
        for s in list(poles * 1.001) + [0.3 + 2j, -5.0 + 0.0j]:
            want = complex(model.plant_at(np.array([s]))[0, 0])
            assert abs(model.plant_first_at(complex(s)) - want) <= 1e-12 * abs(want)
        far, converged = delay.det_newton(model, [complex(-800.0, 3.0)], 1.0)
        assert not converged[0]
    sdof = LoopModel([1.0], [0.0], [0.0], [20.1], [0.1], 0.3)      # free mass: a pole of the plant at s = 0
    (root,), (converged,) = delay.det_newton(sdof, [0j], 0.01)
    a0, b = delay.cut_loop(sdof)
    t = root * np.eye(len(b)) - a0 - np.outer(b, np.eye(len(b))[0]) * np.exp(-root * 0.01)
    assert converged and np.linalg.svd(t, compute_uv=False)[-1] < 1e-9 * np.linalg.norm(t)


def test_the_plant_and_servo_closed_forms_match_the_solves():
    """x1/u by the continued fraction against the chain's solve (eq. 11-12), an upper floor
    at its own antiresonance included (x1 = 0 there: the solve's value); the servo's ratio
    of polynomials against its blocks' solve, with and without the integrator."""
    from orchestrator.pipo.linear import LoopModel, solve_at
    s = 1j * np.geomspace(0.1, 1e4, 40) + np.linspace(-5.0, 0.0, 40)
    for n in (1, 2, 3, 7):
        m = LoopModel([1.0 + 0.1 * i for i in range(n)], [400.0 - 20 * i for i in range(n)],
                      [0.4 + 0.05 * i for i in range(n)], [20.0], [0.1])
        assert np.allclose(m.plant_first_many(s), m.plant_at(s)[0], rtol=1e-12, atol=0)
    undamped_top = LoopModel([1.0, 1.0], [400.0, 100.0], [0.4, 0.0], [10.0], [0.1])
    assert undamped_top.plant_first_many(np.array([10j]))[0] == 0
    for ki in (0.0, 800.0):
        m = LoopModel([1.0], [400.0], [0.4], [20.0], [0.1], actuator=dict(kp=150.0, ki=ki, kd=0.3, kff=1.0,
                                                                          tau_v=2e-3))
        aa, ba, ca, da = m.actuator_blocks()
        solved = solve_at(s, aa, ba[None, :, 0] + s[:, None] * ba[None, :, 1]) @ ca[0] + da[0, 0]
        assert np.allclose(m.actuator_at(s), solved, rtol=1e-11, atol=0)


def test_the_decrement_of_a_growing_response_says_it_grows():
    """x = e^(0.05 t) sin(2 pi t): every peak is above 1 % of the largest, the last; the
    decrement is undefined (fewer than three peaks from the largest on), and its sentence
    says why: the response grows (it read "only 1 positive peak above 1 % of the largest",
    which looked like a missing oscillation)."""
    t = np.arange(0.0, 10.0, 1e-3)
    res = log_decrement(t, np.exp(0.05 * t) * np.sin(2 * np.pi * t))
    assert res["damping_ratio"] is None
    assert res["method"].startswith("logarithmic decrement: none, the response grows: its 10 positive peaks rise")


def test_a_delay_on_the_actuators_u_cmd_alone_is_in_the_sampled_model(fmu_dir):
    """A delay on controller -> actuator.u_cmd, with du_cmd undelayed: the ideal actuator's
    u is its u_cmd, so the plant's u is 50 ms late and its du is not. The stamp probe passed
    on the newest of the actuator's input stamps (du_cmd's), and the sampled model took the
    loop as undelayed (0.1105, where the co-simulation decays at 0.0669); at 120 ms it read
    STABLE a loop that grows. Reference: the co-simulation's modal fit (20 s, free decay)."""
    from orchestrator.api import load_scenario, simulate
    s = simulate(load_scenario("sdof-paper", delays={"actuator.u_cmd": 0.05}, stop_time=20)).summary
    verdict = s["theory"]["verdict"]
    assert verdict["model"] == "sampled" and "arrival latency 50 ms at u, 0 ms at du" in verdict["reason"]
    assert verdict["least_damping"] == pytest.approx(s["modal_fit"]["dominant_damping"], abs=1e-5)
    late = simulate(load_scenario("sdof-paper", delays={"actuator.u_cmd": 0.12}, stop_time=5)).summary
    assert late["theory"]["verdict"]["stable"] is False and late["stable"] is False
    # the servo's u and du are both its own motion, driven by u_cmd: no skew between them is said
    from orchestrator.api import System
    from orchestrator.pipo.summary import theory_of
    with System(load_scenario("sdof-servo", delays={"actuator.u_cmd": 0.03})) as system:
        reason = theory_of(system)["verdict"]["reason"]
    assert "ideal actuator only" in reason and "arrive" not in reason


def test_a_filter_targets_only_the_chain_mode_nearest_it():
    """A 10-floor chain (m_i = 1 kg, k from 2000 to 1100 N/m): modes 4 and 5 at 6.12 and 7.61
    Hz (eq. 11-12), 24 % apart. Filters on modes 1-4 counted mode 5 as targeted too (within
    25 % of the filter on mode 4), and the targeted least damping (tune's objective) was
    mode 5's. Each filter targets the one chain mode nearest it."""
    from types import SimpleNamespace
    from orchestrator.pipo.stability import chain_natural_frequencies
    from orchestrator.pipo.verdict import targeted_chain_modes
    m, k = [1.0] * 10, list(np.linspace(2000.0, 1100.0, 10))
    w = chain_natural_frequencies(m, k)
    assert w[4] <= 1.25 * w[3]          # the case: mode 5 within 25 % of mode 4
    assert targeted_chain_modes(SimpleNamespace(m=m, k=k, modes=[(w[j], 0.3) for j in range(4)])) == {0, 1, 2, 3}
    assert targeted_chain_modes(SimpleNamespace(m=m, k=k, modes=[(1.02 * w[4], 0.3)])) == {4}
    assert targeted_chain_modes(SimpleNamespace(m=m, k=k, modes=[(0.5 * w[0], 0.3)])) == set()


def test_an_actuator_du_cmd_left_unconnected_is_du_not_fed(fmu_dir, tmp_path):
    """sdof-paper without its controller.du_cmd -> actuator.du_cmd connection: the ideal
    actuator's du is its du_cmd's start value, 0, throughout. The stamp probe gave du the
    stamps of u_cmd, and the 'exact' sampled model fed du (0.1105, 0.1986 where the
    co-simulation decays at 0.1139, 0.1958). Reference: the co-simulation's modal fit."""
    from orchestrator.api import load_scenario, simulate
    from orchestrator.pipo.builtin import scenario_source
    text = Path(scenario_source("sdof-paper")).read_text()
    cut = '[[connections]]\nfrom = "controller.du_cmd"\nto = "actuator.du_cmd"\n'
    assert cut in text
    (tmp_path / "nodu.toml").write_text(text.replace(cut, ""))
    s = simulate(load_scenario(str(tmp_path / "nodu.toml"), stop_time=20)).summary
    verdict = s["theory"]["verdict"]
    assert verdict["model"] == "sampled" and "du not fed by the loop" in verdict["reason"]
    fitted = sorted(m["damping_ratio"] for m in s["modal_fit"]["modes"] if m["share"] > 0.05)
    theory = sorted(m["damping_ratio"] for m in verdict["modes"])
    assert fitted == pytest.approx(theory, abs=2e-4)

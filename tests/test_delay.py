"""Continuous loop with a transport delay: delay margin and roots, against the co-simulation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator import load_scenario, simulate
from orchestrator.pipo.delay import _loop_at, delay_margin, delayed_roots, gain_crossings
from orchestrator.pipo.linear import LoopModel

WN, ZETA, ZF, G = 20.1, 0.01, 0.3, 0.1     # the paper's SDOF case (Sec. 2)
MODEL = LoopModel([1.0], [WN ** 2], [2 * ZETA * WN], [WN], [G], ZF)


def test_delay_margin_is_where_a_root_crosses():
    dm = delay_margin(MODEL)
    tau = dm["tau"]
    assert 0 < tau < math.inf
    # at the crossing frequency the delayed loop closes exactly: L(j w) e^{-j w tau} = 1
    wc = dm["omega"]
    assert abs(_loop_at(MODEL, 1j * wc) * np.exp(-1j * wc * tau) - 1) < 1e-9
    below = delayed_roots(MODEL, 0.99 * tau)
    above = delayed_roots(MODEL, 1.01 * tau)
    assert np.all(below.real < 0) and np.any(above.real > 0)


def test_delayed_roots_start_at_eq8_and_solve_the_delayed_equation():
    roots0 = delayed_roots(MODEL, 0.0)
    poly = [1, 2 * (ZETA + ZF) * WN, 2 * (1 + 2 * (1 - G) * ZETA * ZF) * WN ** 2,
            2 * (1 - G) * (ZETA + ZF) * WN ** 3, (1 - G) * WN ** 4]          # eq. (8)
    for r in roots0:
        assert abs(np.polyval(poly, r)) < 1e-6 * abs(np.polyval(poly, 0))
    for r in delayed_roots(MODEL, 0.01):
        assert abs(1 - _loop_at(MODEL, r) * np.exp(-r * 0.01)) < 1e-9


def test_gain_crossings_are_the_roots_of_the_loops_magnitude_equation():
    """|L(j w)| = 1 for one floor and the ideal actuator: L = H P with P = (c s + k) / (m s^2
    + c s + k) (eq. 1) and H = g (2 zf wn s + wn^2) / (s^2 + 2 zf wn s + wn^2) (eq. 5), so
    the crossings are the positive w with N(j w) N(-j w) = D(j w) D(-j w), the roots of a
    polynomial (numpy's roots); the narrowed crossings agree to 1e-12 and alternate in sense."""
    num = np.polymul([G * 2 * ZF * WN, G * WN ** 2], [2 * ZETA * WN, WN ** 2])
    den = np.polymul([1.0, 2 * ZF * WN, WN ** 2], [1.0, 2 * ZETA * WN, WN ** 2])
    mirror = lambda p: p * (-1.0) ** np.arange(len(p) - 1, -1, -1)          # p(-s)
    f = np.polysub(np.polymul(den, mirror(den)), np.polymul(num, mirror(num)))
    roots = np.roots(f)
    expected = sorted(r.imag for r in roots if abs(r.real) < 1e-9 * abs(r) and r.imag > 0)
    found = gain_crossings(MODEL)
    assert len(expected) == 2 and [d for _, d in found] == [1, -1]
    assert np.allclose([w for w, _ in found], expected, rtol=1e-12, atol=0)


def test_every_gain_crossing_of_a_chain_is_where_the_loop_magnitude_is_one():
    """The paper's 3-DOF chain (Sec. 5) with filters on its first two modes, the servo's
    linear model in the loop: each narrowed crossing has |L(j w)| = 1 to 1e-12, with |L| on
    either side of 1 a hair away as its sense says, and there are as many as a grid ten
    times finer finds; a frequency range given upside down finds none there."""
    from orchestrator.pipo.stability import chain_natural_frequencies
    m, k, c = [1.0] * 3, [100.0] * 3, [0.1] * 3
    w1, w2 = chain_natural_frequencies(m, k)[:2]
    model = LoopModel(m, k, c, [w1, w2], [0.1, 0.1], 0.3, actuator={})
    found = gain_crossings(model)
    fine = np.geomspace(1e-3 * w2, 50 * w2, 200000)
    assert len(found) == np.count_nonzero(np.diff(np.abs(model.loop_response(fine)) > 1.0)) >= 2
    for wc, sense in found:
        assert abs(abs(_loop_at(model, 1j * wc)) - 1.0) < 1e-12
        below, above = (abs(_loop_at(model, 1j * wc * f)) for f in (1 - 1e-9, 1 + 1e-9))
        assert (above > 1.0 > below) if sense > 0 else (below > 1.0 > above)
    assert gain_crossings(MODEL, w_max=1e-4 * WN) == []


def test_no_gain_crossing_means_no_margin():
    weak = LoopModel([1.0], [WN ** 2], [2 * 0.5 * WN], [WN], [0.1], ZF)      # |L| < 1 everywhere
    assert delay_margin(weak)["tau"] == math.inf


def _least_damping(res):
    modes = [m for m in res.summary["modal_fit"]["modes"] if m["share"] >= 0.05]
    return min(m["damping_ratio"] for m in modes)


def test_cosimulated_damping_follows_the_delay_theory(fmu_dir):
    """Every instance at 0.1 ms (loop delay 0 under Gauss-Seidel), 10 ms of latency on the
    measurement: the fitted least-damped mode against the continuation root (within 2 %)."""
    tau = 0.01
    res = simulate(load_scenario("sdof-paper", steps={"controller": 1e-4}, delays={"controller.x": tau}))
    assert res.summary["loop_delay_s"] == pytest.approx(tau, rel=1e-9)
    roots = delayed_roots(MODEL, tau)
    theory = min(-r.real / abs(r) for r in roots)
    assert _least_damping(res) == pytest.approx(theory, rel=0.02)
    # and clearly not the undelayed figure: latency moved the damping (0.109 -> 0.143)
    assert abs(theory - min(-r.real / abs(r) for r in delayed_roots(MODEL, 0.0))) > 0.02


def test_cosimulation_turns_unstable_at_the_delay_margin(fmu_dir):
    """Stable at 0.8 of the predicted margin, unstable at 1.2 (the band the test allows)."""
    tau = delay_margin(MODEL)["tau"]
    runs = {}
    for f in (0.8, 1.2):
        scn = load_scenario("sdof-paper", steps={"controller": 1e-4}, stop_time=20,
                            delays={"controller.x": round(f * tau, 4)})
        runs[f] = simulate(scn).summary
    assert runs[0.8]["stable"] and not runs[1.2]["stable"]

"""Continuous loop with a transport delay: delay margin and roots, against the co-simulation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator import load_scenario, simulate
from orchestrator.pipo.delay import (SPECTRAL_REACH, _loop_at, _same, cut_loop, delay_margin, delayed_roots,
                                     gain_crossings, roots_at, spectrum, unstable_roots)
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


# a 6-floor chain, two filters and the servo, at 39.5 ms: one of its chain modes is nearly
# cancelled in L (|1 - L| = 4e-8 at its closed-loop root, against 1e-14 for the others)
CHAIN_6 = LoopModel([1.1411, 1.913, 0.679, 1.916, 0.5686, 1.9074], [199.85, 377.189, 51.392, 251.274, 354.993, 332.746],
                    [0.8161, 0.1958, 0.4311, 0.633, 0.0773, 0.8439], [12.8374, 23.8692], [0.0823, 0.2023], 0.3,
                    {"kp": 111.113548, "tau_v": 0.004431})
SERVO_3 = LoopModel([1.0] * 3, [100.0] * 3, [0.1] * 3, [5.66, 15.9], [0.1, 0.1], ZF, {"kp": 150.0, "tau_v": 0.005})


def _starts(model):
    eig = np.linalg.eigvals(model.state_matrix(True))
    return eig[eig.imag >= 0]


def _is_root(model, s, tau):
    """det(s I - A0 - b e_1^T e^{-s tau}) = 0 (``cut_loop``): its least singular value is
    rounding beside the matrix's other singular values."""
    a0, b = cut_loop(model)
    t = s * np.eye(len(b)) - a0 - np.outer(b, np.eye(len(b))[0]) * np.exp(-s * tau)
    sv = np.linalg.svd(t, compute_uv=False)
    return sv[-1] <= 1e-9 * sv[-2]


def test_a_nearly_cancelled_mode_keeps_its_root_and_every_branch_its_own():
    """A chain mode that x1 barely sees sits beside a pole of L at every delay. Newton's
    method on ``1 - L e^{-s tau}``, steep there, once stepped from it onto a neighbour's
    branch at 29 ms (two branches then ended on one root, and the mode went unlisted); on
    the determinant it stays. Every branch ends on its own root of the Chebyshev collocation
    of the loop's generator (``spectrum``), an independent computation."""
    tau, starts = 0.03952, _starts(CHAIN_6)
    followed, others, notes = roots_at(CHAIN_6, starts, tau)
    found = list(spectrum(CHAIN_6, tau, SPECTRAL_REACH * max(abs(starts))))
    ends = [[j for j, t in enumerate(found) if _same(complex(s.real, abs(s.imag)), t)] for s in followed]
    assert all(len(e) == 1 for e in ends) and len({e[0] for e in ends}) == len(ends)
    assert not notes["refollowed"] and all(_is_root(CHAIN_6, s, tau) for s in list(followed) + list(others))
    cancelled = int(np.argmin([abs(s - (-0.93 + 37.455j)) for s in starts]))
    assert abs(1 - _loop_at(CHAIN_6, complex(starts[cancelled]))) > 1e-9        # seen, barely
    assert abs(followed[cancelled] - starts[cancelled]) < 1e-3


@pytest.mark.parametrize("model", [MODEL, SERVO_3], ids=["sdof", "3 floors, servo"])
def test_the_spectrum_has_the_exact_count_of_unstable_roots_at_every_delay(model):
    """The roots of the collocation, refined, in the right half plane (a complex one with
    its conjugate) are as many as the exact count of K. L. Cooke and P. van den Driessche's
    crossing directions (``unstable_roots``), below the delay margin, past it, and for the
    paper's SDOF case at four times it, where the loop is stable again; each is a root."""
    margin = delay_margin(model)["tau"]
    for frac in (0.3, 0.9, 1.1, 2.0) + ((4.0,) if model is MODEL else ()):
        tau = frac * margin
        found = spectrum(model, tau, SPECTRAL_REACH * max(abs(_starts(model))))
        assert sum(1 if s.imag == 0 else 2 for s in found if s.real > 0) == unstable_roots(model, tau), frac
        assert all(_is_root(model, s, tau) for s in found)


def test_the_delays_own_roots_that_come_near_are_listed_apart_and_count():
    """Past twice its delay margin the paper's SDOF loop has, besides its own two roots, a
    root of the delay's within reach (they come in from the far left as tau grows): the
    delayed verdict lists it apart, and it counts for the verdict and its least damping."""
    from orchestrator.pipo.verdict import damping_of, delayed_verdict
    tau = 2.0 * delay_margin(MODEL)["tau"]
    followed, others, _ = roots_at(MODEL, _starts(MODEL), tau)
    assert len(followed) == 2 and len(others) == 1 and _is_root(MODEL, others[0], tau)
    verdict = delayed_verdict(MODEL, tau, "test")
    assert [complex(s) for s in verdict.extra_roots] == [complex(others[0])]
    assert verdict.to_dict()["other_roots"] == 1 and not verdict.stable
    # a gain of 0.01 at a 2 s delay: stable, its own roots damped 0.14 and more, while the
    # delay's crowd round the 20 rad/s resonance 2 pi / tau apart, one of them at 0.003
    quiet = LoopModel([1.0], [WN ** 2], [2 * ZETA * WN], [WN], [0.01], ZF)
    v = delayed_verdict(quiet, 2.0, "test")
    own = min(damping_of(s) for s, _ in v.roots)
    apart = min(damping_of(s) for s in v.extra_roots)
    assert v.stable and unstable_roots(quiet, 2.0) == 0
    assert apart < 0.1 * own and v.least_damping == apart


def test_two_real_roots_that_meet_go_on_as_a_complex_pair():
    """One floor and the servo at 65.8 ms: the servo's fast real root from -157.7 meets a
    real root of the delay's (come from the far left) near 52 ms, and the two go on as the
    pair -143.2 +- 50.4j (a sign scan of det T along the real axis shows them meet). Newton's
    method from a real start stays real: each step now starts a little above the axis, so
    the branch follows the pair rather than jumping to a far real root (it went to -388)."""
    model = LoopModel([1.0757622647993597], [127.20300817650221], [0.32803668184585216], [10.340555377997651],
                      [0.0936958376335514], 0.3, {"kp": 60.06756923368571, "tau_v": 0.003926129573088193})
    starts = _starts(model)
    followed, others, notes = roots_at(model, starts, 0.06582)
    fast = int(np.argmin(starts.real))
    assert abs(followed[fast] - (-143.194 + 50.446j)) < 1e-3 and _is_root(model, followed[fast], 0.06582)
    assert not notes["refollowed"] and not notes["ambiguous"]


def test_branches_on_a_pair_and_on_its_conjugate_are_two_roots():
    """``_unclaimed``: a complex root found stands for itself and its conjugate, so a branch
    on each is no jump (a complex branch that crossed the axis, and a real one); two branches
    above it are, unless one started real; a branch on no root within reach is wrong."""
    from orchestrator.pipo.delay import _unclaimed
    pair, real = -4.42 + 3.57j, -1.0 + 0j
    found = [real, pair]
    assert _unclaimed([-1.1 + 20.9j, -0.7 + 0j], [pair.conjugate(), pair], found, 10.0) == ([real], False)
    assert _unclaimed([-1.1 + 20.9j, -2.0 + 5.0j], [pair, pair], found, 10.0)[1]
    assert _unclaimed([-3.0 + 0j, -3.9 + 0j], [pair, pair], found, 10.0) == ([real], False)
    assert _unclaimed([-3.0 + 0j], [-2.0 + 0j], found, 10.0)[1]


def test_a_batch_with_one_exactly_singular_matrix_still_converges_the_others():
    """``det_newton`` from s = 0, exactly a root of the free mass's characteristic matrix
    (singular there), and from a point that is no root: the first stays, the second goes
    on to a root; neither is called converged where it is not."""
    from orchestrator.pipo.delay import det_newton
    free = LoopModel([1.0], [0.0], [0.0], [WN], [G], ZF)
    roots, converged = det_newton(free, [0j, -3 + 17j], 0.01)
    assert roots[0] == 0 and converged.all()
    assert abs(roots[1] - (-3 + 17j)) > 1 and _is_root(free, roots[1], 0.01)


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


def test_the_claims_do_not_hang_on_the_branches_order_and_max_real_part_counts_the_delays():
    """A real start and a complex one ending on the upper root of one pair: the complex one
    holds that side whichever comes first, and the real one takes the conjugate (two real
    roots that met). The delayed verdict's largest real part is over every root it lists,
    the delay's own too (the paper's SDOF loop, g = 0.01 at 2 s: one of the delay's at
    Re = -0.06 1/s, its own roots at -1.8 and farther)."""
    from orchestrator.pipo.delay import _unclaimed
    from orchestrator.pipo.verdict import delayed_verdict
    pair = -4.42 + 3.57j
    for starts, ends in (([-1.1 + 20.9j, -0.7 + 0j], [pair, pair]), ([-0.7 + 0j, -1.1 + 20.9j], [pair, pair])):
        assert _unclaimed(starts, ends, [pair], 10.0) == ([], False)
    quiet = LoopModel([1.0], [WN ** 2], [2 * ZETA * WN], [WN], [0.01], ZF)
    v = delayed_verdict(quiet, 2.0, "test")
    assert v.measure["max_real_part"] == max(s.real for s in [r for r, _ in v.roots] + list(v.extra_roots))
    assert v.measure["max_real_part"] > max(r.real for r, _ in v.roots)

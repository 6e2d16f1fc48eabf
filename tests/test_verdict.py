"""The verdict for the loop as scheduled (orchestrator/pipo/verdict.py): which model gives it,
real roots, the delayed loop's exact root count, and the command line's use of it."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.pipo.delay import _loop_at, delay_margin, follow_roots, unstable_roots
from orchestrator.pipo.linear import LoopModel
from orchestrator.pipo.sampled import SampledLoop
from orchestrator.pipo.stability import sdof_polynomial
from orchestrator.pipo.verdict import Model, scheduled_verdict

WN, ZETA, ZF, G = 20.1, 0.01, 0.3, 0.1     # the paper's SDOF case (Sec. 2, Fig. 5)
PLANT = ([1.0], [WN ** 2], [2 * ZETA * WN])


def model(g=G, tau=0.0, **kw):
    return LoopModel(*PLANT, [WN], [g], ZF, loop_delay=tau, **kw)


def test_analyze_check_follows_the_loop_as_scheduled(fmu_dir, capsys):
    """The issue's case: 120 ms of latency on x is past the 93 ms delay margin."""
    assert main(["analyze", "sdof-paper", "--delay", "controller.x=0.12", "--check"]) == 1
    out = capsys.readouterr().out
    assert "verdict: UNSTABLE for the loop as scheduled (sampled model" in out
    assert "continuous loop (no sampling, no delay; eq. 23-24): STABLE" in out
    assert main(["analyze", "sdof-paper", "--delay", "controller.x=0.05", "--check"]) == 0
    assert "verdict: STABLE for the loop as scheduled" in capsys.readouterr().out
    # --json: one answer at the top (the loop as scheduled, and its model), the continuous
    # loop's own under "continuous", its largest real part not beside the scheduled verdict
    assert main(["analyze", "sdof-paper", "--delay", "controller.x=0.12", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["stable"] is False and rep["model"] == rep["verdict"]["model"] == "sampled"
    assert rep["continuous"]["stable"] is True and rep["continuous"]["max_real_part"] < 0
    assert "max_real_part" not in rep


def test_run_warns_before_stepping_and_analyses_once(fmu_dir, tmp_path, capsys, monkeypatch):
    import orchestrator.pipo.study as study
    import orchestrator.pipo.ahead as ahead
    import orchestrator.pipo.summary as summary
    seen, calls = [], []
    real_run, real_theory = study.cosim_run, summary.theory_of

    def run(system, *a, **kw):
        seen.append(capsys.readouterr().err)          # what was printed before the first step
        return real_run(system, *a, **kw)

    def theory_of(system):
        calls.append(system.scn.name)
        return real_theory(system)
    monkeypatch.setattr(study, "cosim_run", run)
    monkeypatch.setattr(summary, "theory_of", theory_of)
    monkeypatch.setattr(ahead, "theory_of", theory_of)    # made here: no helper process in this call
    rc = main(["run", "sdof-paper", "--delay", "controller.x=0.12", "--stop-time", "1", "--out", str(tmp_path)])
    assert rc == 0
    assert "warning: the loop as scheduled is UNSTABLE (sampled model" in seen[0]
    assert calls == ["sdof-paper"]                  # one analysis, shared by the warning and the summary
    theory = json.loads((tmp_path / "summary.json").read_text())["theory"]
    assert theory["stable"] is False and theory["verdict"]["model"] == "sampled"
    assert theory["continuous"]["stable"] is True
    out = capsys.readouterr().out
    assert "(loop as scheduled: sampled, T = 1 ms, latency 120 ms; UNSTABLE)" in out


def test_warn_damping_threshold(fmu_dir, tmp_path, capsys):
    # sdof-paper's least damping as scheduled is 0.1105 (the README's table at 1 ms, no latency)
    main(["run", "sdof-paper", "--stop-time", "0.2", "--out", str(tmp_path / "a"), "--warn-damping", "0.2"])
    assert "is 0.1105 (sampled model), below --warn-damping 0.2" in capsys.readouterr().err
    main(["run", "sdof-paper", "--stop-time", "0.2", "--out", str(tmp_path / "b"), "--warn-damping", "0.05"])
    assert "warning: the least damping" not in capsys.readouterr().err


def test_run_theory_is_the_scheduled_one_and_matches_the_cosimulation(fmu_dir, tmp_path):
    """60 ms of latency: the co-simulation's modal fit agrees with the scheduled theory, not
    with the ideal continuous loop's (the README's table: 0.0496, against 0.1091)."""
    from orchestrator import load_scenario, simulate
    res = simulate(load_scenario("sdof-paper", delays={"controller.x": 0.06}))
    th = res.summary["theory"]
    fit = res.summary["modal_fit"]["dominant_damping"]
    assert fit == pytest.approx(th["verdict"]["least_damping"], rel=1e-3)
    assert abs(fit - th["continuous"]["least_damping"]) > 0.05


def test_a_latency_on_du_alone_is_modelled_on_that_channel(fmu_dir):
    """60 ms on plant.du only: the sampled model delays du alone, and its least damping is the
    co-simulation's (0.1122), not that of both commands delayed (0.0496, the test above)."""
    from orchestrator import load_scenario, simulate
    res = simulate(load_scenario("sdof-paper", delays={"plant.du": 0.06}))
    v = res.summary["theory"]["verdict"]
    assert v["model"] == "sampled" and "arrival latency 0 ms at u, 60 ms at du" in v["reason"]
    assert v["latency_s"] == 0.0 and v["latency_du_s"] == pytest.approx(0.06, abs=1e-12)
    fit = res.summary["modal_fit"]["dominant_damping"]
    assert fit == pytest.approx(v["least_damping"], rel=1e-3)
    assert v["least_damping"] > 0.1


def test_an_actuator_slower_than_the_controller_is_not_the_sampled_model(fmu_dir):
    """An actuator stepping every 5 ms passes on one controller sample in five: the sampled
    model (every sample applied) does not describe it; the delayed one, with the loop delay
    that includes the actuator's hold, matches the co-simulation."""
    from orchestrator import load_scenario, simulate
    res = simulate(load_scenario("sdof-paper", instance_keys={"actuator": {"step_size": 5e-3}}))
    v = res.summary["theory"]["verdict"]
    assert v["model"] == "delayed"
    assert "not every controller sample reaches the plant's u: its commands arrive every 5 ms" in v["reason"]
    fit = res.summary["modal_fit"]["dominant_damping"]
    assert fit == pytest.approx(v["least_damping"], rel=1e-2)


def test_an_unstable_real_root_is_listed_and_makes_the_verdict_unstable():
    """g = 1.2 > 1: eq. (8)'s constant term (1 - g) wn^4 < 0, one real root in the right half plane."""
    real = [r.real for r in np.roots(sdof_polynomial(WN, ZETA, ZF, 1.2)) if abs(r.imag) < 1e-9]
    positive = max(real)
    assert positive > 0
    v = scheduled_verdict(model(1.2)).to_dict()
    assert v["model"] == "continuous" and v["stable"] is False
    assert v["least_damping"] == -1.0                       # a growing real root
    assert any(r == pytest.approx(positive, rel=1e-9) for r in v["real_roots"])
    # L(0) = g > 1: the real root stays for any delay, and the delayed verdict says so too
    d = scheduled_verdict(model(1.2, 0.01), None, "servo").to_dict()
    assert d["model"] == "delayed" and d["stable"] is False and d["least_damping"] == -1.0
    assert max(d["real_roots"]) > 0


@pytest.mark.parametrize("tau", [0.02, 0.05, 0.0925, 0.0935, 0.12, 0.2])
def test_delayed_root_count_matches_the_followed_roots(tau):
    """The crossing count (Cooke and van den Driessche's direction rule) against the roots
    followed from tau = 0, on both sides of the 93.06 ms margin."""
    m = model(tau=tau)
    roots = follow_roots(m, np.linalg.eigvals(m.state_matrix(True)), tau)
    for r in roots:
        assert abs(1 - _loop_at(m, r) * np.exp(-r * tau)) < 1e-9
    assert unstable_roots(m, tau) == int(np.sum(roots.real > 0))
    assert (unstable_roots(m, tau) == 0) == (tau < delay_margin(m)["tau"])


def test_sampled_verdict_matches_the_delayed_one():
    """The lifted model at T = 1 ms and 60 ms of latency against the continuous loop with
    the same total loop delay (60.45 ms): the README's 'damping is a function of the total
    loop delay'."""
    sl = SampledLoop(*PLANT, [(WN, G)], ZF, 1e-3, 1e-4, 0.06)
    s = scheduled_verdict(model(tau=0.06045, period=1e-3), sl)
    d = scheduled_verdict(model(tau=0.06045, period=1e-3), None, "for the test")
    assert s.model is Model.SAMPLED and d.model is Model.DELAYED
    assert s.least_damping == pytest.approx(d.least_damping, abs=2e-4)
    assert len(s.extra_roots) > 0                  # the delay line's own roots, listed apart
    # every root of the lifted model solves 1 - L(z) = 0 of its z-domain loop
    zs = np.linalg.eigvals(sl.matrix())
    zs = zs[np.abs(zs) > 0.7]
    assert np.max(np.abs(1 - sl.loop_transfer(zs))) < 1e-6


def test_which_model_and_why(fmu_dir):
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.pipo.theory import analyze_system
    cases = {"sdof-servo": ("delayed", "ideal actuator only"),
             "sdof-paper": ("sampled", "exact sampled model applies")}
    for name, (kind, why) in cases.items():
        with System(load_scenario(name)) as system:
            v = analyze_system(system)["verdict"]
        assert v["model"] == kind and why in v["reason"], name
    jittered = load_scenario("sdof-paper", instance_keys={"controller": {"jitter": 2e-4, "jitter_seed": 1}})
    with System(jittered) as system:
        v = analyze_system(system)["verdict"]
    assert v["model"] == "delayed" and "jitter on controller" in v["reason"]


@pytest.mark.parametrize("command", ["show", "analyze", "run"])
def test_tustin_condition_refused_before_anything_steps(fmu_dir, tmp_path, capsys, command):
    """omega T = 20.1 * 0.2 = 4.02 >= pi: the FMU's Tustin pre-warping cannot be built."""
    argv = [command, "sdof-paper", "--step", "controller=0.2"] + (["--out", str(tmp_path)] if command == "run" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "omega1 T < pi" in err and err.count("\n") == 1
    assert not (tmp_path / "results.csv").exists()
    assert math.pi / WN < 0.2


def test_the_theory_without_margins_is_the_theory_less_its_margins(fmu_dir):
    """``analyze_system(margins=False)`` (a sweep point's theory): every other entry the same."""
    from orchestrator.api import System, load_scenario
    from orchestrator.pipo.theory import analyze_system
    from orchestrator.pipo.verdict import MARGIN_KEYS
    with System(load_scenario("sdof-paper", set={"controller.g1": 0.1})) as system:
        full, short = analyze_system(system), analyze_system(system, margins=False)
    dropped = set(MARGIN_KEYS) | {"margins_note"}
    assert dropped <= set(full) and not dropped & set(short)
    assert json.dumps({k: v for k, v in full.items() if k not in dropped}, sort_keys=True, default=str) == \
        json.dumps(short, sort_keys=True, default=str)


def test_ground_motion_keeps_the_sampled_verdict(fmu_dir):
    """sdof-ground-sine is sdof-paper's loop with the ground moved by an Excitation FMU: the
    ground's inputs (xg, vg) carry nothing of x1, so the arrival latency is the loop's own
    and the exact sampled model gives the verdict (as for sdof-paper, the same roots)."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.pipo.theory import analyze_system
    verdicts = []
    for name in ("sdof-ground-sine", "sdof-paper"):
        with System(load_scenario(name)) as system:
            verdicts.append(analyze_system(system)["verdict"])
    ground, paper = verdicts
    assert ground["model"] == paper["model"] == "sampled"
    assert ground["least_damping"] == pytest.approx(paper["least_damping"], rel=1e-12)


def test_a_moving_average_is_said_in_the_transport_delay(fmu_dir):
    """sdof-experiment: the servo keeps the sampled model out, and the delayed model's
    transport delay is the loop delay plus the moving average's (N - 1) T / 2, which the
    verdict keeps (moving_average_delay_s) and run's theory line names."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.pipo.theory import analyze_system
    from orchestrator.pipo.verdict import theory_lines
    with System(load_scenario("sdof-experiment")) as system:
        rep = analyze_system(system)
        n = system.scn.instances["controller"].parameters["ma_window"]
        period = float(system.scn.instances["controller"].step_size)
    v = rep["verdict"]
    assert v["model"] == "delayed" and n > 1
    assert v["moving_average_delay_s"] == pytest.approx((n - 1) * period / 2, rel=1e-12)
    assert "the moving average's" in theory_lines(rep)[0]


def test_a_radius_next_to_one_shows_its_side():
    """``verdict.radius_text``: six decimals, or, where six would round to 1, nine and the
    distance from 1 (a sampled loop on the edge: stable at 0.99999987, not at 1.0000002)."""
    from orchestrator.pipo.verdict import radius_text
    assert radius_text(0.999884) == "0.999884"
    assert radius_text(0.99999987) == "0.999999870 (1 - 1.3e-07)"
    assert radius_text(1.0000002) == "1.000000200 (1 + 2e-07)"
    assert radius_text(1.0) == "1 exactly"


def test_the_margins_line_gives_each_crossover_its_frequency_and_phase(fmu_dir, capsys):
    """``analyze sdof-paper``: L's phase at each gain crossover, within +-180 deg of the
    critical point +1, with its frequency and the lag that reaches +1 (the delay margin's
    angle, 0-360 deg); the lower gain margin below 0 said to reverse the gains' sign."""
    import json
    from orchestrator.cli import main
    assert main(["analyze", "sdof-paper", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert main(["analyze", "sdof-paper"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("margins"))
    for c in rep["crossovers"]["scheduled"]:
        assert -180.0 < c["phase_deg"] <= 180.0 and c["margin_deg"] == pytest.approx(c["phase_deg"] % 360.0)
        assert f"{c['phase_deg']:+.1f} deg at {c['hz']:.4g} Hz ({c['margin_deg']:.1f} deg of lag reach +1)" in line
    assert rep["gain_margin_lower"]["scheduled"] < 0 and "(below 0: only with the gains' sign reversed)" in line


def test_a_delay_too_long_to_follow_the_roots_is_judged_by_the_exact_root_count(fmu_dir, capsys):
    """5 s of latency on sdof-paper (past its 93 ms delay margin, 107 times its fastest
    root's time scale): the roots cannot be followed from tau = 0, and the sampled model
    would hold 5000 past samples (above ``sampled.MAX_SAMPLED_STATES``), so the delayed
    model gives the verdict by its exact count of right-half-plane roots, UNSTABLE, with no
    damping; before, the delay-free loop's STABLE was given as the loop's as scheduled."""
    from orchestrator.pipo.delay import unstable_roots
    from orchestrator.pipo.sampled import MAX_SAMPLED_STATES
    assert main(["analyze", "sdof-paper", "--delay", "controller.x=5", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    v = rep["verdict"]
    assert rep["stable"] is False and v["model"] == "delayed" and v["least_damping"] is None and v["modes"] == []
    assert f"above the {MAX_SAMPLED_STATES}" in rep["sampled"]["reason"] and "not meaningful" in v["roots_not_followed"]
    tau = v["transport_delay_s"]
    assert v["unstable_roots"] == unstable_roots(model(tau=tau), tau) > 0       # the closed form's plant, eq. 1
    assert main(["analyze", "sdof-paper", "--delay", "controller.x=5", "--check"]) == 1
    out = capsys.readouterr().out
    assert "verdict: UNSTABLE for the loop as scheduled (delayed model" in out and "its roots not followed" in out


def test_past_the_roots_reach_nothing_borrows_the_delay_free_loops_numbers(fmu_dir, tmp_path, capsys):
    """5 s of latency, a loop stable for any delay (g1 = 0.001: |L| < 1 everywhere): the
    verdict STABLE by its root count, and no damping, margins or tuning borrowed from the
    delay-free loop; the expectation on the theory's damping is not computable; frequency
    draws its root locus without the roots it cannot follow (an internal error before)."""
    from orchestrator.cosim.measures import NotComputable, RunView
    from orchestrator.pipo.measures import theory_least_damping
    assert main(["analyze", "sdof-paper", "--delay", "controller.x=5", "--set", "controller.g1=0.001", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["stable"] is True and rep["model"] == "delayed" and rep["verdict"]["least_damping"] is None
    assert rep["gain_margin_upper"]["scheduled"] is None and "not computed" in rep["margins_not_computed"]
    assert rep["gain_margin_upper"]["continuous"] is not None          # the delay-free loop's own, labelled so
    with pytest.raises(NotComputable, match="roots were not followed"):
        theory_least_damping(RunView(np.zeros(1), {}, {"damping_ratio": None, "theory": rep}))
    assert main(["analyze", "sdof-paper", "--delay", "controller.x=5", "--set", "controller.g1=0.001"]) == 0
    assert "gains up n/a | x" in capsys.readouterr().out
    assert main(["tune", "sdof-paper", "--delay", "controller.x=5", "--no-confirm"]) == 2
    assert "no damping to tune for" in capsys.readouterr().err
    assert main(["frequency", "sdof-paper", "--delay", "controller.x=5", "--out", str(tmp_path / "f")]) == 0
    assert (tmp_path / "f" / "rootlocus.png").is_file()


def test_the_delayed_model_says_what_it_leaves_out_and_the_plants_own_step_is_named(fmu_dir):
    """Samples held by a 2 ms actuator and du delayed 30 ms more than u: the delayed model
    (one transport delay) is the verdict, and says it does not model the two arrivals; a plant
    stepping 2 ms under a 1 ms controller is named as the reason, not an instance between."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.pipo.theory import analyze_system
    scn = load_scenario("sdof-paper", delays={"plant.du": 0.03}, instance_keys={"actuator": {"step_size": 2e-3}})
    with System(scn) as system:
        v = analyze_system(system)["verdict"]
    assert v["model"] == "delayed"
    assert "the plant's u and du arrive 1.9 ms and 31.9 ms after their x1 sample, which one transport delay for " \
           "both does not model" in v["reason"]
    with System(load_scenario("sdof-paper", instance_keys={"plant": {"step_size": 2e-3}})) as system:
        v = analyze_system(system)["verdict"]
    assert "controller period 0.001 s is not a whole number of plant steps 0.002 s" in v["reason"]
    assert "an instance between them" not in v["reason"]


def test_at_the_bound_g_1_every_model_says_not_stable_whichever_side_rounding_falls(fmu_dir, capsys):
    """g = 1 is eq. (8)/(9)'s bound: a root at s = 0 (z = 1 sampled), which neither decays nor
    grows. Rounding leaves it 2.7e-15 inside the unit circle (sampled) and -2.4e-15 1/s (the
    servo's continuous loop): before, those read as STABLE and `analyze --check` exited 0.
    Now a root within ``stability.MARGINAL`` of the boundary is on it, in every model and in
    the Routh column (eq. 8's s^0 entry 1 - g = 0)."""
    for name, model_name in (("sdof-paper", "sampled"), ("sdof-servo", "delayed")):
        assert main(["analyze", name, "--set", "controller.g1=1", "--check"]) == 1, name
        out = capsys.readouterr().out
        verdict = next(ln for ln in out.splitlines() if ln.startswith("verdict: "))
        assert verdict.startswith(f"verdict: UNSTABLE for the loop as scheduled ({model_name} model")
        assert "on the stability boundary: marginal" in verdict
        assert "continuous loop (no sampling, no delay; eq. 23-24): UNSTABLE" in out
    m = model(g=1.0)
    assert not scheduled_verdict(m).stable                   # continuous, no delay
    assert scheduled_verdict(model(g=0.999)).stable            # 1e-3 inside the bound: a root at -1.6e-3 1/s
    from orchestrator.pipo.stability import routh_hurwitz
    rh = routh_hurwitz(sdof_polynomial(WN, ZETA, ZF, 1.0))
    assert not rh.stable and rh.on_axis
    # scale-free: the same loop ten times faster (32 Hz, entries up to 1.5e9) is stable, not marginal
    fast = routh_hurwitz(sdof_polynomial(10 * WN, ZETA, ZF, G))
    assert fast.stable and not fast.on_axis
    assert main(["analyze", "sdof-paper", "--set", "controller.g1=1"]) == 0      # no --check: shown, exit 0
    out = capsys.readouterr().out           # the sampled loop's own line: the verdict's answer
    assert "sampled loop (T = 1 ms, plant step 0.1 ms, latency 0 ms): UNSTABLE, spectral radius 1.000000000" in out


def test_the_targeted_least_damping_counts_the_filters_own_roots_not_an_untargeted_chain_mode():
    """Roots of chain mode 1 (targeted), of no chain mode (a filter's own, 4.6 Hz with 19 % of
    the plant's share on a two-floor servo chain: it rings in x1) and of chain mode 2, which
    no filter targets (mdof-paper's third): the least of the first two. Without the filter's
    root, tune maximised 0.232 while the loop's least was 0.198, and did not confirm."""
    from orchestrator.pipo.verdict import Verdict, damping_of

    def root(zeta, hz):
        w = 2 * math.pi * hz
        return complex(-zeta * w, w * math.sqrt(1 - zeta ** 2))
    roots = [(root(0.232, 1.52), 0), (root(0.198, 4.61), None), (root(0.015, 2.87), 1)]
    v = Verdict(Model.DELAYED, "", True, roots, targeted={0})
    assert v.least_targeted_damping == pytest.approx(damping_of(roots[1][0])) == pytest.approx(0.198)
    assert v.least_damping == pytest.approx(0.015)


def test_the_delays_own_roots_are_named_as_such_in_the_report(fmu_dir):
    """sdof-servo at 80 ms: the delayed model lists three of the delay's own roots apart,
    and ``analyze`` calls them that, not the sampled model's delay line and sampling; they
    are in the report's other_roots and count for its least damping."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.pipo.theory import analyze_system
    from orchestrator.pipo.verdict import format_verdict
    with System(load_scenario("sdof-servo", delays={"controller.x": 0.08})) as system:
        rep = analyze_system(system)
    v = rep["verdict"]
    assert v["model"] == "delayed" and v["other_roots"] >= 1
    text = "\n".join(format_verdict(rep))
    assert "roots of the delay's own" in text and "delay line" not in text
    dampings = [m["damping_ratio"] for m in v["modes"] + v["least_damped_other"]]
    assert v["least_damping"] == min(dampings)

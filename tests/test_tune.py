"""``pipo-cosim tune`` (orchestrator/pipo/tune.py, tune_scenario.py) and ``sweep --tune``."""
from __future__ import annotations

import csv
import re

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.cosim.errors import InputError
from orchestrator.pipo.linear import LoopModel
from orchestrator.pipo.tune import Constraints, Evaluator, parse_bounds, tune

WN, ZETA, ZF, G = 20.1, 0.01, 0.3, 0.1     # the paper's SDOF case (Sec. 2, Fig. 5)


def _row(out: str, label: str) -> list:
    """The cells of the table row of ``tune``'s output that starts with ``label``."""
    for line in out.splitlines():
        cells = line.split()
        if len(cells) > 1 and cells[0] == label and re.fullmatch(r"[\d.]+\*?", cells[1]):
            return cells
    raise AssertionError(f"no row {label!r} in {out}")


def test_tune_at_60_ms_beats_the_paper_gains_meets_its_margins_and_is_confirmed(fmu_dir, tmp_path, capsys):
    path = tmp_path / "tuned.toml"
    assert main(["tune", "sdof-paper", "--delay", "controller.x=0.06", "--write", str(path)]) == 0
    out = capsys.readouterr().out
    assert "met (" in out and ": confirmed" in out
    # the written scenario is complete and runnable, and its own analysis is what tune printed
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.pipo.theory import analyze_system
    scn = load_scenario(str(path))
    params = scn.instances["controller"].parameters
    assert {"omega1", "g1", "g2", "zeta_f", "discretization", "ma_window", "ramp_time", "u_limit"} <= set(params)
    assert scn.connections[0].delay == pytest.approx(0.06)
    with System(scn) as system:
        tuned = analyze_system(system)
    with System(load_scenario("sdof-paper", delays={"controller.x": 0.06})) as system:
        paper = analyze_system(system)
    v, p = tuned["verdict"], paper["verdict"]
    assert v["model"] == "sampled" and v["stable"]
    assert v["least_targeted_damping"] > p["least_targeted_damping"] + 0.05     # 0.0496 with the paper's g = 0.1
    assert float(_row(out, "tuned")[3]) == pytest.approx(v["least_targeted_damping"], abs=1e-4)
    assert tuned["gain_margin_upper"]["scheduled"] >= 2.0
    assert tuned["gain_margin_lower"]["scheduled"] <= 0.5
    assert tuned["delay_margin_s"]["scheduled"] >= 0.020


def test_the_confirmation_on_a_chain_reads_the_targeted_modes_not_the_least_damped(fmu_dir):
    """mdof-paper: no filter targets chain mode 3, the least damped (0.015, theory), so the
    confirmation of tune's objective (least damping of the targeted modes, 0.047) must read
    the modal fit's targeted modes (measures.targeted_modes_damping), not its least damping."""
    from orchestrator import load_scenario
    from orchestrator.api import System
    from orchestrator.pipo.theory import analyze_system
    from orchestrator.pipo.tune_scenario import confirm
    with System(load_scenario("mdof-paper")) as system:
        th = analyze_system(system)
    v = th["verdict"]
    assert [cm["targeted"] for cm in th["chain_modes"]] == [True, True, False]
    assert v["least_damping"] < 0.5 * v["least_targeted_damping"]
    c = confirm("mdof-paper", v["least_targeted_damping"])
    assert c["agrees"] and c["modal"] == pytest.approx(v["least_targeted_damping"], rel=1e-3)


def test_a_tighter_delay_margin_costs_damping():
    """The constraint binds: asking for 70 ms more delay gives a design that tolerates it,
    with less damping than the 20 ms default allows (theory only, T = 1 ms, 60 ms latency)."""
    from orchestrator.pipo.sampled import SampledLoop
    lm = LoopModel([1.0], [WN ** 2], [2 * ZETA * WN], [WN], [G], ZF, period=1e-3, loop_delay=0.06045)
    sl = SampledLoop([1.0], [WN ** 2], [2 * ZETA * WN], [(WN, G)], ZF, 1e-3, 1e-4, 0.06)
    loose = tune(Evaluator(lm, sl, Constraints()), max_evaluations=150).tuned
    tight = tune(Evaluator(lm, sl, Constraints(min_delay_margin=0.07)), max_evaluations=150).tuned
    assert loose.feasible and tight.feasible
    assert tight.delay_margin >= 0.07 and loose.delay_margin < 0.07
    assert tight.least_targeted < loose.least_targeted


def test_the_lifted_models_stroke_is_the_cosimulated_command(fmu_dir):
    """sdof-paper (impulse v1 = 1 m/s): the lifted model reproduces the co-simulation at every
    sample (README; under Gauss-Seidel the samples fall one plant step after the instants,
    tests/test_sweep.py), so its peak command is the co-simulated peak of controller.u_cmd."""
    from components.plant import ShearChain
    from orchestrator import load_scenario, simulate
    from orchestrator.api import System
    from orchestrator.pipo.theory import loop_parts
    scn = load_scenario("sdof-paper", delays={"controller.x": 0.01}, stop_time=3)
    with System(scn) as system:
        _, sl, _ = loop_parts(system)
    chain = ShearChain([1.0], [WN ** 2], [2 * ZETA * WN], [0.0], [1.0])
    chain.step(1e-4, 0.0, 0.0, [0.0])
    peak = sl.peak_command(chain.state, 3000)
    assert peak == pytest.approx(sl.peak_command([0.0, 1.0], 3000), rel=1e-4)   # what tune uses
    res = simulate(scn)
    assert peak == pytest.approx(float(np.max(np.abs(res["controller.u_cmd"]))), rel=1e-9)


def test_max_stroke_is_met():
    from orchestrator.pipo.sampled import SampledLoop
    lm = LoopModel([1.0], [WN ** 2], [2 * ZETA * WN], [WN], [G], ZF, period=1e-3, loop_delay=0.00045)
    sl = SampledLoop([1.0], [WN ** 2], [2 * ZETA * WN], [(WN, G)], ZF, 1e-3, 1e-4, 0.0)
    free = tune(Evaluator(lm, sl, Constraints(max_stroke=1.0), z0=[0.0, 1.0], stop_time=3.0), max_evaluations=100)
    limit = 0.6 * free.tuned.stroke
    capped = tune(Evaluator(lm, sl, Constraints(max_stroke=limit), z0=[0.0, 1.0], stop_time=3.0), max_evaluations=150)
    assert capped.tuned.feasible and capped.tuned.stroke <= limit


def test_bad_bounds_are_all_reported(fmu_dir, capsys):
    lm = LoopModel([1.0], [WN ** 2], [2 * ZETA * WN], [WN, 0, 0, 0], [G, 0, 0, 0], ZF)
    with pytest.raises(InputError) as info:
        parse_bounds(["g9=0.1:0.5", "zeta_f=1:0.5", "g1=0:0.5", "omega1"], lm)
    assert len(info.value.problems) == 4
    assert main(["tune", "sdof-paper", "--bound", "g2=0.1:0.5", "--bound", "zeta_f=x:1", "--no-confirm"]) == 2
    err = capsys.readouterr().err
    assert "'g2' is not tuned here" in err and "zeta_f=x:1" in err and err.count("\n") == 1
    # beside another option's problem, before the loop is read: their form and names
    assert main(["tune", "sdof-paper", "--min-gain-margin", "0.5", "--bound", "foo=0:1"]) == 2
    err = capsys.readouterr().err
    assert "--min-gain-margin 0.5: expected a factor of at least 1" in err and \
        "--bound 'foo=0:1': 'foo' is none of the values tune chooses" in err
    # a name bounded twice (every other option refuses a key given twice), zeta_f's bound <= 0
    with pytest.raises(InputError) as info:
        parse_bounds(["g1=0.1:0.2", "g1=0.3:0.4", "zeta_f=-1:2"], lm)
    assert info.value.problems == ["--bound 'g1=0.3:0.4': g1 is bounded twice (also by 'g1=0.1:0.2')",
                                   "--bound 'zeta_f=-1:2': zeta_f's lower bound must be > 0 (the controller "
                                   "refuses zeta_f <= 0)"]


def test_sweep_tune_writes_what_retuning_recovers(fmu_dir, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "sdof-paper", "--grid", "delay(controller.x)=0.04,0.08", "--stop-time", "5",
                 "--workers", "1", "--tune", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "retune.csv", encoding="utf-8")))
    assert len(rows) == 2 and all(r["status"] == "complete" for r in rows)
    for r in rows:
        tuned, paper, fit = float(r["tuned_damping"]), float(r["scenario_damping"]), float(r["tuned_modal_damping"])
        assert tuned > paper
        assert fit == pytest.approx(tuned, rel=0.03)
        assert re.search(r'"g1": [\d.]+', r["tuned_values"])
    assert (out / "retune.png").stat().st_size > 0


def test_bad_constraints_are_all_reported_and_units_are_read(fmu_dir, capsys):
    """A zero stroke (a ZeroDivisionError before), a negative one, a gain margin below 1 and
    a delay that is not a time: one line naming each option; '40 ms' and '5 mm' are read."""
    assert main(["tune", "sdof-paper", "--max-stroke", "0", "--min-gain-margin", "0.5",
                 "--min-delay-margin", "soon"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pipo-cosim: error: command line: 3 problems: ")
    for piece in ("--min-gain-margin 0.5: expected a factor of at least 1", "--min-delay-margin soon: expected seconds",
                  "--max-stroke 0: expected a length above 0"):
        assert piece in err
    assert main(["tune", "sdof-paper", "--max-stroke", "-1"]) == 2
    assert main(["tune", "sdof-paper", "--min-delay-margin", "40 ms", "--max-stroke", "5 mm", "--no-confirm"]) == 0
    assert "delay margin >= 40 ms, stroke <= 5 mm" in capsys.readouterr().out


def test_a_stop_during_the_search_keeps_and_writes_its_best_design_and_ends_with_130(fmu_dir, tmp_path, monkeypatch,
                                                                                      capsys):
    """A stop heard between designs (``Evaluator.design``): the best of the designs evaluated
    so far is printed and written (the brief: no result computed is lost on an interrupt),
    not confirmed, exit 130."""
    from orchestrator import load_scenario
    from orchestrator.cosim import interrupts
    from orchestrator.pipo import tune as tune_module
    design = tune_module.Evaluator.design

    def stopped_at_the_tenth(self, values):
        if self.evaluations == 10:       # the signal's handler, as the command line installs it
            interrupts.requested = True
        return design(self, values)
    monkeypatch.setattr(tune_module.Evaluator, "design", stopped_at_the_tenth)
    path = tmp_path / "best.toml"
    assert main(["tune", "sdof-paper", "--write", str(path)]) == 130
    captured = capsys.readouterr()
    assert "stopped after 10 designs evaluated: the tuned row is the best of those" in captured.out
    assert "not confirmed by co-simulation" in captured.out and "co-simulation of the tuned" not in captured.out
    assert f"tune: stopped; {path} is written" in captured.err
    tuned = _row(captured.out, "tuned")
    scn = load_scenario(str(path))
    assert scn.instances["controller"].parameters["g1"] == pytest.approx(float(tuned[1]), rel=1e-3)
    assert "stopped after 10 designs" in scn.description
    # a stop before any design of the search is evaluated has nothing to keep: 130 as before
    interrupts.requested = False

    def stopped_at_once(self, values):
        interrupts.requested = True
        return design(self, values)
    monkeypatch.setattr(tune_module.Evaluator, "design", stopped_at_once)
    assert main(["tune", "sdof-paper", "--no-confirm"]) == 130
    assert "tuned " not in capsys.readouterr().out


def test_tune_exits_1_when_its_constraints_are_not_met(fmu_dir, capsys, tmp_path):
    """g1 bounded to [0.5, 0.9]: eq. (8)'s bound g < 1 leaves a gain margin up of 1/g, at
    most 2, where 3 is asked: the least infeasible design, "NOT met: gain margin (upper)",
    exit 1, so a script or CI job sees it."""
    assert main(["tune", "sdof-paper", "--bound", "g1=0.5:0.9", "--min-gain-margin", "3", "--no-confirm",
                 "--write", str(tmp_path / "t.toml")]) == 1
    assert "NOT met: gain margin (upper)" in capsys.readouterr().out
    assert "Its constraints are NOT met: gain margin (upper)." in (tmp_path / "t.toml").read_text()


def test_a_design_that_adds_no_damping_is_not_met():
    """A latency that leaves PIPO control no room: the search put every gain at its floor
    and said 'met' of a design no better than no control (0.0012 against 0.0013 on a
    chain). The loop without control is the reference (sdof-paper's: zeta = 0.01, eq. 2), and
    a tuned design short of 1.1 times it is not met."""
    from orchestrator.pipo.sampled import SampledLoop
    from orchestrator.pipo.tune import Tuning, uncontrolled_damping
    lm = LoopModel([1.0], [WN ** 2], [2 * ZETA * WN], [WN], [G], ZF, period=1e-3, loop_delay=0.06045)
    sl = SampledLoop([1.0], [WN ** 2], [2 * ZETA * WN], [(WN, G)], ZF, 1e-3, 1e-4, 0.06)
    ev = Evaluator(lm, sl, Constraints())
    assert uncontrolled_damping(ev) == pytest.approx(ZETA, rel=1e-3)
    weak = ev.design({"g1": 1e-3, "zeta_f": 0.3})
    assert Tuning(weak, weak, {}, 1, uncontrolled=uncontrolled_damping(ev)).adds_no_damping
    good = tune(ev, max_evaluations=60)
    assert not good.adds_no_damping and good.uncontrolled == pytest.approx(ZETA, rel=1e-3)


def test_tune_exits_1_when_the_co_simulation_does_not_confirm_it(fmu_dir, monkeypatch, capsys, tmp_path):
    """The constraints met but the confirming run's modal fit 20 % from the theory (a stand-in
    for ``confirm``: the disagreement itself is what an unmodelled actuator gives): "NOT
    confirmed", exit 1."""
    from orchestrator.pipo import tune_scenario

    def disagreeing(path, expected, simulate=None):
        return {"modal": 0.8 * expected, "theory": expected, "expected": expected, "agrees": False,
                "status": "complete", "peak_u": None}
    monkeypatch.setattr(tune_scenario, "confirm", disagreeing)
    assert main(["tune", "sdof-paper", "--write", str(tmp_path / "t.toml")]) == 1
    out = capsys.readouterr().out
    assert "; met (" in out and "(20.0% apart): NOT confirmed" in out
    # the file written says so too (it read only 'tuned ... -> 0.1085'; the exit status alone told)
    assert "The co-simulation did NOT confirm it" in (tmp_path / "t.toml").read_text()


def test_tune_omega_keeps_the_scenarios_targeted_modes_in_its_objective():
    """With --tune-omega a candidate's omega_2 moved 40 % off chain mode 2 dropped mode 2 from
    'targeted' (a filter within 25 % of a mode), and the objective, scored on mode 1 alone,
    rose while mode 2 kept 0.023 (a 4-floor chain's tuned 0.15 was modes at 0.09 and 0.07).
    The modes the scenario's filters target stay in it for every candidate."""
    from orchestrator.pipo.sampled import SampledLoop
    from orchestrator.pipo.stability import chain_natural_frequencies
    m, k, c = [1.0, 1.0], [400.0, 300.0], [0.2, 0.2]
    w = chain_natural_frequencies(m, k)                       # eq. 11-12
    lm = LoopModel(m, k, c, [w[0], w[1]], [0.1, 0.1], 0.3, period=1e-3, loop_delay=0.00045)
    sl = SampledLoop(m, k, c, [(w[0], 0.1), (w[1], 0.1)], 0.3, 1e-3, 1e-4, 0.0)
    ev = Evaluator(lm, sl, Constraints(omega=True))
    assert ev.targeted == {0, 1}
    off = ev.design({"g1": 0.1, "g2": 0.1, "zeta_f": 0.3, "omega1": w[0], "omega2": 1.4 * w[1]})
    assert off.least_targeted == pytest.approx(off.least, abs=1e-12) and off.least_targeted < 0.03   # mode 2's
    # and a filter moved off its mode is a constraint not met: the confirming run's analysis,
    # which reads the tuned omegas, would score other modes than the objective did
    assert ("a filter off the mode it targets", 1.0) in off.violations and not off.feasible
    near = ev.design({"g1": 0.1, "g2": 0.1, "zeta_f": 0.3, "omega1": w[0], "omega2": 1.1 * w[1]})
    assert not [v for v in near.violations if v[0] == "a filter off the mode it targets"]


def test_the_search_does_not_stall_on_a_constraints_edge(fmu_dir, tmp_path):
    """A 3-floor chain (ideal actuator, 1 ms controller, 20 ms on x1): the search stopped at
    0.134 on the gain margin's edge g1 + g2 = 0.5, where g1 = 0.1378, g2 = 0.3613, zeta_f =
    0.482, inside the default box, gives 0.152 with its margins met (a user's design, checked
    with analyze). Restarted from its best, it goes past that point."""
    from orchestrator.api import System, load_scenario
    from orchestrator.pipo.tune_scenario import tune_system
    (tmp_path / "b3.toml").write_text(CHAIN3)
    with System(load_scenario(str(tmp_path / "b3.toml"))) as system:
        tuning, _ = tune_system(system, Constraints())
    assert tuning.tuned.feasible and tuning.tuned.least_targeted > 0.152


CHAIN3 = """
[simulation]
stop_time = 20.0
algorithm = "gauss-seidel"
output_interval = 1e-3
[instances.plant]
fmu = "Plant3DOF"
step_size = 5e-4
parameters = { m1 = 2.0, m2 = 1.5, m3 = 1.0, k1 = 800.0, k2 = 600.0, k3 = 400.0, c1 = 0.2, c2 = 0.15, c3 = 0.1, v1_start = 0.1 }
[instances.controller]
fmu = "PIPOController"
step_size = 1e-3
parameters = { omega1 = "mode:1", omega2 = "mode:2", g1 = 0.1, g2 = 0.1, zeta_f = 0.3 }
[instances.actuator]
fmu = "IdealActuator"
step_size = 5e-4
[[connections]]
from = "plant.x1"
to = "controller.x"
delay = 0.02
[[connections]]
from = "controller.u_cmd"
to = "actuator.u_cmd"
[[connections]]
from = "controller.du_cmd"
to = "actuator.du_cmd"
[[connections]]
from = "actuator.u"
to = "plant.u"
[[connections]]
from = "actuator.du"
to = "plant.du"
"""

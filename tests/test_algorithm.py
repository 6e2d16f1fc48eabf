"""The stepping algorithm with in-memory mock slaves (no FMU) and the exact time base."""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from orchestrator.cosim.algorithm import Link, Node, Stepper
from orchestrator.cosim.loopdelay import loop_delay
from orchestrator.cosim.timebase import TimeBase, parse_time


class Mock:
    """Records (t, h, inputs); outputs a function of its step end and inputs."""

    def __init__(self, n_out=1, f=None):
        self.calls = []
        self.f = f or (lambda t_end, inputs: [t_end])
        self.out = [0.0] * n_out
        self.set_calls = []
        self.inputs = []

    def set_value(self, name, value):
        self.set_calls.append((self.t_next, name, value))

    def set_inputs(self, values):
        self.inputs = list(values)

    def do_step(self, t, h):
        self.calls.append((t, h, list(self.inputs)))
        self.out = self.f(t + h, self.inputs)

    def get_outputs(self):
        return self.out

    t_next = None


def make(tps, steps, links, stop, gs=False, order=None, n_in=None, offsets=None, f=None):
    nodes = []
    for i, step in enumerate(steps):
        ins = [f"in{k}" for k in range((n_in or {}).get(i, 0))]
        nodes.append(Node(f"n{i}", Mock(f=(f or {}).get(i)), step, (offsets or {}).get(i, 0), ins, ["y"], [0.0]))
    st = Stepper(nodes, links, stop, tps, gs, order)
    st.run()
    return [n.slave for n in nodes], st


def test_parse_time_is_exact():
    assert parse_time(1e-4, "x") == Fraction(1, 10000)
    assert parse_time("1/700", "x") == Fraction(1, 700)
    assert parse_time("700 Hz", "x") == Fraction(1, 700)
    assert parse_time(3, "x") == 3
    for bad in ("fast", True, "0 Hz", float("nan")):
        with pytest.raises(ValueError, match="x: expected seconds"):
            parse_time(bad, "x")


def test_steps_meet_exactly_for_incommensurate_rates():
    tb = TimeBase([Fraction(1, 700), Fraction(1, 10000), Fraction(1)])
    assert tb.ticks_per_second == 70000
    slaves, st = make(tb.ticks_per_second, [tb.ticks(Fraction(1, 700)), tb.ticks(Fraction(1, 10000))], [],
                      tb.ticks(Fraction(1)))
    assert st.steps == [700, 10000]
    # every 1/100 s both are at a communication point, exactly (integer ticks, no drift)
    a = {round(t * 70000) for t, _, _ in slaves[0].calls}
    b = {round(t * 70000) for t, _, _ in slaves[1].calls}
    common = sorted(a & b)
    assert common == list(range(0, 70000, 700))
    assert slaves[0].calls[-1][0] + slaves[0].calls[-1][1] == pytest.approx(1.0, abs=0)


@pytest.mark.parametrize("ratio", [1, 3, 10, 7])
def test_step_counts_and_zero_order_hold(ratio):
    """Producer (fine, 1 tick) -> consumer (ratio ticks). The consumer at t sees the value
    published at t (Jacobi: stamp = end of the producer step) and holds it."""
    stop = 10 * ratio * 4
    slaves, st = make(1000, [1, ratio], [Link(0, 0, 1, 0)], stop, n_in={1: 1})
    assert st.steps == [stop, math.ceil(stop / ratio)]
    for t, h, inputs in slaves[1].calls:
        assert inputs[0] == pytest.approx(t)       # the producer's output stamped t is its time t


def test_coarse_producer_is_held_until_its_next_publication():
    slaves, _ = make(1000, [10, 1], [Link(0, 0, 1, 0)], 40, n_in={1: 1})
    seen = [(round(t * 1000), inputs[0]) for t, _, inputs in slaves[1].calls]
    for tick, value in seen:
        assert value == pytest.approx((tick // 10) * 10 / 1000)   # held value, never from the future


def test_delays_are_exact_to_the_time_base():
    tb = TimeBase([Fraction(1, 10000), Fraction(7, 10000)])
    d = tb.ticks(Fraction(7, 10000))
    slaves, _ = make(tb.ticks_per_second, [1, 1], [Link(0, 0, 1, 0, delay=d)], 100, n_in={1: 1})
    for t, _, inputs in slaves[1].calls:
        tick = round(t * 10000)
        expected = (tick - 7) / 10000 if tick >= 7 else 0.0   # before any value is old enough: initial output
        assert inputs[0] == pytest.approx(expected)


def test_offset_gives_a_short_first_step():
    slaves, st = make(1000, [10], [], 35, offsets={0: 3})
    assert [(round(t * 1000), round(h * 1000)) for t, h, _ in slaves[0].calls] == [(0, 3), (3, 10), (13, 10), (23, 10), (33, 2)]


def test_jacobi_versus_gauss_seidel():
    """Chain n0 -> n1 at the same step. Jacobi: n1 at t sees n0's output of the step that
    ended at t. Gauss-Seidel (n0 first): n1 at t sees n0's step that began at t."""
    links = [Link(0, 0, 1, 0)]
    jac, _ = make(1000, [1, 1], links, 5, n_in={1: 1})
    gs, _ = make(1000, [1, 1], links, 5, gs=True, order=[0, 1], n_in={1: 1})
    gs_rev, _ = make(1000, [1, 1], links, 5, gs=True, order=[1, 0], n_in={1: 1})
    assert [c[2][0] for c in jac[1].calls] == pytest.approx([0.0, 0.001, 0.002, 0.003, 0.004])
    assert [c[2][0] for c in gs[1].calls] == pytest.approx([0.001, 0.002, 0.003, 0.004, 0.005])
    assert [c[2][0] for c in gs_rev[1].calls] == pytest.approx([0.0, 0.001, 0.002, 0.003, 0.004])


def loop_nodes(hp, hc, ha, f_plant, d_ca=0):
    """plant(0) -> controller(1) -> actuator(2) -> plant, ticks of 1e-4 s."""
    nodes = [Node("plant", Mock(f=f_plant), hp, 0, ["u"], ["x"], [f_plant(0, [0.0])[0]]),
             Node("controller", Mock(f=lambda t, i: [i[0]]), hc, 0, ["x"], ["u_cmd"], [0.0]),
             Node("actuator", Mock(f=lambda t, i: [i[0]]), ha, 0, ["u_cmd"], ["u"], [0.0])]
    links = [Link(0, 0, 1, 0), Link(1, 0, 2, 0, d_ca), Link(2, 0, 0, 0)]
    return nodes, links


@pytest.mark.parametrize("gs,hc,delay", [(False, 10, 0), (True, 10, 0), (False, 10, 25), (True, 1, 7)])
def test_loop_delay_matches_a_measured_phase_lag(gs, hc, delay):
    """A slow sine leaves the plant, goes round the loop through sample-and-hold slaves and
    comes back; its phase lag / frequency is the loop delay the master prints."""
    tps, w = 10000, 2.0  # rad/s: slow against every step
    f = lambda t_end, inputs: [math.sin(w * t_end)]  # noqa: E731
    nodes, links = loop_nodes(1, hc, 1, f, delay)
    printed = loop_delay(nodes, links, 0, tps, 40000, gs, [0, 1, 2])
    nodes, links = loop_nodes(1, hc, 1, f, delay)
    Stepper(nodes, links, 40000, tps, gs, [0, 1, 2]).run()
    calls = nodes[0].slave.calls[20000:]
    t = np.array([c[0] for c in calls])
    received = np.array([c[2][0] for c in calls])
    # least squares: received ~ a sin(w t) + b cos(w t) -> phase lag
    a, b = np.linalg.lstsq(np.column_stack([np.sin(w * t), np.cos(w * t)]), received, rcond=None)[0]
    measured = -math.atan2(b, a) / w
    assert printed == pytest.approx(measured, rel=0.01, abs=2e-6)


def test_loop_delay_formula_for_the_default_schedule():
    """Jacobi, plant and actuator h, controller H = 10 h: the command from the sample at
    t_k reaches the plant at t_k + H + h and is held for H, seen at the plant's points:
    mean age H + h + (H - h) / 2 (derivation in orchestrator/loopdelay.py)."""
    nodes, links = loop_nodes(1, 10, 1, lambda t, i: [t])
    h, H = 1e-4, 1e-3
    assert loop_delay(nodes, links, 0, 10000, 40000, False, [0, 1, 2]) == pytest.approx(H + h + (H - h) / 2)
    nodes, links = loop_nodes(1, 10, 1, lambda t, i: [t])
    assert loop_delay(nodes, links, 0, 10000, 40000, True, [0, 1, 2]) == pytest.approx((H - h) / 2)


def _mean_age_over(nodes, links, gs, horizon, steady, monkeypatch):
    """The loop delay (s) with the probe stepped over ``horizon`` ticks, averaged from ``steady`` on."""
    from orchestrator.cosim import loopdelay, probes
    monkeypatch.setattr(probes, "probe_span", lambda *args: (horizon, steady))
    monkeypatch.setattr(probes, "_MEMO", {})
    return loopdelay._loop_delay(nodes, links, 0, 10000, 10 ** 9, gs, [0, 1, 2])


@pytest.mark.parametrize("gs", [False, True])
@pytest.mark.parametrize("hp,hc,ha,delay", [(1, 10, 1, 0), (1, 10, 1, 25), (3, 7, 2, 0), (3, 7, 1, 4)])
def test_the_loop_delay_probe_averages_whole_periods_of_the_schedule(hp, hc, ha, delay, gs, monkeypatch):
    """A schedule without jitter repeats itself every lcm(steps) ticks: the probe settles,
    then averages whole periods (STEADY_PERIODS and a stamp's passage round the loop), far
    fewer steps than the long horizon
    (100 longest steps, its second half), and gives the mean over a thousand periods (the
    steady mean, computed here by stepping that long): to rounding where the long horizon's
    second half holds whole periods too (steps 1 and 10), and at least as close as the long
    horizon where it cuts one (steps 3, 7 and 2: 350 ticks, 8.3 periods of 42)."""
    from orchestrator.cosim import probes
    f = lambda t, i: [t]  # noqa: E731
    nodes, links = loop_nodes(hp, hc, ha, f, delay)
    period = math.lcm(hp, hc, ha)
    horizon, steady = probes.probe_span(nodes, links, 10 ** 9, 100)
    assert (horizon - steady) % period == 0 and horizon - steady >= probes.STEADY_PERIODS * period
    assert steady % period == 0
    assert horizon < 100 * max(hp, hc, ha, delay)
    exact = loop_delay(nodes, links, 0, 10000, 10 ** 9, gs, [0, 1, 2])
    long_run = 1000 * period
    truth = _mean_age_over(*loop_nodes(hp, hc, ha, f, delay), gs, steady + long_run, steady, monkeypatch)
    old_horizon = 100 * max(hp, hc, ha, delay)
    old = _mean_age_over(*loop_nodes(hp, hc, ha, f, delay), gs, old_horizon, old_horizon / 2, monkeypatch)
    assert exact == pytest.approx(truth, rel=1e-12, abs=1e-15)
    if (old_horizon // 2) % period == 0:
        assert old == pytest.approx(truth, rel=1e-12, abs=1e-15)
    else:
        assert abs(exact - truth) <= abs(old - truth)


def test_a_jittered_schedule_keeps_the_long_probe_and_a_short_run_cuts_no_probe():
    """With jitter there is no period: the probe steps 100 longest steps (at most the stop
    time, or four passages round the loop) and averages their second half. A run's stop
    time does not cut the probe short of the loop's passage: the loop delay is the
    schedule's (a stop of 25 ticks gave the delay of a 25-tick probe, 7500 ms for 20 s of
    latency in a 10 s run)."""
    from orchestrator.cosim import probes
    nodes, links = loop_nodes(1, 10, 1, lambda t, i: [t])
    nodes[1].jitter = 2
    assert probes.probe_span(nodes, links, 10 ** 9, 100) == (1000, 500.0)
    assert probes.probe_span(nodes, links, 25, 100) == (48, 24.0)      # four passages (12 ticks) past a short stop
    nodes[1].jitter = 0
    full = loop_delay(nodes, links, 0, 10000, 10 ** 9, True, [0, 1, 2])
    assert loop_delay(nodes, links, 0, 10000, 25, True, [0, 1, 2]) == full


def test_events_apply_at_the_instance_s_next_point():
    node = Node("n", Mock(), 10, 0, [], ["y"], [0.0], events=[(15, "g1", 0.2), (20, "g1", 0.3)])
    applied = []
    node.slave.set_value = lambda name, value: applied.append((node.slave.calls[-1][0] if node.slave.calls else 0, name, value))
    Stepper([node], [], 40, 1000).run()
    assert applied == [(0.01, "g1", 0.2), (0.01, "g1", 0.3)]   # both applied at t = 20 ticks (after step at 10)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_an_input_column_is_what_results_of_a_run_says(fmu_dir, algorithm):
    """README "Results of a run": at the controller's points (every 1 ms) its input
    controller.x is plant.x1's column at the same row under Jacobi, and plant.x1 one plant
    step (0.1 ms) later under Gauss-Seidel, where the plant steps first; held in between."""
    from orchestrator import load_scenario, simulate
    r = simulate(load_scenario("sdof-paper", stop_time=0.02, algorithm=algorithm, output_interval=1e-4))
    x1, xin = r["plant.x1"], r["controller.x"]
    points = np.arange(0, len(r.time) - 1, 10)          # the controller's points: rows 0, 10, 20, ...
    assert np.all(x1[points + (algorithm == "gauss-seidel")] == xin[points])
    assert np.all(xin[points[:-1, None] + np.arange(10)] == xin[points[:-1], None])
    assert not np.all(x1[points + (algorithm != "gauss-seidel")] == xin[points])

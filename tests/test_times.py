"""Times as users type them (issue 21): units, exact fractions, the time resolution and its
snapping, --strict-times, simple-fraction hints, and the bounded clock.

The expected numbers are computed here with exact fractions from the typed text, never
typed in: a snapped value is round(t / resolution) * resolution, a suggested fraction is
the one within 1e-9 relative, a last step is stop_time mod step.
"""
from __future__ import annotations

import math
from fractions import Fraction

import pytest

from orchestrator import load_scenario
from orchestrator.api import System
from orchestrator.cli import main
from orchestrator.cosim.timebase import MAX_TICKS_PER_SECOND, TimeBase, clock_for, describe, read_time

LONG_DELAY = "0.0071428571428571435"        # 0.05 / 7 as a binary float prints
LONG_STEP = "0.00133333333333"              # 1/750 typed as a decimal


def _err(capsys) -> str:
    lines = [ln for ln in capsys.readouterr().err.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("text, seconds", [
    (1e-4, Fraction(1, 10000)), ("1/700", Fraction(1, 700)), ("700 Hz", Fraction(1, 700)),
    ("1.5 kHz", Fraction(1, 1500)), ("10 ms", Fraction(1, 100)), ("250 us", Fraction(1, 4000)),
    ("2 s", Fraction(2)), ("1/3 ms", Fraction(1, 3000)), (Fraction(3, 7), Fraction(3, 7)),
])
def test_units_rates_and_fractions_are_exact(text, seconds):
    assert read_time(text, "x").value == seconds


def test_decimals_are_typed_and_fractions_are_not():
    assert read_time("10 ms", "x").decimal and read_time(LONG_DELAY, "x").decimal
    assert not read_time("1/140", "x").decimal and not read_time("700 Hz", "x").decimal
    assert not read_time(Fraction(1, 140), "x").decimal       # a sweep's computed grid value


def test_hints_fit_the_quantity():
    with pytest.raises(ValueError) as step:
        read_time("fast", "instances.c.step_size", period=True)
    with pytest.raises(ValueError) as delay:
        read_time("fast", "connections[1].delay", period=False)
    assert "'700 Hz'" in str(step.value) and "Hz" not in str(delay.value) and "'10 ms'" in str(delay.value)
    with pytest.raises(ValueError) as rate:
        read_time("100 Hz", "connections[1].delay", period=False)
    assert str(rate.value) == ("connections[1].delay: '100 Hz' is a rate, not a time; write seconds, "
                               f"e.g. '{describe(Fraction(1, 100))}' or '1/100'")


def test_a_typed_delay_off_the_resolution_is_snapped_with_one_warning(fmu_dir):
    scn = load_scenario("sdof-paper", delays={"controller.x": LONG_DELAY})
    snapped = math.floor(Fraction(LONG_DELAY) / Fraction(1, 10 ** 6) + Fraction(1, 2)) * Fraction(1, 10 ** 6)
    exact = Fraction(1, 140)                     # 0.05 / 7, the fraction the decimal stands for
    assert next(c.delay for c in scn.connections if c.dst == "controller.x") == snapped
    assert scn.warnings == [f"delays={{'controller.x': {LONG_DELAY!r}}}: {LONG_DELAY} s is not a whole number of the time "
                            f"resolution 1 us: snapped to {describe(snapped)}; for exactly {exact} s write \"{exact}\""]


def test_strict_times_refuses_instead(fmu_dir, capsys):
    assert main(["show", "--delay", f"controller.x={LONG_DELAY}", "--strict-times"]) == 2
    snapped = describe(Fraction(7143, 10 ** 6))
    assert _err(capsys) == (f"pipo-cosim: error: command line: --delay controller.x={LONG_DELAY}: {LONG_DELAY} s is "
                            f"not a whole number of the time resolution 1 us (--strict-times: not snapped to "
                            f"{snapped}); for exactly 1/140 s write \"1/140\"")


def test_fractions_and_whole_microseconds_are_not_snapped(fmu_dir):
    scn = load_scenario("sdof-paper", delays={"controller.x": "1/140"}, instance_keys={"controller": {"jitter": "0.3 ms"}})
    assert next(c.delay for c in scn.connections if c.dst == "controller.x") == Fraction(1, 140)
    assert scn.instances["controller"].jitter == Fraction(3, 10000) and scn.warnings == []


def test_a_long_decimal_step_is_exact_with_the_fraction_suggested(fmu_dir, capsys):
    step = Fraction(LONG_STEP)
    last = Fraction(10) % step                    # sdof-paper's stop time is 10 s
    assert main(["show", "--step", f"controller={LONG_STEP}"]) == 0
    warnings = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("warning:")]
    assert warnings == [f"warning: --step controller={LONG_STEP}: {LONG_STEP} s is taken exactly, as {step} s, which "
                        f"leaves a last step of {float(last):.3g} s before stop_time; for 1/750 s write \"1/750\""]
    assert main(["show", "--step", f"controller={LONG_STEP}", "--strict-times"]) == 2
    assert "(--strict-times)" in _err(capsys)


def test_time_resolution_in_the_file_applies_to_every_typed_time(fmu_dir, tmp_path):
    text = open(load_scenario("sdof-paper").source).read().replace(
        "[simulation]\n", "[simulation]\ntime_resolution = \"1 us\"\n", 1)
    path = tmp_path / "res.toml"
    path.write_text(text)
    scn = load_scenario(str(path), steps={"controller": LONG_STEP})
    snapped = math.floor(Fraction(LONG_STEP) * 10 ** 6 + Fraction(1, 2)) / Fraction(10 ** 6)
    assert scn.time_resolution == Fraction(1, 10 ** 6) and scn.instances["controller"].step_size == snapped
    assert scn.warnings == [f"steps={{'controller': {LONG_STEP!r}}}: {LONG_STEP} s is not a whole number of the time "
                            f"resolution 1 us: snapped to {describe(snapped)}; for exactly 1/750 s write \"1/750\""]


def test_the_clock_is_bounded_and_names_what_forced_it():
    a, b = Fraction(1, 999999937), Fraction(1, 999999929)      # two primes: the clock is their product
    with pytest.raises(ValueError) as err:
        clock_for([("instances.a.step_size", a), ("instances.b.step_size", b)])
    assert a.denominator * b.denominator > MAX_TICKS_PER_SECOND
    assert str(err.value).startswith(f"instances.b.step_size: {b} s cannot be scheduled together with the other "
                                     f"times (instances.a.step_size = {a} s): their common clock would need ")
    assert clock_for([("x", Fraction(1, 700)), ("y", Fraction(1, 10000))]) == 70000


def test_an_unschedulable_typed_step_is_refused_naming_the_override(fmu_dir, capsys):
    assert main(["show", "--step", f"controller={LONG_DELAY}"]) == 2
    line = _err(capsys)
    assert line.startswith(f"pipo-cosim: error: command line: --step controller={LONG_DELAY}: "
                           f"{Fraction(LONG_DELAY)} s cannot be scheduled together with the other times")
    assert "write \"1/140\" if that is meant" in line


def test_snapped_times_reach_the_schedule(fmu_dir):
    """The snapped delay is a whole number of ticks of the run's clock, as any other time."""
    with System(load_scenario("sdof-paper", delays={"controller.x": LONG_DELAY}, stop_time="0.1")) as system:
        link = next(ln for ln in system.links if system.names[ln.dst] == "controller")
        assert system.tb.fraction(link.delay) == Fraction(7143, 10 ** 6)


@pytest.mark.parametrize("times", [[Fraction(1, 2000)], [Fraction(1, 700), Fraction(1, 3000)],
                                   [Fraction(1, 10**15)], [Fraction(7, 10**9), Fraction(1, 3)]])
def test_seconds_of_a_sequence_are_the_seconds_of_each_tick_bit_for_bit(times):
    """``TimeBase.seconds_of`` (one vectorised division) gives the float64 values that
    ``seconds`` gives tick by tick (Python's int division, rounded once), to the bit: random
    ticks below 2**53, the ends of that range, and ticks past it or past 64 bits (then tick
    by tick)."""
    import random

    import numpy as np
    tb = TimeBase(times)
    rng = random.Random(5)
    ticks = sorted(rng.randrange(0, 1 << 53) for _ in range(5000)) + [0, 1, (1 << 53) - 1]
    for seq in (ticks, list(range(0, 40001, 20)), [(1 << 53) + 1, 3], [1 << 70, 5], []):
        got = tb.seconds_of(seq)
        want = np.array([tb.seconds(k) for k in seq], dtype=np.float64)
        assert got.dtype == np.float64 and got.shape == (len(seq),)
        assert got.view(np.uint64).tolist() == want.view(np.uint64).tolist()
    for odd in ([1.5, 2.25], np.array([(1 << 64) - 5], dtype=np.uint64)):     # not int64 ticks: one by one
        assert tb.seconds_of(odd).tolist() == [tb.seconds(k) for k in odd]


def test_rows_off_a_faster_instances_grid_are_said_to_hold_its_earlier_output(fmu_dir):
    """Rows every 0.15 ms of sdof-paper (plant and actuator every 0.1 ms, the controller every
    1 ms): the row at 0.15 ms holds the plant's x1 of 0.1 ms (the recorder reads the newest
    output), which one warning says; the controller steps less often than rows are written,
    so its held output is what a sampled controller does, and no row grid on the steps
    (0.2 ms, 1 ms) is warned of."""
    scn = load_scenario("sdof-paper", output_interval=1.5e-4)
    held = [w for w in scn.warnings if "does not divide output_interval" in w]
    assert held == [f"instances.{name}.step_size: 100 us does not divide output_interval (150 us): a row between its "
                    "steps holds its output of the step before, up to 50 us older than the row's time; an output "
                    "interval of 100 us or 200 us would not (output_interval set by output_interval=0.00015)"
                    for name in ("plant", "actuator")]       # rows at 150, 300, 450 us: 50, 0, 50 us after a step
    for dt in (2e-4, 1e-3, 5e-5):
        assert not [w for w in load_scenario("sdof-paper", output_interval=dt).warnings if "does not divide" in w]
    stepped = [w for w in load_scenario("sdof-paper", steps={"plant": "3e-4"}).warnings if "does not divide" in w]
    assert stepped == ["steps={'plant': '3e-4'}: 300 us does not divide output_interval (1 ms): a row between its steps "
                       "holds its output of the step before, up to 200 us older than the row's time; an output "
                       "interval of 900 us or 1.2 ms would not"]     # rows at 1, 2, 3 ms: 100, 200, 0 us after a step
    with System(load_scenario("sdof-paper", output_interval=1.5e-4, stop_time=1e-3)) as system:
        from orchestrator.cosim.run import run
        done = run(system)
    t, x1 = done.time, done.signals["plant.x1"]
    with System(load_scenario("sdof-paper", output_interval=1e-4, stop_time=1e-3)) as system:
        on_steps = run(system).signals["plant.x1"]             # the plant's output at each of its steps
    assert t[1] == pytest.approx(1.5e-4) and t[3] == pytest.approx(4.5e-4)
    assert x1[1] == on_steps[1] != on_steps[2] and x1[3] == on_steps[4] != on_steps[5]


def test_a_step_below_half_the_time_resolution_is_said_so_not_as_not_positive(fmu_dir, tmp_path, capsys):
    """time_resolution 1 ms and the paper's 0.1 ms plant step: it rounds to 0 on that clock.
    The problem said "must be > 0 s, got 0.0001", which contradicts itself."""
    from orchestrator.pipo.builtin import scenario_source
    path = tmp_path / "coarse.toml"
    path.write_text(scenario_source("sdof-paper").read_text().replace(
        "[simulation]\n", "[simulation]\ntime_resolution = \"1 ms\"\n", 1))
    assert main(["show", str(path)]) == 2
    assert "instances.plant.step_size: 100 us is shorter than half the time resolution 1 ms, so it would be 0 " \
           "on that clock" in _err(capsys)

"""Sweeps (pool, resume, interrupt, failures, Dask), the sampled-loop theory, and jitter."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from components.plant import ShearChain
from orchestrator import load_scenario, simulate
from orchestrator.cosim.algorithm import Node, Stepper
from orchestrator.api import System
from orchestrator.cli import main
from orchestrator.cosim.errors import InputError
from orchestrator.pipo.sampled import sampled_loop
from orchestrator.pipo import builtin
from orchestrator.studies import sweep_exec
from orchestrator.studies.sweep import SweepSpec, check_spec, parse_axis, parse_values, run_sweep


def _spec(*axes, stop="2"):
    return SweepSpec("sdof-paper", [parse_axis(n, v, n) for n, v in axes], stop)


def _rows(path):
    return list(csv.DictReader(open(path / "sweep.csv", encoding="utf-8")))


def test_values_and_axes():
    assert parse_values("1e-3,1/700,'700 Hz'", "x") == (1e-3, "1/700", "700 Hz")
    assert parse_values("0:0.01:3", "x") == (0.0, 0.005, 0.01)
    assert parse_axis("delay(controller.u_cmd->actuator.u_cmd)", "0,1e-3", "x").kind == "delay"
    assert parse_axis("controller.step_size", "1e-3", "x").kind == "step"
    with pytest.raises(InputError):
        parse_axis("nonsense", "1", "x")


def test_every_bad_axis_is_reported_at_once(fmu_dir):
    spec = _spec(("controler.step_size", "1e-3"), ("delay(controller.y)", "0"), ("controller.gain", "0.1"),
                 ("controller.step_size", "-1"))
    with pytest.raises(InputError) as err:
        check_spec(spec)
    text = "\n".join(err.value.problems)
    assert "controler" in text and "did you mean 'controller'" in text
    assert "controller.y" in text and "-1" in text
    spec = _spec(("controller.gain", "0.1"))
    with pytest.raises(InputError) as err:
        check_spec(spec)
    assert "has no parameter 'gain'" in "\n".join(err.value.problems)


_LEFT_BY_POOL: dict = {}          # pool_sweep: what its workers left in their temporary folder


@pytest.fixture(scope="module")
def pool_sweep(fmu_dir, tmp_path_factory):
    """Four points on two workers, which extract into a temporary folder of their own."""
    out = tmp_path_factory.mktemp("sweep")
    private = tmp_path_factory.mktemp("sweep_tmp")
    spec = _spec(("controller.step_size", "1e-3,1e-2"), ("delay(controller.x)", "0,0.01"))
    saved = {k: os.environ.get(k) for k in ("TMPDIR", "PIPO_COSIM_FMU_CACHE")}
    os.environ["TMPDIR"] = str(private)             # the spawned workers' temporary folder,
    os.environ["PIPO_COSIM_FMU_CACHE"] = "off"      # where they extract (not the cache folder)
    try:
        rows = run_sweep(spec, out, workers=2, log=None)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    _LEFT_BY_POOL["extracted"] = sorted(p.name for p in private.glob("pipo_fmu_*"))
    return out, rows


def test_pool_workers_remove_the_fmus_they_kept_extracted_at_their_end(pool_sweep):
    """A worker keeps its FMUs extracted from point to point (``fmu_access.FmuCache``) and
    removes them when it ends."""
    assert len(pool_sweep[1]) == 4
    assert _LEFT_BY_POOL["extracted"] == []


def test_pool_sweep_table_and_plots(pool_sweep):
    out, rows = pool_sweep
    assert len(rows) == 4 and all(r["status"] == "complete" for r in rows)
    for r in rows:
        # the sampled-loop theory is exact for this linear loop: the co-simulation's fitted
        # least-damped mode equals its prediction (sampled.py; tolerance for the 2 s fit)
        assert float(r["modal_damping"]) == pytest.approx(float(r["sampled_damping"]), rel=2e-3)
        assert float(r["continuous_delay_margin_s"]) > 0.09
    by = {(float(r["controller.step_size"]), float(r["delay(controller.x)"])): r for r in rows}
    assert float(by[(1e-3, 0.01)]["loop_delay_s"]) == pytest.approx(0.01045, rel=1e-9)
    assert (out / "damping_vs_delay.png").is_file() and (out / "stability_map.png").is_file()
    assert json.loads((out / "sweep.json").read_text())["points"] == 4


def test_dask_cluster_gives_the_same_table(pool_sweep, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, rows = pool_sweep
    spec = _spec(("controller.step_size", "1e-3,1e-2"), ("delay(controller.x)", "0,0.01"))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask_rows = run_sweep(spec, tmp_path, scheduler=cluster.scheduler_address, log=None)
    shipped = {p.name: p.read_bytes() for p in sorted(builtin.fmu_dir().glob("*.fmu"))}
    assert not sweep_exec.shipped_folder(sweep_exec.shipped_digest(shipped)).exists()    # the workers' copies removed
    a = {r["point"]: r for r in rows}
    b = {r["point"]: r for r in dask_rows}
    assert a.keys() == b.keys()
    for key in a:
        # the co-simulation is bit-identical; the fits and eigenvalues go through LAPACK, whose
        # threading differs between Dask workers and pool workers (last digits)
        for col in ("status", "damping_ratio", "loop_delay_s", "peak_abs", "stable"):
            assert a[key][col] == b[key][col]
        for col in ("modal_damping", "sampled_damping", "continuous_delay_margin_s"):
            assert float(a[key][col]) == pytest.approx(float(b[key][col]), rel=1e-9)


def test_a_point_the_fmus_would_refuse_is_refused_before_the_first_run(fmu_dir, tmp_path):
    """zeta_f = -1, which the controller refuses (``checks.check_model_parameters``): the
    sweep is refused, the point named, before any run."""
    with pytest.raises(InputError) as err:
        run_sweep(_spec(("controller.zeta_f", "0.3,-1")), tmp_path, workers=1, log=None)
    assert "point 2 of 2 (controller.zeta_f = -1)" in str(err.value) and "zeta_f = -1.0 must be > 0" in str(err.value)
    assert not (tmp_path / "sweep.csv").exists()


def test_a_failed_run_is_a_row(fmu_dir, tmp_path):
    """A run that fails as it steps (an actuator FMU whose doStep raises at 0.5 s,
    ``tests/data/FaultyActuator.py``) is a row with its message; the others run."""
    from pythonfmu.builder import FmuBuilder
    data = Path(__file__).parent / "data"
    FmuBuilder.build_FMU(data / "FaultyActuator.py", dest=tmp_path)
    text = (data / "pipo_loop_template.toml").read_text().format(
        stop=1.0, actuator=str(tmp_path / "FaultyActuator.fmu"), actuator_params="parameters = { fail_mode = 1 }")
    (tmp_path / "s.toml").write_text(text)
    spec = SweepSpec(str(tmp_path / "s.toml"), [parse_axis("actuator.fail_time", "0.5,100", "actuator.fail_time")], "1")
    said = []
    rows = run_sweep(spec, tmp_path / "out", workers=1, log=None, warn=said.append)
    by = {r["actuator.fail_time"]: r for r in rows}
    assert by["100"]["status"] == "complete"
    assert by["0.5"]["status"] == "failed" and "injected fault at t = 0.5" in by["0.5"]["error"]
    # the theory column takes the actuator as ideal: said as run and analyze say it (it was not)
    taken = ("warning: instances.actuator: the linear analysis has no model of FaultyActuator (only of this "
             "project's ServoActuator and IdealActuator): the theory and its verdict take it as ideal")
    assert any(w.startswith(taken) for w in said)
    assert taken in (tmp_path / "out" / "sweep.md").read_text()


def test_interrupt_keeps_rows_and_rerun_skips_them(fmu_dir, tmp_path):
    spec = _spec(("controller.g1", "0.05,0.1,0.2"), stop="1")
    seen = []

    def stop_after_first(row):
        seen.append(row["point"])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, workers=1, log=None, on_row=stop_after_first)
    assert len(_rows(tmp_path)) == 1
    assert "1 run of the 3 points (the sweep was stopped" in (tmp_path / "sweep.md").read_text()
    again = []
    rows = run_sweep(spec, tmp_path, workers=1, log=None, on_row=lambda r: again.append(r["point"]))
    assert len(rows) == 3 and len(again) == 2 and seen[0] not in again
    assert run_sweep(spec, tmp_path, workers=1, log=None, on_row=lambda r: again.append(r)) and len(again) == 2


def test_sweep_cli_refuses_bad_grids_in_one_line(fmu_dir, tmp_path, capsys):
    assert main(["sweep", "--grid", "controller.g1", "--grid", "x=1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.g1" in err[0]


def test_sweep_takes_the_schedule_overrides_of_run(fmu_dir, tmp_path, capsys):
    """--algorithm and --jitter as fixed overrides of every point: each row's loop delay is
    the one `run` gives with the same options (the schedule probe of cosim.loopdelay); an
    axis that a fixed one also sets is refused."""
    opts = ["--algorithm", "gauss-seidel", "--jitter", "controller=2e-4:5", "--stop-time", "0.5"]
    assert main(["sweep", "--grid", "controller.g1=0.1,0.2", "--out", str(tmp_path / "o"), "--workers", "1",
                 *opts]) == 0
    delays = {float(r["loop_delay_s"]) for r in _rows(tmp_path / "o")}
    scn = load_scenario("sdof-paper", algorithm="gauss-seidel", instance_keys={"controller": {"jitter": "2e-4",
                                                                                            "jitter_seed": "5"}})
    with System(scn) as system:
        expected = system.loop_delay("plant")
    plain = load_scenario("sdof-paper")
    with System(plain) as system:
        jacobi = system.loop_delay("plant")
    assert len(delays) == 1 and delays.pop() == pytest.approx(expected, rel=1e-12)
    assert expected != pytest.approx(jacobi)
    capsys.readouterr()
    assert main(["sweep", "--grid", "algorithm=jacobi,gauss-seidel", "--algorithm", "jacobi",
                 "--out", str(tmp_path / "p")]) == 2
    assert "axis algorithm and --algorithm both set the algorithm" in capsys.readouterr().err


def test_sweep_file(fmu_dir, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('scenario = "sdof-paper"\nstop_time = 1\n[axes]\n"controller.g1" = [0.1, 0.2]\n')
    assert main(["sweep", "--file", str(f), "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    assert len(_rows(tmp_path / "o")) == 2


def test_sampled_model_reproduces_the_cosimulation_exactly(fmu_dir):
    """Lifted one-period map (sampled.py) from the co-simulation's own state at the first
    sample: x1 at every sample instant equals the co-simulation to rounding."""
    for alg, start in (("gauss-seidel", 1e-4), ("jacobi", 0.0)):
        scn = load_scenario("sdof-paper", steps={"controller": 0.01}, stop_time=3, algorithm=alg)
        scn.output_interval = Fraction(1, 10000)
        with System(scn) as system:
            sl = sampled_loop(system)
        res = simulate(scn)
        chain = ShearChain([1.0], [20.1 ** 2], [0.402], [0.0], [1.0])
        if start:
            chain.step(start, 0.0, 0.0, [0.0])
        n = 290
        x = sl.free_response(chain.state, n)
        idx = np.searchsorted(res.time, np.arange(n) * 0.01 + start - 1e-12)
        assert np.max(np.abs(x - res["plant.x1"][idx])) < 1e-12


def test_sampled_theory_predicts_coarse_steps(fmu_dir):
    """At T = 20 ms the continuous theory is off; the sampled one still predicts the fitted
    modes of the co-simulation."""
    res = simulate(load_scenario("sdof-paper", steps={"controller": 0.02}))
    sp = res.summary["theory"]["sampled"]
    fitted = sorted((m for m in res.summary["modal_fit"]["modes"] if m["share"] > 0.05), key=lambda m: m["frequency_hz"])
    predicted = sorted((m for m in sp["modes"] if m["frequency_hz"] < 10), key=lambda m: m["frequency_hz"])
    assert len(fitted) == len(predicted) == 2
    for f, p in zip(fitted, predicted):
        assert f["damping_ratio"] == pytest.approx(p["damping_ratio"], rel=1e-4)
    continuous = min(m["damping_ratio"] for m in res.summary["theory"]["closed_loop_modes"])
    assert abs(continuous - sp["least_damping"]) > 0.02


class _Clock:
    def __init__(self):
        self.points = []

    def set_value(self, name, value):
        pass

    def set_inputs(self, values):
        pass

    def do_step(self, t, h):
        self.points.append((round(t, 9), round(h, 9)))

    def get_outputs(self):
        return []


def _points(jitter, seed):
    slave = _Clock()
    Stepper([Node("c", slave, 10, 0, [], [], [], [], jitter, seed)], [], 1000, 10000).run()
    return slave.points


def test_jitter_is_seeded_bounded_and_keeps_the_step_count():
    a, b, c = _points(3, 1), _points(3, 1), _points(3, 2)
    assert a == b and a != c
    assert len(a) == len(_points(0, 0)) == 100
    for k, (t, _) in enumerate(a):
        assert abs(t - k * 1e-3) <= 3e-4 + 1e-12
    assert len({h for _, h in a}) > 1


def test_jitter_run_is_reproducible(fmu_dir):
    r1 = simulate(load_scenario("sdof-paper", instance_keys={"controller": {"jitter": 4e-4, "jitter_seed": 3}}))
    r2 = simulate(load_scenario("sdof-paper", instance_keys={"controller": {"jitter": 4e-4, "jitter_seed": 3}}))
    r3 = simulate(load_scenario("sdof-paper", instance_keys={"controller": {"jitter": 4e-4, "jitter_seed": 4}}))
    assert np.array_equal(r1["plant.x1"], r2["plant.x1"])
    assert not np.array_equal(r1["plant.x1"], r3["plant.x1"])
    assert r1.summary["damping_ratio"] == pytest.approx(0.1118, abs=0.002)
    assert r1.summary["theory"]["sampled"]["applicable"] is False


# ------------------------------------------------------------------ issues 17 and 21: exact grids, checks, resume, outputs

def test_pool_sweep_pivot_names_the_sampled_theory(pool_sweep):
    out, _ = pool_sweep
    md = (out / "sweep.md").read_text()
    assert "least damping: co-simulation (modal fit) / theory (the verdict for the loop as scheduled, the sampled " \
        "loop unless marked)" in md and "(c)" not in md and "(d)" not in md


@pytest.fixture(scope="module")
def latency_sweep(fmu_dir, tmp_path_factory):
    """Issue 21's grid: 0.05 s in 7 equal parts, exact."""
    out = tmp_path_factory.mktemp("latency")
    rc = main(["sweep", "sdof-paper", "--grid", "delay(controller.x)=0:0.05:8", "--stop-time", "1", "--workers", "2",
               "--out", str(out)])
    return out, rc


def test_a_typed_decimal_grid_runs_every_point_exactly(latency_sweep):
    out, rc = latency_sweep
    assert rc == 0
    rows = _rows(out)
    assert len(rows) == 8 and all(r["status"] == "complete" for r in rows)
    saved = json.loads((out / "sweep.json").read_text())
    delays = saved["axes"]["delay(controller.x)"]
    assert [Fraction(str(d)) for d in delays] == [Fraction("0.05") * k / 7 for k in range(8)]
    assert all(isinstance(d, (int, float)) or "/" in d for d in delays)      # numbers as numbers
    assert saved["stop_time"] == 1 and saved["points"] == 8


def test_resuming_another_sweep_is_refused_naming_what_differs(latency_sweep, capsys):
    out, _ = latency_sweep
    grid = ["--grid", "delay(controller.x)=0:0.05:8"]
    for args, differs in ((["sdof-paper", *grid, "--stop-time", "2"], 'stop_time 1 s there, 2 s here'),
                          (["sdof-paper", *grid], "stop_time 1 s there, the scenario's own here"),
                          (["sdof-servo", *grid, "--stop-time", "1"], 'scenario "sdof-paper" there, "sdof-servo" here'),
                          (["sdof-paper", *grid, "--stop-time", "1", "--algorithm", "jacobi", "--set",
                            "controller.g1=0.2"], "fixed overrides none there, --algorithm jacobi --set "
                                                  "controller.g1=0.2 here"),
                          (["sdof-paper", "--grid", "controller.g1=0.1,0.2", "--stop-time", "1"],
                           "axes delay(controller.x) = 0, ")):
        assert main(["sweep", *args, "--out", str(out)]) == 2
        line = capsys.readouterr().err.strip().splitlines()[-1]
        assert line.startswith(f"pipo-cosim: error: sweep: {out} holds another sweep: ") and differs in line
        assert "--force-new" in line
    assert len(_rows(out)) == 8


def test_force_new_keeps_the_old_sweep_beside_the_new_one(latency_sweep, tmp_path):
    out, _ = latency_sweep
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in out.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    assert main(["sweep", "sdof-paper", "--grid", "delay(controller.x)=0", "--stop-time", "0.5", "--workers", "1",
                 "--out", str(copy), "--force-new"]) == 0
    assert len(_rows(copy)) == 1 and (copy / "sweep.1.csv").read_text() == (out / "sweep.csv").read_text()
    assert json.loads((copy / "sweep.1.json").read_text())["points"] == 8


def test_every_point_is_checked_before_the_first_run(fmu_dir, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["sweep", "--grid", "controller.step_size=1e-3,0.2", "--grid", "delay(controller.x)=0,0.0071428571428571435",
                 "--out", str(out)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    # the two points of step size 0.2 share its problem: said once, with both (a trial's
    # twelve points repeated theirs into 3000 characters)
    assert line.startswith("pipo-cosim: error: command line: points 3-4 of 4: axis controller.step_size = 0.2: T = 0.2 s "
                           "is too long") and line.count("too long") == 1
    assert not out.exists()
    assert main(["sweep", "--grid", "controller.step_size=1e-3,0.0071428571428571435", "--out", str(out)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "point 2 of 2 (controller.step_size = 0.0071428571428571435): axis controller.step_size = " \
           "0.0071428571428571435: " \
           "14285714285714287/2000000000000000000 s cannot be scheduled together with the other times" in line
    assert not out.exists()


def test_fixed_overrides_apply_to_every_point(fmu_dir, tmp_path):
    assert main(["sweep", "--grid", "delay(controller.x)=0,0.01", "--step", "controller=2 ms", "--stop-time", "0.5",
                 "--workers", "1", "--out", str(tmp_path)]) == 0
    for r in _rows(tmp_path):
        delay = float(r["delay(controller.x)"])
        with System(load_scenario("sdof-paper", steps={"controller": "2 ms"}, delays={"controller.x": delay},
                                  stop_time="0.5")) as system:
            assert float(r["loop_delay_s"]) == pytest.approx(system.loop_delay("plant"), rel=1e-12)
    assert json.loads((tmp_path / "sweep.json").read_text())["fixed"] == {"steps": {"controller": "2 ms"}}


def test_servo_sweep_names_the_delayed_theory_and_draws_only_what_it_has(fmu_dir, tmp_path, monkeypatch, capsys):
    from orchestrator.studies import sweep_report
    figures = {}
    real = sweep_report.save_figure

    def keep(fig, path, **kw):
        figures[path.name] = fig
        real(fig, path, **kw)
    monkeypatch.setattr(sweep_report, "save_figure", keep)
    spec = SweepSpec("sdof-servo", [parse_axis("controller.omega1", "19,20.1", "x"),
                                    parse_axis("delay(controller.x)", "0,0.01", "x")], "1")
    rows = run_sweep(spec, tmp_path, workers=2, log=None)
    assert all(r["sampled_damping"] == "" and r["theory_delay_damping"] for r in rows)
    assert {r["theory_model"] for r in rows} == {"delayed"} and all(r["theory_damping"] for r in rows)
    md = (tmp_path / "sweep.md").read_text()
    assert md.count(" (d) |") == 4 and "(d): the verdict of the continuous loop with a transport delay" in md
    handles, labels = figures["damping_vs_delay.png"].axes[0].get_legend_handles_labels()
    assert labels and not any("sampled" in label for label in labels)
    # one series per omega1, each over the two delays: no line joins the two omega1 values
    assert {label.split(" (")[0] for label in labels} == {"controller.omega1 = 19", "controller.omega1 = 20.1"}
    assert all(len(h.get_xdata()) == 2 for h in handles)
    ax = figures["stability_map.png"].axes[0]
    assert ax.get_xlabel() == "controller.omega1 (rad/s)" and ax.get_ylabel() == "delay(controller.x) (ms)"
    progress = capsys.readouterr().err
    assert "(decrement), " in progress and "(modal fit)" in progress


def _children(pid: int) -> list:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _is_worker(pid: int) -> bool:
    try:
        return "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")
    except OSError:
        return False


def test_ctrl_c_on_a_sweep_with_two_workers(fmu_dir, tmp_path):
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "orchestrator.cli", "sweep", "sdof-paper", "--grid", "controller.g1=0.05:0.3:8",
           "--stop-time", "2", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    csv_path, workers = out / "sweep.csv", set()
    t0 = time.time()
    while time.time() - t0 < 180:
        workers |= {p for p in _children(proc.pid) if _is_worker(p)}
        if csv_path.exists() and len(csv_path.read_text().strip().splitlines()) >= 3:
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert len(workers) == 2 and not any(_running(p) for p in workers)
    done = len(_rows(out))
    assert 2 <= done < 8 and "internal error" not in err
    assert (out / "sweep.md").read_text().startswith("# sweep of sdof-paper") and f"{done} runs" in (out / "sweep.md").read_text()
    assert (out / "damping_vs_delay.png").stat().st_size > 1000
    assert main(["sweep", "sdof-paper", "--grid", "controller.g1=0.05:0.3:8", "--stop-time", "2", "--workers", "2",
                 "--out", str(out)]) == 0
    assert len(_rows(out)) == 8


def test_a_sweep_of_one_axis_has_its_table_and_an_unstable_point_its_theory(tmp_path):
    """sweep.md with one axis: a row per value. A point that did not decay shows
    "unstable" beside the verdict's damping (a growing root: negative), never a blank."""
    from orchestrator.studies.sweep_grid import point_key
    from orchestrator.studies.sweep_report import write_pivot
    axis = parse_axis("delay(controller.x)", "0.01,0.12", "x")
    spec = SweepSpec("sdof-paper", [axis], "1")
    rows = [{"point": point_key([axis], [v]), "status": "complete", "stable": stable, "modal_damping": modal,
             "theory_model": "sampled", "theory_damping": theory}
            for v, stable, modal, theory in ((axis.values[0], "True", "0.0990", "0.0989"),
                                             (axis.values[1], "False", "", "-0.0104"))]
    write_pivot(tmp_path, spec, rows)
    md = (tmp_path / "sweep.md").read_text()
    assert "| delay(controller.x) | co-simulation / theory |" in md
    assert "| 0.01 | 0.0990 / 0.0989 |" in md and "| 0.12 | unstable / -0.0104 |" in md
    assert md.startswith("# sweep of sdof-paper\n\n2 runs;")


def test_a_range_with_two_parts_says_what_a_range_is(capsys):
    with pytest.raises(InputError, match=r"'0\.1:0\.2' is neither a comma list nor a range: a range is "
                                         r"START:STOP:COUNT \(three parts\)"):
        parse_values("0.1:0.2", "--grid controller.g1")
    assert parse_values("0.1:0.2:3", "--grid controller.g1") == pytest.approx((0.1, 0.15, 0.2))
    with pytest.raises(SystemExit) as stop:          # argparse's own exit: before anything is read
        main(["sweep", "--grid", "controller.g1=0.1,0.2", "--workers", "0"])
    assert stop.value.code == 2
    assert "--workers: 0 worker processes: at least 1" in capsys.readouterr().err


def test_a_problem_of_every_point_is_said_once(fmu_dir, tmp_path):
    """An axis misspelt is the same problem at every point: said once, for every point,
    where a problem of one point is named by its point."""
    spec = _spec(("controller.stepsize", "1e-3,2e-3"), ("controller.g1", "0.1,0.2"))
    with pytest.raises(InputError) as err:
        check_spec(spec)
    assert err.value.problems == ["every point (4): axis controller.stepsize: 'controller' (PIPOController) "
                                  "has no parameter 'stepsize'"]


def test_an_axis_misspelt_is_said_with_a_bad_fixed_override(fmu_dir, capsys):
    """A bad fixed override stops the scenario every point is built on; the axes are then
    checked on the file without it, so a misspelt axis is said in the same line."""
    assert main(["sweep", "sdof-paper", "--grid", "controller.gg1=0.1,0.2", "--algorithm", "gauss",
                 "--stop-time", "0.3"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line == ("pipo-cosim: error: command line: 2 problems: --algorithm gauss: 'gauss' is not one of 'jacobi', "
                    "'gauss-seidel' (did you mean 'gauss-seidel'?); every point (2): axis controller.gg1: "
                    "'controller' (PIPOController) has no parameter 'gg1' (did you mean 'g1'?)")


def test_an_axis_misspelt_is_said_with_the_files_own_problem(fmu_dir, tmp_path, capsys):
    """A file with a problem of its own cannot be planned; its axes are still checked on its
    FMU files, and only what is theirs is said beside the file's problem."""
    path = tmp_path / "mine.toml"
    path.write_text(Path(load_scenario("sdof-paper").source).read_text().replace("stop_time = 10.0", "stop_tme = 10.0"))
    assert main(["sweep", str(path), "--grid", "controller.gg1=0.1,0.2", "--stop-time", "0.3"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"pipo-cosim: error: {path} and the command line: 2 problems: [simulation]: unknown key 'stop_tme' (did you mean "
        "'stop_time'?) (stop_time set by --stop-time 0.3); every point (2): axis controller.gg1: 'controller' "
        "(PIPOController) has no parameter 'gg1' (did you mean 'g1'?)")


def test_a_files_problem_is_said_once_and_one_every_point_overrides_not_at_all(fmu_dir, tmp_path, capsys):
    """A parameter the controller does not have, beside an axis on the same instance: said
    once, not again for each point (whose message notes the axis). A step size too long for
    the Tustin filters (omega1 T >= pi, components.pipo.discretise) that every point
    replaces is no point's problem: the sweep is accepted; one point that keeps a bad
    value is named alone."""
    text = Path(load_scenario("sdof-paper").source).read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("zeta_f = 0.3 }", "zeta_f = 0.3, gg = 2 }"))
    assert main(["sweep", str(bad), "--grid", "controller.g1=0.1,0.2", "--stop-time", "0.3"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"pipo-cosim: error: {bad}: instances.controller.parameters.gg: 'controller' (PIPOController) has no "
        "parameter 'gg' (did you mean 'g1'?)")
    slow = tmp_path / "slow.toml"
    slow.write_text(text.replace("step_size = 1e-3", "step_size = 0.2"))
    check_spec(SweepSpec(str(slow), [parse_axis("controller.step_size", "0.01,0.02", "--grid")], "0.3"))   # accepted
    with pytest.raises(InputError) as err:
        check_spec(SweepSpec(str(slow), [parse_axis("controller.step_size", "0.01,0.2", "--grid")], "0.3"))
    assert len(err.value.problems) == 1 and err.value.problems[0].startswith(
        "point 2 of 2 (controller.step_size = 0.2): axis controller.step_size = 0.2: T = 0.2 s is too long")


def test_a_sweep_files_scenario_and_stop_time_are_its_own(fmu_dir, tmp_path, capsys, monkeypatch):
    """A sweep file's scenario path is read from the sweep file's folder, not the current
    one; its stop time is named by the file in a message, which is blamed on it."""
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sdof-paper.toml").write_text(Path(load_scenario("sdof-paper").source).read_text())
    (tmp_path / "sub" / "sw.toml").write_text('scenario = "sdof-paper.toml"\n[axes]\n"controller.g1" = [0.1, 0.2]\n')
    assert main(["sweep", "--file", "sub/sw.toml"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "pipo-cosim: error: sub/sw.toml: scenario: 'sdof-paper.toml' is not in sub/ (a path is read from the sweep "
        "file's folder; the built-in 'sdof-paper' is named without a folder or .toml)")
    (tmp_path / "sub" / "sw.toml").write_text('scenario = "../sdof-paper.toml"\nstop_time = "500 kg"\n[axes]\n'
                                              '"controller.gg1" = [0.1, 0.2]\n')
    assert main(["sweep", "--file", "sub/sw.toml"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "pipo-cosim: error: sub/sw.toml: 2 problems: stop_time = '500 kg': expected seconds: a "
        "number, 'a/b', '10 ms' or '250 us', got '500 kg'; every point (2): axis controller.gg1: 'controller' "
        "(PIPOController) has no parameter 'gg1' (did you mean 'g1'?)")


def test_a_sweep_files_scenario_gives_way_to_the_one_typed(fmu_dir, tmp_path, capsys, monkeypatch):
    """A scenario on the command line replaces the sweep file's, which is then not looked
    for; the file's stop time, clashing with a stop-time axis, is named by the file; an
    item that is not KEY=VALUE is said with the axes' problems."""
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub" / "sw.toml").write_text('scenario = "nowhere.toml"\nstop_time = 0.05\n[axes]\n'
                                              '"controller.g1" = [0.1, 0.2]\n')
    assert main(["sweep", "sdof-paper", "--file", "sub/sw.toml", "--out", "o"]) == 0
    assert main(["sweep", "sdof-paper", "--file", "sub/sw.toml", "--grid", "stop_time=0.2,0.3"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "pipo-cosim: error: sub/sw.toml: stop_time = 0.05: the axis stop_time sets the stop time too")
    assert main(["sweep", "sdof-paper", "--grid", "controller.g9=1,2", "--set", "foo", "--stop-time", "0.3"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "pipo-cosim: error: command line: 2 problems: --set foo: expected KEY=VALUE; every point (2): axis "
        "controller.g9: 'controller' (PIPOController) has no parameter 'g9' (did you mean 'g1'?)")


def test_an_axis_value_given_twice_or_a_range_of_one_is_refused():
    with pytest.raises(InputError, match=r"--grid controller\.g1: 0\.1 given more than once: each point would run "
                                         "twice"):
        parse_axis("controller.g1", "0.1,0.2,0.1", "--grid controller.g1")
    with pytest.raises(InputError, match=r"'0\.1:0\.2:1' has COUNT 1, which is START alone"):
        parse_axis("controller.g1", "0.1:0.2:1", "--grid controller.g1")
    assert parse_axis("controller.g1", "0.1:0.1:1", "--grid controller.g1").values == (0.1,)
    with pytest.raises(InputError, match=r"--grid controller\.step_size: '1 ms' and 0\.001 are one time: each "
                                         "point would run twice"):
        parse_axis("controller.step_size", "1 ms,0.001,2 ms", "--grid controller.step_size")
    with pytest.raises(InputError, match=r"'1 ms' and 0\.001; '700 Hz' and '1/700' are one time each"):
        parse_axis("controller.step_size", "1 ms,0.001,700 Hz,1/700", "--grid controller.step_size")
    with pytest.raises(InputError, match=r"axes\.delay\(controller\.x\): '10 ms' and 0\.01 are one time"):
        parse_axis("delay(controller.x)", ["10 ms", 0.01], "axes.delay(controller.x)")
    assert len(parse_axis("controller.step_size", "1 ms,2 ms", "--grid controller.step_size").values) == 2


def test_a_name_both_an_axis_and_a_fixed_override_is_misspelt_once(fmu_dir, capsys):
    """The clash is said, and the misspelt name once, by the axis (not also by --set)."""
    assert main(["sweep", "sdof-paper", "--grid", "controller.gg1=0.1,0.2", "--set", "controller.gg1=1",
                 "--stop-time", "0.3"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "pipo-cosim: error: command line: 2 problems: axis controller.gg1 is also given as a fixed override (set "
        "controller.gg1); every point (2): axis controller.gg1: 'controller' (PIPOController) has no parameter 'gg1' "
        "(did you mean 'g1'?)")


def test_a_rerun_with_every_point_done_runs_none_and_names_the_files(latency_sweep, capsys):
    out, _ = latency_sweep
    assert main(["sweep", "sdof-paper", "--grid", "delay(controller.x)=0:0.05:8", "--stop-time", "1",
                 "--out", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == (f"sweep of sdof-paper: 8 points, 8 already in {out / 'sweep.csv'}, none to run: its tables "
                        "and figures are written again")
    assert lines[-1] == f"8 rows (0 not complete) in {out}: sweep.csv, sweep.json, sweep.md, damping_vs_delay.png"
    assert len(_rows(out)) == 8


def test_one_value_typed_two_ways_on_an_axis_is_refused(fmu_dir, tmp_path, capsys):
    """'10 %' of g1 (unit "-") is 0.1, and '5 mm' of x1_start (m) is 0.005: given beside the
    plain number each would run its points twice; said with the value in the FMU's unit, and
    blamed on the sweep file its axis came from. Two values that differ run."""
    from orchestrator.cli import main
    assert main(["sweep", "sdof-paper", "--grid", "controller.g1=10 %,0.1,0.2", "--grid",
                 "plant.x1_start=5 mm,0.005", "--stop-time", "0.05", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "pipo-cosim: error: command line: 2 problems: axis controller.g1: '10 %' and 0.1 are one value (0.1): each "
        "point would run twice; axis plant.x1_start: '5 mm' and 0.005 are one value (0.005 m): each point would run "
        "twice")
    sweep_file = tmp_path / "sw.toml"
    sweep_file.write_text('scenario = "sdof-paper"\nstop_time = 0.05\n[axes]\n"controller.g1" = ["20 %", 0.2]\n')
    assert main(["sweep", "--file", str(sweep_file), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"pipo-cosim: error: {sweep_file}: axis controller.g1: '20 %' and 0.2 are one value (0.2): each point "
        "would run twice")
    assert main(["sweep", "sdof-paper", "--grid", "controller.g1=10 %,0.2", "--stop-time", "0.05",
                 "--out", str(tmp_path / "o")]) == 0


def test_axis_values_typed_with_units_are_tabled_and_drawn_as_numbers(fmu_dir, tmp_path):
    """'20 %' of g1 (unit "-") runs, and is written to sweep.csv and sweep.md, as 0.2; a step
    of '500 Hz' as 0.002 s: the table holds numbers, so its figures can draw them."""
    import csv
    from orchestrator.cli import main
    out = tmp_path / "o"
    assert main(["sweep", "sdof-paper", "--grid", "controller.g1=0.05,20 %", "--grid",
                 "controller.step_size=1 ms,500 Hz", "--stop-time", "0.2", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert sorted({r["controller.g1"] for r in rows}) == ["0.05", "0.2"]
    assert sorted({r["controller.step_size"] for r in rows}) == ["0.001", "0.002"]
    assert "| 0.2 |" in (out / "sweep.md").read_text()
    assert parse_axis("controller.step_size", "1 ms,500 Hz", "--grid").values == ("1 ms", "500 Hz")   # run as typed


def test_axis_values_a_study_reads_or_of_another_type_run_as_typed_at_every_point(fmu_dir, tmp_path):
    """'mode:1' is the plant's mode at each point (k1 swept beside it: a number per point,
    never one for all); an Integer typed as text ('1', '3') runs; a time typed off the time
    resolution is still snapped with a warning."""
    import csv
    from orchestrator.cli import main
    out = tmp_path / "o"
    assert main(["sweep", "sdof-paper", "--grid", "controller.omega1=mode:1", "--grid", "plant.k1=300,500",
                 "--stop-time", "1", "--out", str(out)]) == 0      # the fit's window: a period of mode 1 or more
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert sorted(r["controller.omega1"] for r in rows) == ["mode:1", "mode:1"]
    damping = {r["plant.k1"]: float(r["modal_damping"]) for r in rows}
    assert len(set(damping.values())) == 2           # each point its own mode (a shared number differs)
    sweep_file = tmp_path / "sw.toml"
    sweep_file.write_text('scenario = "sdof-paper"\nstop_time = 0.2\n[axes]\n"controller.ma_window" = ["1", "3"]\n')
    assert main(["sweep", "--file", str(sweep_file), "--out", str(tmp_path / "o2")]) == 0
    assert all(r["status"] == "complete" for r in csv.DictReader((tmp_path / "o2" / "sweep.csv").open()))


def test_a_sweep_files_unknown_key_is_said_with_its_axes_problems(fmu_dir, tmp_path, capsys):
    """stop_tim for stop_time in a sweep file is said in the same line as a misspelt axis,
    found against the FMUs (it stopped the check before); with the command line's axis too."""
    from orchestrator.cli import main
    sweep_file = tmp_path / "sw.toml"
    sweep_file.write_text('scenario = "sdof-paper"\nstop_tim = 1\n[axes]\n"controller.g9" = [0.1, 0.2]\n')
    assert main(["sweep", "--file", str(sweep_file), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"pipo-cosim: error: {sweep_file}: 2 problems: unknown key 'stop_tim' (did you mean 'stop_time'?); every "
        "point (2): axis controller.g9: 'controller' (PIPOController) has no parameter 'g9' (did you mean 'g1'?)")
    sweep_file.write_text('scenario = "sdof-paper"\nstop_tim = 1\n[axes]\n"controller.g1" = [0.1, 0.2]\n')
    assert main(["sweep", "--file", str(sweep_file), "--grid", "plant.k9=1,2", "--out", str(tmp_path / "o")]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith(f"pipo-cosim: error: {sweep_file} and the command line: 2 problems: {sweep_file}: "
                           "unknown key 'stop_tim'") and "axis plant.k9" in line


def test_a_value_with_a_colon_keeps_its_axis_name_and_a_range_in_a_list_is_refused(fmu_dir, tmp_path, capsys):
    """'mode:1' on a misspelt axis: the problem every point shares names the axis whole; a
    range written inside a list is said to be one value, with how to write the range."""
    from orchestrator.cli import main
    assert main(["sweep", "sdof-paper", "--grid", "controller.omega9=mode:1,mode:2", "--stop-time", "0.05"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "pipo-cosim: error: command line: 2 problems: every point (2): axis controller.omega9: 'controller' "
        "(PIPOController) has no parameter 'omega9' (did you mean 'omega1'?); point 2 of 2 (controller.omega9 = "
        "mode:2): axis controller.omega9 = mode:2: 'mode:2': 'plant' has 1 mode(s)")
    with pytest.raises(InputError, match=r"axes\.delay\(controller\.x\): '0:10ms:2' in a list is one value, not a "
                                         r"range: write the range alone"):
        parse_axis("delay(controller.x)", ["0:10ms:2"], "axes.delay(controller.x)")


def test_a_sweep_files_unknown_key_is_said_with_a_scenario_or_command_line_that_fails(fmu_dir, tmp_path, capsys):
    """The sweep file's unknown key is not lost where its scenario cannot be read, or where a
    --grid item is malformed: said in the one line, each problem named by whose it is."""
    from orchestrator.cli import main
    (tmp_path / "broken.toml").write_text("[simulation\n")
    sweep_file = tmp_path / "sw.toml"
    sweep_file.write_text('scenario = "broken.toml"\nstoptime = 0.2\n[axes]\n"controller.g1" = [0.1, 0.2]\n')
    assert main(["sweep", "--file", str(sweep_file)]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"{sweep_file}: unknown key 'stoptime' (did you mean 'stop_time'?)" in line
    assert f"{tmp_path / 'broken.toml'}: not valid TOML" in line
    sweep_file.write_text('scenario = "sdof-paper"\nstoptime = 0.2\n[axes]\n"controller.g1" = [0.1, 0.2]\n')
    assert main(["sweep", "--file", str(sweep_file), "--grid", "bogus"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"pipo-cosim: error: {sweep_file} and the command line: 2 problems: {sweep_file}: unknown key 'stoptime' "
        "(did you mean 'stop_time'?); --grid 'bogus': expected AXIS=VALUES")


def test_a_sweep_resumed_with_its_axes_in_another_order_is_told_so():
    """The same --grid axes typed in the other order: said as such, not as a list of columns."""
    from orchestrator.studies.sweep_table import _columns_differ, columns
    g1, delay = parse_axis("controller.g1", "0.1,0.2", "x"), parse_axis("delay(controller.x)", "0,0.01", "x")
    assert _columns_differ(columns([g1, delay]), [delay, g1]) == (
        "its axes are the same in another order (controller.g1, delay(controller.x); this sweep's: "
        "delay(controller.x), controller.g1)")
    assert _columns_differ(columns([g1]), [delay]).startswith("its columns are point, controller.g1")


def test_a_refused_sweep_says_each_problem_once_and_blames_the_axis_that_set_it(fmu_dir, tmp_path, capsys):
    """An axis in the sweep file and on --grid: that clash alone (a second problem read
    "0.1 and 0.2 are one value (0.3)", the grid's value under the file's); a step of 0 beside
    a delay axis that names no connection: the step's problem is not "set by" the delay
    axis (its own label, holding "0", was taken for a key)."""
    both = tmp_path / "both.toml"
    both.write_text('scenario = "sdof-paper"\nstop_time = 1.0\n[axes]\n"controller.g1" = [0.1, 0.2]\n')
    assert main(["sweep", "--file", str(both), "--grid", "controller.g1=0.3", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(": axis 'controller.g1' appears more than once") and "one value" not in err
    blame = tmp_path / "blame.toml"
    blame.write_text('scenario = "sdof-paper"\nstop_time = 1.0\n[axes]\n"controller.step_size" = [1e-3, 0]\n'
                     '"delay(controller.y)" = [0.0]\n')
    assert main(["sweep", "--file", str(blame), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "axis controller.step_size = 0: must be > 0 s, got 0" in err and "set by axis delay" not in err


def test_a_sweep_warns_of_the_gains_its_points_run_not_the_base_value(fmu_dir, tmp_path):
    """The linear analysis' warnings were taken from the base scenario alone: g1 = 1.2 in the
    file warned though every point ran g1 = 0.1 or 0.2, and a swept 1.5 warned of nothing."""
    warnings, _, _ = check_spec(_spec(("controller.g1", "0.5,1.5")))
    assert any(w.startswith("axis controller.g1 = 1.5: 1.5 is outside the PIPO stability range") for w in warnings)
    text = Path(builtin.scenario_source("sdof-paper")).read_text()
    assert "g1 = 0.1," in text
    (tmp_path / "g12.toml").write_text(text.replace("g1 = 0.1,", "g1 = 1.2,"))
    spec = SweepSpec(str(tmp_path / "g12.toml"), [parse_axis("controller.g1", "0.1,0.2", "controller.g1")], "2")
    assert not [w for w in check_spec(spec)[0] if "outside the PIPO stability range" in w]

"""The paper's cases with the real FMUs: MDOF, experiments, "mode:N", analyze, the paper command."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from orchestrator import load_scenario, simulate
from orchestrator.api import System
from orchestrator.cli import main
from orchestrator.cosim.errors import InputError
from orchestrator.pipo.linear import loop_model
from orchestrator.pipo.stability import chain_natural_frequencies, modal_table


def _chain(name):
    with System(load_scenario(name)) as system:
        model = loop_model(system.scn, system.loaded)
        return system.scn, model


def test_mode_targets_resolve_to_the_chain_frequencies(fmu_dir):
    scn, model = _chain("mdof-paper")
    w = chain_natural_frequencies(model.m, model.k)
    params = scn.instances["controller"].parameters
    assert params["omega1"] == pytest.approx(w[0], rel=1e-12)
    assert params["omega2"] == pytest.approx(w[1], rel=1e-12)
    assert scn.resolved_targets["controller.omega2"][0] == "mode:2"


def test_bad_mode_targets_are_all_reported(fmu_dir):
    scn = load_scenario("mdof-paper", set={"controller.omega1": "mode:4", "controller.omega2": "mode:x",
                                           "controller.omega3": "mode:1@plnt"})
    with pytest.raises(InputError) as err:
        System(scn)
    text = "\n".join(err.value.problems)
    assert "omega1" in text and "has 3 mode(s)" in text
    assert "omega2" in text and "'mode:N'" in text
    assert "omega3" in text and "did you mean 'plant'" in text
    assert len(err.value.problems) == 3 and "expected a Real" not in text     # each said once, not again as a type


def test_a_plant_value_that_did_not_convert_is_said_once_not_again_by_its_modes(fmu_dir):
    """k1 = '4 kN' (not N/m) is said by the unit check; the controller's 'mode:N' targets,
    which the plant's modes would give, add no problem of their own (no Python error text)."""
    scn = load_scenario("mdof-paper", set={"plant.k1": "4 kN"})
    with pytest.raises(InputError) as err:
        System(scn)
    assert len(err.value.problems) == 1 and "'4 kN' does not convert to N/m" in err.value.problems[0]


def test_experiment_plants_have_the_papers_frequencies(fmu_dir):
    # paper Sec. 3: 3.2 Hz, damping 0.033; Sec. 6: 1.3 and 5.3 Hz, damping 0.021
    for name, freqs, zeta in (("sdof-experiment", [3.2], 0.033), ("mdof-experiment", [1.3, 5.3], 0.021)):
        _, model = _chain(name)
        modes = modal_table(model.state_matrix(False))
        assert [round(m.frequency_hz, 2) for m in modes] == freqs
        for m in modes:
            assert m.damping_ratio == pytest.approx(zeta, abs=2e-4)


@pytest.fixture(scope="module")
def mdof_run(fmu_dir):
    return simulate(load_scenario("mdof-paper"))


def test_mdof_paper_agrees_with_the_monolithic_reference(mdof_run):
    s = mdof_run.summary
    assert s["status"] == "complete" and s["stable"]
    assert s["reference"]["max_abs_error"] < 0.005 * s["peak_abs"]
    for i in (1, 2, 3):
        err = np.max(np.abs(mdof_run[f"plant.x{i}"] - mdof_run.reference[f"plant.x{i}"]))
        assert err < 0.005 * np.max(np.abs(mdof_run.reference[f"plant.x{i}"]))


def test_mdof_paper_modal_fit_recovers_the_eigenvalues(mdof_run):
    """Each closed-loop mode that carries >= 5 % of x1 shows in the co-simulated response
    with the damping eq. (23)-(24) predicts (within 3 %: sampling at 1 ms moves it)."""
    theory = mdof_run.summary["theory"]
    fitted = [m for m in mdof_run.summary["modal_fit"]["modes"] if m["share"] >= 0.05]
    assert len(fitted) >= 4
    for m in fitted:
        th = min(theory["closed_loop_modes"], key=lambda t: abs(t["frequency_hz"] - m["frequency_hz"]))
        assert m["frequency_hz"] == pytest.approx(th["frequency_hz"], rel=0.01)
        assert m["damping_ratio"] == pytest.approx(th["damping_ratio"], rel=0.03)
    targeted = [c for c in theory["chain_modes"] if c["targeted"]]
    assert [c["mode"] for c in targeted] == [1, 2]
    assert targeted[0]["gain_factor"] >= 10


def test_dead_band_leaves_a_residual_vibration(fmu_dir):
    with_db = simulate(load_scenario("sdof-experiment"))
    without = simulate(load_scenario("sdof-experiment", set={"actuator.deadband": 0.0}))
    def rms(res, a, b):
        mask = (res.time >= a) & (res.time < b)
        return np.sqrt(np.mean(res["plant.x1"][mask] ** 2))
    assert rms(with_db, 5, 6) > 10 * rms(without, 5, 6)
    # without the dead band the vibration keeps decaying; with it, it stays (a limit cycle)
    assert rms(without, 5, 6) < 0.1 * rms(without, 4, 5)
    assert rms(with_db, 5, 6) > 0.3 * rms(with_db, 4, 5)
    # ...while the decay it leaves alone is the controlled one (paper 0.168, see paper.md)
    assert with_db.summary["damping_ratio"] > 3 * 0.033


def test_analyze_prints_verdict_routh_and_modes(fmu_dir, capsys):
    assert main(["analyze", "sdof-paper"]) == 0
    out = capsys.readouterr().out
    assert "verdict: STABLE" in out and "Routh-Hurwitz (eq. 8)" in out and "-0.01215 < g < 1" in out
    from orchestrator.pipo.delay import delay_margin
    from orchestrator.pipo.linear import LoopModel
    import re
    printed = float(re.search(r"delay margin .*?: ([\d.]+) ms", out).group(1))
    wn = 20.1
    expected = delay_margin(LoopModel([1.0], [wn ** 2], [0.02 * wn], [wn], [0.1], 0.3))["tau"] * 1e3
    assert printed == pytest.approx(expected, rel=1e-3)
    assert main(["analyze", "sdof-paper", "--set", "controller.g1=1.2", "--check"]) == 1
    assert "UNSTABLE" in capsys.readouterr().out
    assert main(["analyze", "mdof-paper", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["stable"] and len(rep["chain_modes"]) == 3


def test_run_warns_about_an_unstable_loop_and_still_runs(fmu_dir, tmp_path, capsys):
    rc = main(["run", "sdof-paper", "--set", "controller.g1=1.2", "--stop-time", "1", "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert "UNSTABLE" in captured.err
    assert rc == 0 and (tmp_path / "summary.json").is_file()
    assert json.loads((tmp_path / "summary.json").read_text())["stable"] is False


def test_paper_command(fmu_dir, tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "paper.csv", encoding="utf-8")))
    assert [r["case"] for r in rows] == ["SDOF numerical", "SDOF experiment", "MDOF numerical", "MDOF experiment"]
    sdof = rows[0]
    # the paper's SDOF numerical figures (Sec. 2, Fig. 5): 0.010 -> 0.107
    assert float(sdof["paper_uncontrolled"]) == 0.010 and float(sdof["paper_controlled"]) == 0.107
    assert float(sdof["cosim_uncontrolled"]) == pytest.approx(0.010, abs=0.002)
    assert float(sdof["cosim_controlled"]) == pytest.approx(0.107, abs=0.005)
    # theory: the least-damped root of eq. (8)
    roots = np.roots([1, 2 * 0.31 * 20.1, 2 * (1 + 2 * 0.9 * 0.003) * 20.1 ** 2, 2 * 0.9 * 0.31 * 20.1 ** 3,
                      0.9 * 20.1 ** 4])
    assert float(sdof["theory_controlled"]) == pytest.approx(min(-r.real / abs(r) for r in roots), rel=1e-6)
    for r in rows:
        assert r["note"] and float(r["cosim_controlled"]) > 2 * float(r["cosim_uncontrolled"])
    md = (tmp_path / "paper.md").read_text()
    for fig in ("fig02", "fig04", "fig05", "fig06", "fig10", "fig11", "fig13", "fig14", "fig15", "fig19", "fig20"):
        names = [p.name for p in tmp_path.glob(f"{fig}_*.png")]
        assert names and names[0] in md
    assert json.loads((tmp_path / "status.json").read_text())["complete"] is True
    assert not list(tmp_path.glob("*.part"))
    # every run the figures asked for is the plan's
    from orchestrator.studies.paper import run_plan
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == sorted(run_plan())


def test_paper_in_workers_is_the_paper_in_one_process(fmu_dir, tmp_path):
    """``make_paper`` with its runs in two worker processes and with all in this process:
    every file the same bytes (the figures, paper.md, paper.csv, each run's results.csv),
    each run's summary.json the same but for its timings."""
    from orchestrator.studies.paper import make_paper
    made = {}
    for workers in (2, 1):
        out = tmp_path / f"w{workers}"
        p = make_paper(out, log=None, workers=workers)
        assert not p.started            # every run started in a worker was taken by a figure
        made[workers] = {f.relative_to(out): f.read_bytes() for f in sorted(out.rglob("*")) if f.is_file()}
    assert made[1].keys() == made[2].keys() and len(made[1]) > 40
    for name, data in made[1].items():
        if name.name != "summary.json":
            assert data == made[2][name], name
            continue
        one, two = json.loads(data), json.loads(made[2][name])
        for s in (one, two):
            s.pop("wall_time_s")
            for e in s.get("expectations", []):
                e.pop("time_s")
        assert one == two, name


def test_a_stopped_paper_keeps_the_runs_its_workers_finished(fmu_dir, tmp_path, monkeypatch):
    """A stop while the figures wait: the runs the workers finished that no figure took are
    kept on disk (runs/KEY/summary.json), and the workers are ended."""
    import time
    from orchestrator.studies import paper
    taken = []

    def stopped(p):
        first = next(iter(p.started))
        while not p.started[first].done():
            time.sleep(0.05)
        taken.append(first)
        raise KeyboardInterrupt
    monkeypatch.setattr(paper, "_make", stopped)
    with pytest.raises(KeyboardInterrupt):
        paper.make_paper(tmp_path, log=None, workers=2)
    import multiprocessing
    assert multiprocessing.active_children() == []
    assert taken == ["sdof-paper"]
    assert json.loads((tmp_path / "runs" / "sdof-paper" / "summary.json").read_text())["status"] == "complete"
    assert json.loads((tmp_path / "status.json").read_text())["complete"] is False



def test_paper_refuses_isolate_with_workers(capsys, tmp_path):
    """``--isolate`` runs one co-simulation at a time: with ``--workers 2`` one line, exit 2."""
    assert main(["paper", "--isolate", "--workers", "2", "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--workers 2: with --isolate" in err[0]
    assert not (tmp_path / "p").exists()


def test_a_paper_over_an_earlier_one_leaves_none_of_its_files(fmu_dir, tmp_path, monkeypatch):
    """``paper --out`` a folder with an earlier paper in it: the files that paper's
    status.json lists, its table and its runs go before the new one starts, so a stopped
    new paper shows only what it made; a file of the user's stays."""
    from orchestrator.studies import paper
    (tmp_path / "runs" / "sdof-paper").mkdir(parents=True)
    (tmp_path / "runs" / "sdof-paper" / "summary.json").write_text("{}")
    (tmp_path / "fig99_old.png").write_bytes(b"old")
    (tmp_path / "paper.md").write_text("old")
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "status.json").write_text(json.dumps({"complete": True, "rows": 4, "figures": ["fig99_old.png"]}))

    def stopped(p):
        raise KeyboardInterrupt
    monkeypatch.setattr(paper, "_make", stopped)
    with pytest.raises(KeyboardInterrupt):
        paper.make_paper(tmp_path, log=None, workers=1)
    assert not (tmp_path / "fig99_old.png").exists() and not (tmp_path / "runs" / "sdof-paper").exists()
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert json.loads((tmp_path / "status.json").read_text()) == {"complete": False, "rows": 0, "figures": []}
    assert (tmp_path / "paper.md").read_text() != "old"          # the new, stopped paper's table


def test_clearing_an_earlier_paper_keeps_to_its_own_files(fmu_dir, tmp_path):
    """``Paper._clear_previous``: a status.json whose figures are not a list of plain names
    removes none of them; a run folder that is a link is unlinked, its target kept."""
    from orchestrator.studies.paper import Paper
    for name in ("a", "b", "keep.png"):
        (tmp_path / name).write_text("mine")
    target = tmp_path / "elsewhere"
    (target / "inside").mkdir(parents=True)
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "sdof-paper").symlink_to(target)
    (tmp_path / "status.json").write_text(json.dumps({"figures": "ab"}))
    Paper(tmp_path, log=None)
    assert all((tmp_path / n).read_text() == "mine" for n in ("a", "b", "keep.png"))
    (tmp_path / "status.json").write_text(json.dumps({"figures": ["../a", "/etc/passwd", "keep.png"]}))
    Paper(tmp_path, log=None)
    assert (tmp_path / "a").exists() and not (tmp_path / "keep.png").exists()
    assert not (tmp_path / "runs" / "sdof-paper").exists() and (target / "inside").is_dir()


@pytest.mark.parametrize("when", ["while a figure is drawn", "after the last figure"])
def test_a_stop_after_the_last_run_is_heard_and_the_paper_left_incomplete(tmp_path, monkeypatch, when):
    """After the last co-simulation only figures are made, where no stepping loop hears a
    stop: ``Paper._save`` and the end of ``make_paper`` do. The figure written is kept,
    listed in status.json, and the paper is marked incomplete."""
    from matplotlib.figure import Figure
    from orchestrator.cosim import interrupts
    from orchestrator.studies import paper

    def last_figures(p):
        fig = Figure()
        fig.add_subplot().plot([0.0, 1.0])
        if when == "while a figure is drawn":
            interrupts.requested = True
        p._save(fig, "last.png", "the last figure")
        interrupts.requested = True

    monkeypatch.setattr(paper, "_make", last_figures)
    monkeypatch.setattr(interrupts, "requested", False)
    with pytest.raises(KeyboardInterrupt):
        paper.make_paper(tmp_path, log=lambda line: None, workers=1)
    status = json.loads((tmp_path / "status.json").read_text())
    assert status["complete"] is False and status["figures"] == ["last.png"] and (tmp_path / "last.png").is_file()

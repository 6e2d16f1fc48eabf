"""``pipo-cosim paper``: the paper's figures and results table, from co-simulations of the FMUs.

Every figure is drawn from runs of the FMUs with the theory beside it; the table puts the
paper's numbers (``PAPER_CASES``, the only numbers typed in here, from its results table)
next to the co-simulation's decrement and modal fit and the eigenvalue theory, with a
sentence where they differ, built from the computed numbers. Figures and run summaries are
written as they complete, so an interrupt or a fault keeps what was done; ``paper.md`` and
``paper.csv`` are written at the end (or with the rows done so far on an interrupt).

The co-simulations are named once (``run_plan``: a key, a scenario, its overrides). With
more than one worker they all start at once in worker processes (``pool.Workers``), in
the order the figures need them, while this process draws each figure as its runs come in.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..pipo.builtin import fmu_dir
from ..pipo.roles import loop_delay_of
from .common import load_scenario, open_system as System, simulate
from .pool import Workers
from ..cosim import interrupts
from ..cosim.errors import SimulationError
from ..cosim.figures import new_figure, save_figure
from ..cosim.fmu_access import FmuInstance, install_pythonfmu_guard, open_fmu
from ..pipo.linear import LoopModel, loop_model
from ..cosim.results import atomic_text, write_csv, write_summary
from ..pipo.stability import chain_mode_shapes, chain_natural_frequencies
from ..pipo.theory import analyze_model


@dataclass(frozen=True)
class PaperCase:
    key: str
    title: str
    scenario: str
    figure: str
    uncontrolled: float    # the paper's damping factors (results table, Sec. 2-6)
    controlled: float
    experiment: bool = False
    theory_modes: tuple = (1,)   # chain modes the paper's decrement measures


PAPER_CASES = (
    PaperCase("sdof-numerical", "SDOF numerical", "sdof-paper", "Fig. 5-6", 0.010, 0.107),
    PaperCase("sdof-experiment", "SDOF experiment", "sdof-experiment", "Fig. 10-11", 0.033, 0.168, True),
    PaperCase("mdof-numerical", "MDOF numerical", "mdof-paper", "Fig. 13-15", 0.007, 0.068, theory_modes=(1, 2)),
    PaperCase("mdof-experiment", "MDOF experiment", "mdof-experiment", "Fig. 19-20", 0.021, 0.111, True),
)

FIG2_ZETAS = (0.1, 0.3, 0.5, 0.7, 1.0)     # Fig. 2: "various zf", wn = 1 rad/s, g = 0.1
FIG4_GAINS = (0.1, 0.3, 0.5, 0.8)          # Fig. 4: "various gains", zf = 0.3


class Paper:
    """Runs, figures and table of one ``pipo-cosim paper`` call."""

    def __init__(self, out: Path, log=print, simulate_fn=None):
        self.out = Path(out)
        self.log = log or (lambda *a: None)
        self.simulate = simulate_fn or simulate   # ``run --isolate``'s child-process runner, say
        self.plan = run_plan()
        self.runs: dict = {}
        self.started: dict = {}                   # key -> the future of a run in a worker
        self.rows: list = []
        self.figures: list = []
        cleared = self._clear_previous()
        if cleared:
            self.log(f"  cleared the previous paper in {self.out} ({cleared} of its files and run folders)")
        (self.out / "runs").mkdir(parents=True, exist_ok=True)

    def _clear_previous(self) -> int:
        """The files of an earlier paper in ``out`` (its status.json names its figures; its
        runs are the plan's), removed so that none is taken for this one's; others stay.
        How many files and run folders were removed."""
        try:
            figures = json.loads((self.out / "status.json").read_text()).get("figures")
        except (OSError, ValueError, AttributeError):
            return 0
        if not isinstance(figures, list):
            return 0
        import shutil
        names = [n for n in figures if isinstance(n, str) and n and Path(n).name == n]     # plain names here
        gone = 0
        for f in [self.out / n for n in names + ["paper.md", "paper.csv", "status.json"]]:
            if f.is_file() and not f.is_symlink():
                f.unlink()
                gone += 1
        for key in self.plan:
            folder = self.out / "runs" / key
            if folder.is_symlink():
                folder.unlink()
                gone += 1
            elif folder.is_dir():
                shutil.rmtree(folder)
                gone += 1
        return gone

    # ------------------------------------------------------------ runs
    def start_all(self, pool) -> None:
        """Every planned run handed to ``pool`` (a ``pool.Workers``), in the plan's order."""
        from components.build import ensure_built
        ensure_built(fmu_dir())                  # here, once: the workers only read them
        for key, (scenario, overrides) in self.plan.items():
            self.started[key] = pool.submit(planned_run, scenario, overrides)

    def run(self, key: str):
        """The planned run ``key`` (``run_plan``), co-simulated once: in a worker if it was
        started there, else here; its summary and main signals kept on disk."""
        if key in self.runs:
            return self.runs[key]
        scenario, overrides = self.plan[key]
        scn = load_scenario(scenario, **overrides)
        result = self._from_worker(key, scenario) if key in self.started else self.simulate(scn, build=True)
        if result.summary["status"] == "interrupted":
            raise KeyboardInterrupt
        if not result.complete:
            raise SimulationError(f"paper: run '{key}' ({scenario}) ended {result.summary['status']}: "
                                  f"{result.summary.get('error')}")
        self._keep(key, result)
        self.runs[key] = (scn, result)
        self.log(f"  run {key:<36} damping {_f(result.summary['damping_ratio'])}  "
                 f"({result.summary['wall_time_s']:.1f} s)")
        return scn, result

    def _keep(self, key: str, result) -> None:
        """runs/KEY/results.csv (the floors' displacements, u and u_cmd) and summary.json."""
        folder = self.out / "runs" / key
        folder.mkdir(parents=True, exist_ok=True)
        keep = {k: v for k, v in result.signals.items() if k.startswith("plant.x") or k.endswith((".u", ".u_cmd"))}
        write_csv(folder / "results.csv", result.time, keep)
        write_summary(folder / "summary.json", result.summary)

    def keep_finished(self) -> list:
        """On a stop or a fault: the runs the workers finished that no figure took yet, kept
        on disk as ``run`` keeps them; their keys."""
        kept = []
        for key, future in list(self.started.items()):
            if future.done() and not future.cancelled() and future.exception() is None:
                result = future.result()
                if result.complete:
                    self._keep(key, result)
                    kept.append(key)
        return kept

    def _from_worker(self, key: str, scenario: str):
        """The Result of the run ``key`` started in a worker, waited for with stop requests
        heard (the run stays in ``started`` until it is taken, for ``keep_finished``). Its
        errors are raised as they were; a worker process that died is a failed run."""
        from concurrent.futures import TimeoutError as Pending
        from concurrent.futures.process import BrokenProcessPool
        future = self.started[key]
        while True:
            interrupts.check()
            try:
                result = future.result(timeout=0.2)
                break
            except Pending:
                continue
            except BrokenProcessPool:
                raise SimulationError(f"paper: run '{key}' ({scenario}): a worker process died (a crashed FMU, in "
                                      "this run or another one of that worker); pipo-cosim paper --isolate "
                                      "runs each in a child process of its own") from None
        del self.started[key]
        return result

    def theory(self, scenario: str, ideal: bool = False, **overrides) -> tuple:
        """(LoopModel, report) of a scenario; ``ideal`` replaces a servo by the ideal actuator."""
        with System(load_scenario(scenario, **overrides)) as system:
            model = loop_model(system.scn, system.loaded, loop_delay_of(system) or 0.0)
        if ideal:
            model = dataclasses.replace(model, actuator=None)
        return model, analyze_model(model, scenario)

    # ------------------------------------------------------------ figures
    def _save(self, fig, name: str, caption: str) -> None:
        save_figure(fig, self.out / name)
        self.figures.append((name, caption))
        self.log(f"  wrote {name}")
        interrupts.check()       # a stop heard here too: after the last run only figures are made

    @staticmethod
    def _bode():
        """A magnitude-over-phase figure: (fig, magnitude axes, phase axes)."""
        fig, (am, ph) = new_figure(2, 1, size=(8, 6.5), sharex=True)
        return fig, am, ph

    def _save_bode(self, fig, am, ph, ylabel, title, xlabel, name, caption, legend_size=None):
        am.set_ylabel(ylabel)
        am.set_title(title)
        am.legend(fontsize=legend_size)
        ph.set_ylabel("phase (deg)")
        ph.set_xlabel(xlabel)
        self._save(fig, name, caption)

    def fig2(self):
        """PIPO filter Bode (eq. 5) for several zf; markers: the controller FMU's own
        response, measured from its unit-sample response at T = 10 ms."""
        w = np.logspace(-1, 1, 400)
        fig, am, ph = self._bode()
        period, n = 0.01, 12000
        wm = np.logspace(-1, 1, 13)
        for zf in FIG2_ZETAS:
            model = LoopModel([1.0], [1.0], [0.0], [1.0], [0.1], zf)
            h = model.controller_response(w)
            line, = am.loglog(w, np.abs(h), label=f"zf = {zf:g}")
            ph.semilogx(w, np.degrees(np.angle(h)), color=line.get_color())
            y = controller_unit_sample_response(dict(omega1=1.0, g1=0.1, zeta_f=zf), period, n)
            hm = np.array([np.sum(y * np.exp(-1j * wi * period * np.arange(n))) for wi in wm])
            am.loglog(wm, np.abs(hm), "o", ms=4, color=line.get_color())
            ph.semilogx(wm, np.degrees(np.angle(hm)), "o", ms=4, color=line.get_color())
        self._save_bode(fig, am, ph, "|U/X|", "Fig. 2: PIPO filter, wn = 1 rad/s, g = 0.1 (lines eq. 5, dots: "
                        "controller FMU)", "frequency (rad/s)", "fig02_pipo_filter.png", "PIPO filter magnitude and phase (eq. 5) for several zf; "
                   "dots are the PIPOController FMU's measured response (unit-sample response, T = 10 ms).")

    def fig4(self):
        """SDOF closed loop x/(d/k) for several g; markers from co-simulated impulse responses."""
        wn, zeta = 20.1, 0.01
        w = wn * np.logspace(-0.6, 0.6, 500)
        wm = wn * np.logspace(-0.5, 0.5, 15)
        fig, am, ph = self._bode()
        for g in (0.0,) + FIG4_GAINS:
            model = LoopModel([1.0], [wn ** 2], [2 * zeta * wn], [wn], [g], 0.3)
            h = model.closed_loop_response(w) * wn ** 2          # x / (d/k), eq. (7)-(8)
            line, = am.loglog(w / wn, np.abs(h), label=f"g = {g:g}")
            ph.semilogx(w / wn, np.degrees(np.angle(h)), color=line.get_color())
            if g > 0:
                _, res = self.run(f"fig4-g{g:g}")
                hm = wn ** 2 * _impulse_frf(res.time, res["plant.x1"], wm)   # v1_start = 1 m/s on 1 kg
                am.loglog(wm / wn, np.abs(hm), "o", ms=4, color=line.get_color())
                ph.semilogx(wm / wn, np.degrees(np.angle(hm)), "o", ms=4, color=line.get_color())
        self._save_bode(fig, am, ph, "|X / (D/k)|", "Fig. 4: SDOF closed loop, wn = 20.1 rad/s, zeta = 0.01, "
                        "zf = 0.3 (dots: co-simulation)", "frequency / wn", "fig04_sdof_closed_loop.png", "SDOF closed-loop response x/(d/k) for several gains "
                   "(eq. 7-8); dots from the co-simulated impulse responses (g = 0: theory only, its "
                   "10 s record is too short for the lightly damped plant).")

    def fig_time(self, name, title, caption, panels):
        """Time plots: ``panels`` = [(ylabel, [(label, t, y, style)])]."""
        fig, axes = new_figure(len(panels), 1, size=(9, 2.6 * len(panels) + 0.8), sharex=True, squeeze=False)
        for ax, (ylabel, curves) in zip(axes[:, 0], panels):
            for label, t, y, style in curves:
                ax.plot(t, y, style, lw=1.0 if "--" in style else 1.3, label=label)
            ax.set_ylabel(ylabel)
            ax.legend(loc="upper right", fontsize=8)
        axes[0, 0].set_title(title)
        axes[-1, 0].set_xlabel("time (s)")
        self._save(fig, name, caption)

    def fig13(self, model_open, model_closed, res):
        w = np.logspace(np.log10(2.0), np.log10(30.0), 800)
        wm = np.logspace(np.log10(2.5), np.log10(25.0), 25)
        fig, am, ph = self._bode()
        for label, model, style in (("uncontrolled", model_open, "-"), ("controlled", model_closed, "-")):
            h = model.closed_loop_response(w)
            line, = am.loglog(w / (2 * np.pi), np.abs(h), style, label=f"{label} (theory)")
            ph.semilogx(w / (2 * np.pi), np.degrees(np.unwrap(np.angle(h))), style, color=line.get_color())
        hm = _impulse_frf(res.time, res["plant.x1"], wm)        # v1_start = 1 m/s on m1 = 1 kg
        am.loglog(wm / (2 * np.pi), np.abs(hm), "o", ms=4, color="C2", label="controlled (co-simulation)")
        ph.semilogx(wm / (2 * np.pi), np.degrees(np.unwrap(np.angle(hm))), "o", ms=4, color="C2")
        self._save_bode(fig, am, ph, "|X1 / D1| (m/N)", "Fig. 13: 3-DOF chain, x1 per force on floor 1",
                        "frequency (Hz)", "fig13_mdof_bode.png", "MDOF magnitude and phase x1/d1, uncontrolled and under SIMO PIPO "
                   "control (theory, eq. 23-24); dots from the co-simulated impulse response.")

    def fig_sampled(self):
        """Loop phase near the target for several controller periods (sampling's cost)."""
        fig, am, ph = self._bode()
        wn = 20.1
        w = wn * np.logspace(-0.4, 0.4, 400)
        base = LoopModel([1.0], [wn ** 2], [2 * 0.01 * wn], [wn], [0.1], 0.3)
        l0 = base.loop_response(w)
        am.semilogx(w / wn, np.abs(l0), "k", label="continuous")
        ph.semilogx(w / wn, np.degrees(np.angle(l0)), "k")
        for period in (1e-3, 5e-3, 10e-3):
            with System(load_scenario("sdof-paper", steps={"controller": period})) as system:
                model = loop_model(system.scn, system.loaded, loop_delay_of(system) or 0.0)
            ls = model.loop_response(w, sampled=True)
            am.semilogx(w / wn, np.abs(ls), "--", label=f"T = {period * 1e3:g} ms, loop delay "
                        f"{model.loop_delay * 1e3:.3g} ms")
            ph.semilogx(w / wn, np.degrees(np.angle(ls)), "--")
        ph.axvline(1.0, color="grey", lw=0.5)
        self._save_bode(fig, am, ph, "|L| (loop gain)", "Sampled loop L = H P at the controller's period (sdof-paper)",
                        "frequency / wn", "fig_sampled_loop.png", "The SDOF loop L = H P continuous and with the digital controller "
                   "(Tustin pre-warped at wn) at T = 1, 5, 10 ms including the schedule's loop delay.", legend_size=8)

    # ------------------------------------------------------------ table
    def case_row(self, case: PaperCase, scn, ctrl, unctrl, theory_rep, ideal_rep=None, extra=None) -> dict:
        s, su = ctrl.summary, unctrl.summary
        fit = s["modal_fit"]
        targeted = [cm for cm in theory_rep["chain_modes"] if cm["mode"] in case.theory_modes]
        th_c = min(cm["closed_loop_damping"] for cm in targeted)
        th_o = min(cm["open_loop_damping"] for cm in targeted)
        row = {
            "case": case.title, "figure": case.figure, "scenario": case.scenario,
            "paper_uncontrolled": case.uncontrolled, "paper_controlled": case.controlled,
            "cosim_uncontrolled": su["damping_ratio"], "cosim_controlled": s["damping_ratio"],
            "modal_fit_controlled": fit["dominant_damping"],
            "theory_uncontrolled": th_o, "theory_controlled": th_c,
            "peaks_controlled": s["analysis"]["peaks_used"],
        }
        row["note"] = self._note(case, row, scn, ctrl, unctrl, theory_rep, ideal_rep, extra or {})
        self.rows.append(row)
        return row

    def _note(self, case, row, scn, ctrl, unctrl, rep, ideal_rep, extra) -> str:
        s = ctrl.summary
        parts = []
        diff = (row["cosim_controlled"] - case.controlled) / case.controlled
        parts.append(f"Co-simulation {row['cosim_controlled']:.3f} against the paper's {case.controlled:.3f} "
                     f"({diff:+.0%}); decrement over {s['analysis']['peaks_used']} positive peaks from "
                     f"{s['analysis']['start']:g} s, down to {scn.analysis_peak_floor:.0%} of the largest.")
        osc = [m for m in s["modal_fit"]["modes"] if m["share"] >= 0.05]
        if len(osc) > 1:
            listing = ", ".join(f"{m['damping_ratio']:.3f} at {m['frequency_hz']:.2f} Hz ({m['share']:.0%})" for m in osc)
            parts.append(f"The response carries {len(osc)} modes ({listing}, modal fit), so the raw decrement "
                         f"mixes them.")
        chain = rep["chain_modes"]
        untargeted = [cm for cm in chain if not cm["targeted"]]
        for cm in untargeted:
            near = [m for m in osc if abs(m["frequency_hz"] - cm["natural_hz"]) < 0.1 * cm["natural_hz"]]
            if near:
                parts.append(f"The untargeted mode {cm['mode']} ({cm['natural_hz']:.2f} Hz, damping "
                             f"{cm['closed_loop_damping']:.3f} in theory) carries {near[0]['share']:.0%} of x1 and "
                             f"sets the tail; the targeted modes reach "
                             + ", ".join(f"{c['closed_loop_damping']:.3f} (mode {c['mode']}, "
                                         f"{c['gain_factor']:.0f}x open loop)" for c in chain if c["targeted"])
                             + " by the eigenvalues.")
        closed = [m for m in rep["closed_loop_modes"] if m["oscillating"] and m["chain_mode"] is not None]
        if not untargeted and len(closed) > 1:
            parts.append("Theory (eigenvalues): " + ", ".join(f"{m['damping_ratio']:.3f} at {m['frequency_hz']:.2f} Hz"
                                                             for m in closed) + ".")
        if ctrl.summary.get("reference") and ctrl.summary["reference"].get("damping_ratio") is not None:
            parts.append(f"The continuous monolithic reference (ideal actuator) gives "
                         f"{ctrl.summary['reference']['damping_ratio']:.3f} by the same decrement.")
        if ideal_rep is not None:
            ti = min(cm["closed_loop_damping"] for cm in ideal_rep["chain_modes"] if cm["mode"] in case.theory_modes)
            effect = ("its lag adds damping" if row["theory_controlled"] > ti * 1.02 else
                      "its lag takes damping away" if row["theory_controlled"] < ti * 0.98 else "it changes little")
            parts.append(f"With the servo's linear part the theory gives {row['theory_controlled']:.3f} against "
                         f"{ti:.3f} with an ideal actuator: {effect}; the moving average and the sampling (not in "
                         f"the eigenvalues) add lag as well.")
        others = [cm for cm in chain if cm["targeted"] and cm["mode"] not in case.theory_modes]
        if others:
            parts.append("Theory for the other targeted modes: " + ", ".join(
                f"mode {cm['mode']} ({cm['natural_hz']:.2f} Hz) {cm['open_loop_damping']:.3f} -> "
                f"{cm['closed_loop_damping']:.3f}" for cm in others) + ".")
        if case.experiment:
            parts.append("The paper set the experiment's gains by hand and does not give them; this uses the "
                         "numerical example's g = 0.1, zf = 0.3.")
        if "residual" in extra:
            r, r0, t0 = extra["residual"]
            parts.append(f"Dead band: after {t0:g} s x1 keeps {r * 1e6:.3g} um rms against {r0 * 1e6:.3g} um "
                         f"without it (the residual vibration the paper reports).")
        return " ".join(parts)

    def write_table(self, complete: bool) -> None:
        cols = ["case", "figure", "scenario", "paper_uncontrolled", "paper_controlled", "cosim_uncontrolled",
                "cosim_controlled", "modal_fit_controlled", "theory_uncontrolled", "theory_controlled",
                "peaks_controlled", "note"]
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for row in self.rows:
            w.writerow({k: row.get(k) for k in cols})
        atomic_text(self.out / "paper.csv", buf.getvalue())
        lines = ["# pipo-cosim: the paper's results, co-simulated",
                 "",
                 "S.-M. Kim, D. W. Kim, M. K. Kwak, *Position Input and Position Output (PIPO) control for a "
                 "serial active vibration isolation system*, Appl. Sci. 2023, 13, 3349.",
                 "",
                 "Damping factors. *Paper*: its results table (logarithmic decrement). *Co-sim*: the FMUs "
                 "co-simulated, logarithmic decrement of x1. *Modal fit*: least-damped mode carrying at least "
                 "5 % of the fitted x1 (matrix pencil). *Theory*: eigenvalues of the closed loop (eq. 23-24), "
                 "least-damped targeted mode; open loop: the chain's own mode.",
                 ""]
        if not complete:
            lines += ["**Interrupted: the table holds the cases finished so far.**", ""]
        lines += ["| case | paper's figure | paper uncontrolled | paper controlled | co-sim uncontrolled | "
                  "co-sim controlled | modal fit | theory uncontrolled | theory controlled |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in self.rows:
            lines.append(f"| {r['case']} | {r['figure']} | {r['paper_uncontrolled']:.3f} | {r['paper_controlled']:.3f} | "
                         f"{_f(r['cosim_uncontrolled'], '.3f')} | {_f(r['cosim_controlled'], '.3f')} | "
                         f"{_f(r['modal_fit_controlled'], '.3f')} | {_f(r['theory_uncontrolled'], '.4f')} | "
                         f"{_f(r['theory_controlled'], '.3f')} |")
        lines.append("")
        for r in self.rows:
            lines += [f"**{r['case']}** (`{r['scenario']}`). {r['note']}", ""]
        lines += ["## Figures", ""]
        for name, caption in self.figures:
            lines += [f"![{name}]({name})", "", f"*{name}*: {caption}", ""]
        atomic_text(self.out / "paper.md", "\n".join(lines))


def _f(v, fmt=".4f") -> str:
    return "n/a" if v is None else format(v, fmt)


def _impulse_frf(t, x, w) -> np.ndarray:
    """Fourier integral of a free response, int x(t) e^{-j w t} dt (trapezoid): the
    frequency response per unit impulse when the response started from v = 1 m/s on 1 kg."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    trapezoid = getattr(np, "trapezoid", None) or np.trapz
    return np.array([trapezoid(x * np.exp(-1j * wi * t), t) for wi in np.asarray(w, float)])


def controller_unit_sample_response(parameters: dict, period: float, n: int) -> np.ndarray:
    """u_cmd of the PIPOController FMU for x = 1 m at the first sample and 0 after."""
    from components.build import ensure_built
    out = fmu_dir()
    ensure_built(out, ["PIPOController"])
    install_pythonfmu_guard()
    loaded = open_fmu(out / "PIPOController.fmu")
    inst = FmuInstance("controller", loaded)
    try:
        inst.instantiate()
        inst.initialize(parameters, 0.0, period * n)
        inst.bind(["x"], ["u_cmd"])
        y = np.empty(n)
        for k in range(n):
            inst.set_inputs([1.0 if k == 0 else 0.0])
            inst.do_step(k * period, period)
            y[k] = inst.get_outputs()[0]
        return y
    finally:
        inst.close()
        loaded.close()


def _residual(res, after: float) -> float:
    """rms of x1 (m) after ``after`` s."""
    mask = res.time >= after
    return float(np.sqrt(np.mean(res["plant.x1"][mask] ** 2)))


def make_paper(out: Path, log=print, simulate_fn=None, workers: int | None = None) -> Paper:
    """Run everything; see the module docstring. Returns the Paper (rows, figures).
    ``simulate_fn(scn, build=True)``: how each case is co-simulated here (default: in this
    process; the command line passes the isolated runner for ``paper --isolate``), where
    ``workers`` is 1; more (default: one per core, unless ``simulate_fn`` is given): the
    runs in that many worker processes."""
    p = Paper(out, log, simulate_fn)
    workers = (1 if simulate_fn is not None else os.cpu_count() or 1) if workers is None else workers
    complete = False
    try:
        if workers > 1:
            with Workers(workers) as pool:
                p.start_all(pool)
                try:
                    _make(p)
                except BaseException:
                    for key in p.keep_finished():
                        p.log(f"  kept {key:<35} (finished in a worker before the stop)")
                    raise
        else:
            _make(p)
        interrupts.check()       # a stop while the last figure was drawn: the paper is not complete
        complete = True
    finally:
        p.write_table(complete)
        (p.out / "status.json").write_text(json.dumps({"complete": complete, "rows": len(p.rows),
                                                       "figures": [n for n, _ in p.figures]}, indent=2))
    return p


MM = 1e3                                              # mm per m, for the figures
NO_GAIN = {"controller.g1": 0.0, "controller.g2": 0.0}   # both PIPO filters off: uncontrolled


def _make(p: Paper) -> None:
    """Every case of the paper's results table, in its order, with its figures."""
    _sdof_numerical(p)
    _sdof_experiment(p)
    _mdof_numerical(p)
    _mdof_experiment(p)


def _sdof_numerical(p: Paper) -> None:
    """SDOF numerical case: Fig. 2, 4, 5, 6 and the sampled loop."""
    mm = MM
    p.fig2()
    scn, ctrl = p.run("sdof-paper")
    _, unctrl = p.run("sdof-paper-uncontrolled")
    _, rep = p.theory("sdof-paper")
    p.case_row(PAPER_CASES[0], scn, ctrl, unctrl, rep)
    p.fig4()
    p.fig_time("fig05_sdof_impulse.png", "Fig. 5: SDOF impulse response (v1 = 1 m/s), zeta = 0.01, g = 0.1, zf = 0.3",
               "Uncontrolled and controlled impulse responses of the SDOF case; dashed: continuous reference.",
               [("x1 (mm)", [("uncontrolled", unctrl.time, unctrl["plant.x1"] * mm, "-"),
                             ("controlled (co-simulation)", ctrl.time, ctrl["plant.x1"] * mm, "-"),
                             ("controlled (reference)", ctrl.reference["time"], ctrl.reference["plant.x1"] * mm, "k--")])])
    _, sw = p.run("sdof-switch-on")
    p.fig_time("fig06_sdof_switch_on.png", "Fig. 6: controller switched on at 4 s",
               "Free vibration with the PIPO controller switched on at 4 s; dashed: continuous reference.",
               [("x1 (mm)", [("co-simulation", sw.time, sw["plant.x1"] * mm, "-"),
                             ("reference", sw.reference["time"], sw.reference["plant.x1"] * mm, "k--")]),
                ("u (mm)", [("actuator", sw.time, sw["actuator.u"] * mm, "-")])])
    p.fig_sampled()


def _sdof_experiment(p: Paper) -> None:
    """SDOF experiment (virtual): Fig. 10, 11 and the dead band's residual."""
    mm = MM
    case = PAPER_CASES[1]
    scn, ctrl = p.run("sdof-experiment")
    _, unctrl = p.run("sdof-experiment-uncontrolled")
    _, nodb = p.run("sdof-experiment-no-deadband")
    _, rep = p.theory("sdof-experiment")
    _, ideal = p.theory("sdof-experiment", ideal=True)
    t_res = float(scn.stop_time) - 2.0
    p.case_row(case, scn, ctrl, unctrl, rep, ideal, {"residual": (_residual(ctrl, t_res), _residual(nodb, t_res), t_res)})
    p.fig_time("fig10_sdof_experiment.png", "Fig. 10 (virtual): free vibration, uncontrolled and controlled",
               "sdof-experiment: x1 after the switch-on ramp, without control (g = 0) and with it.",
               [("x1 (mm)", [("uncontrolled", unctrl.time, unctrl["plant.x1"] * mm, "-"),
                             ("controlled", ctrl.time, ctrl["plant.x1"] * mm, "-")])])
    p.fig_time("fig11_sdof_experiment_switch_on.png",
               "Fig. 11 (virtual): switched on at 1 s; the dead band's residual",
               "sdof-experiment: x1 and the servo's displacement; bottom: |x1| on a log scale with and "
               "without the servo's dead band (the residual vibration).",
               [("x1 (mm)", [("co-simulation", ctrl.time, ctrl["plant.x1"] * mm, "-")]),
                ("u (mm)", [("servo u", ctrl.time, ctrl["actuator.u"] * mm, "-"),
                            ("command u_cmd", ctrl.time, ctrl["controller.u_cmd"] * mm, "--")]),
                ("log10 |x1| (mm)", [("dead band 0.2 mm/s", ctrl.time, np.log10(np.abs(ctrl["plant.x1"]) * mm + 1e-9), "-"),
                                     ("no dead band", nodb.time, np.log10(np.abs(nodb["plant.x1"]) * mm + 1e-9), "-")])])


def _mdof_numerical(p: Paper) -> None:
    """MDOF numerical case: Fig. 13, 14, 15."""
    mm = MM
    case = PAPER_CASES[2]
    scn, ctrl = p.run("mdof-paper")
    _, unctrl = p.run("mdof-paper-uncontrolled")
    model_c, rep = p.theory("mdof-paper")
    model_o = dataclasses.replace(model_c, gains=[0.0] * len(model_c.gains))
    p.case_row(case, scn, ctrl, unctrl, rep)
    p.fig13(model_o, model_c, ctrl)
    p.fig_time("fig14_mdof_impulse.png", "Fig. 14: 3-DOF impulse response of floor 1 (v1 = 1 m/s)",
               "x1 uncontrolled and under SIMO PIPO control of the two lowest modes; dashed: reference.",
               [("x1 (mm)", [("uncontrolled", unctrl.time, unctrl["plant.x1"] * mm, "-"),
                             ("controlled", ctrl.time, ctrl["plant.x1"] * mm, "-"),
                             ("controlled (reference)", ctrl.reference["time"], ctrl.reference["plant.x1"] * mm, "k--")])])
    p.fig_time("fig15_mdof_floors.png", "Fig. 15: every floor, uncontrolled and controlled",
               "x1, x2, x3 of the 3-DOF impulse response, uncontrolled and controlled.",
               [(f"x{i} (mm)", [("uncontrolled", unctrl.time, unctrl[f"plant.x{i}"] * mm, "-"),
                                ("controlled", ctrl.time, ctrl[f"plant.x{i}"] * mm, "-")]) for i in (1, 2, 3)])


def _mdof_experiment(p: Paper) -> None:
    """MDOF experiment (virtual): Fig. 19, 20, each mode released in its shape."""
    mm = MM
    case = PAPER_CASES[3]
    scn, ctrl = p.run("mdof-experiment")
    _, unctrl = p.run("mdof-experiment-uncontrolled")
    _, rep = p.theory("mdof-experiment")
    _, ideal = p.theory("mdof-experiment", ideal=True)
    p.case_row(case, scn, ctrl, unctrl, rep, ideal)
    freqs = chain_natural_frequencies(*_chain_of(scn)) / (2 * math.pi)
    for j, fig_no in ((0, 19), (1, 20)):
        _, c_j = p.run(f"mdof-experiment-mode{j + 1}")
        _, u_j = p.run(f"mdof-experiment-mode{j + 1}-uncontrolled")
        p.fig_time(f"fig{fig_no}_mdof_experiment_mode{j + 1}.png",
                   f"Fig. {fig_no} (virtual): mode {j + 1} ({freqs[j]:.2f} Hz) excited, controller on at 1 s",
                   f"mdof-experiment released in its mode-{j + 1} shape: floor 1, uncontrolled and controlled "
                   f"(decrement after the ramp: {_f(u_j.summary['damping_ratio'], '.3f')} -> "
                   f"{_f(c_j.summary['damping_ratio'], '.3f')}).",
                   [("x1 (mm)", [("uncontrolled", u_j.time, u_j["plant.x1"] * mm, "-"),
                                 ("controlled", c_j.time, c_j["plant.x1"] * mm, "-")])])


def _chain_of(scn) -> tuple:
    """(masses kg, stiffnesses N/m) of the two-storey plant of ``scn``."""
    params = scn.instances["plant"].parameters
    return [params["m1"], params["m2"]], [params["k1"], params["k2"]]


def _mode_starts(scn) -> list:
    """Per mode of the two-storey experiment: the initial displacements (m) that release it
    in its shape, scaled to the scenario's largest initial displacement."""
    params = scn.instances["plant"].parameters
    shapes = chain_mode_shapes(*_chain_of(scn))
    amplitude = float(np.max(np.abs([params["x1_start"], params["x2_start"]])))
    starts = []
    for j in range(shapes.shape[1]):
        shape = shapes[:, j] / np.max(np.abs(shapes[:, j])) * amplitude
        starts.append({"plant.x1_start": float(shape[0]), "plant.x2_start": float(shape[1])})
    return starts


def run_plan() -> dict:
    """Every co-simulation of the paper, in the order its figures need them: key ->
    (built-in scenario, ``load_scenario`` overrides)."""
    off = {"controller.g1": 0.0}                  # the SDOF cases' one filter
    plan = {"sdof-paper": ("sdof-paper", {}),
            "sdof-paper-uncontrolled": ("sdof-paper", {"set": off, "stop_time": 20})}
    plan.update({f"fig4-g{g:g}": ("sdof-paper", {"set": {"controller.g1": g}}) for g in FIG4_GAINS})
    plan.update({"sdof-switch-on": ("sdof-switch-on", {}),
                 "sdof-experiment": ("sdof-experiment", {}),
                 "sdof-experiment-uncontrolled": ("sdof-experiment", {"set": off}),
                 "sdof-experiment-no-deadband": ("sdof-experiment", {"set": {"actuator.deadband": 0.0}}),
                 "mdof-paper": ("mdof-paper", {}),
                 "mdof-paper-uncontrolled": ("mdof-paper", {"set": NO_GAIN}),
                 "mdof-experiment": ("mdof-experiment", {}),
                 "mdof-experiment-uncontrolled": ("mdof-experiment", {"set": NO_GAIN})})
    for j, start in enumerate(_mode_starts(load_scenario("mdof-experiment"))[:2]):
        plan[f"mdof-experiment-mode{j + 1}"] = ("mdof-experiment", {"set": start})
        plan[f"mdof-experiment-mode{j + 1}-uncontrolled"] = ("mdof-experiment", {"set": {**start, **NO_GAIN}})
    return plan


def planned_run(scenario: str, overrides: dict):
    """One run of the plan, as a worker makes it: the FMUs already built."""
    return simulate(load_scenario(scenario, **overrides), build=False)

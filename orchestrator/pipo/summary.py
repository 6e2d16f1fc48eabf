"""What the PIPO study adds to a run's summary: damping estimates, the theory, the reference.

Only for systems it recognises (a plant and a PIPO controller, ``roles``); a run of other
FMUs keeps the master's facts alone.
"""
from __future__ import annotations

import contextlib
import sys

import numpy as np

from ..cosim.blas import on_one_thread
from ..cosim.fmu_access import parameter_value
from ..cosim.timing import phase
from .analysis import dominant_damping, fit_window_end, log_decrement, modal_fit, sine_amplitude, sine_drift
from .excitation import ground_motion, sine_drive, source_of
from .linear import LoopModel, loop_model
from .roles import find_roles, loop_delay_of, plant_dofs, plant_instances, plant_numbers
from .theory import analyze_system


def reference_signals(system, t, signals=None, controlled: bool = True) -> dict | None:
    """The monolithic continuous reference on ``t`` (None where it cannot be computed);
    ``controlled=False``: the same plant without control (``reference.simulate_reference``).
    ``signals``: the run's, for ground motion no Excitation drives."""
    if len(t) < 2:
        return None
    from .reference import simulate_reference    # scipy: only where a reference is asked for
    try:
        with np.errstate(all="ignore"):
            return simulate_reference(system.scn, system.loaded, t, controlled, signals)
    except Exception:      # degenerate parameters: the run's own results still stand
        return None


def is_driven(system, plant: str) -> bool:
    """The plant is forced: ground motion, or a force input ``d_i`` connected to an output."""
    scn = system.scn
    forces = any(source_of(scn, f"{plant}.d{i}") for i in range(1, plant_dofs(system.loaded[plant]) + 1))
    return forces or ground_motion(scn, system.loaded, plant) is not None


def floor_table(t, signals: dict, plant: str, floors: int, start: float) -> dict:
    """{"x_i": {"peak_m", "rms_m"}} of a plant's floors from ``start`` (s): absolute
    displacements (m) as recorded; floors not recorded are left out."""
    mask = np.asarray(t) >= start
    out = {}
    for i in range(1, floors + 1):
        x = signals.get(f"{plant}.x{i}")
        if x is None or not mask.any():
            continue
        xs = np.asarray(x)[mask]
        with np.errstate(over="ignore", invalid="ignore"):      # a diverged run's 1e304 m: inf, null in JSON
            out[f"x{i}"] = {"peak_m": float(np.max(np.abs(xs))), "rms_m": float(np.sqrt(np.mean(xs * xs)))}
    return out


def floors_summary(system, t, signals: dict) -> dict:
    """``floor_table`` of every plant instance over the analysis window."""
    start = float(system.scn.analysis_start)
    return {p: floor_table(t, signals, p, plant_dofs(system.loaded[p]), start) for p in plant_instances(system.loaded)}


def _theory_transmissibility(system, plant: str, roles, w) -> dict:
    """|x_i/xg| of the linear model at w (rad/s) for each floor: the loop plant continuous,
    with the schedule's loop delay and sampled; another plant without control."""
    scn, loaded = system.scn, system.loaded
    model = loop_model(scn, loaded, loop_delay_of(system) or 0.0) if plant == roles.plant else None
    if model is None:
        m, k, c = plant_numbers(loaded[plant], scn.instances[plant].parameters)
        return {"theory": [float(abs(v)) for v in LoopModel(m, k, c).transmissibility(w, controlled=False)[:, 0]]}
    return {"theory_continuous": [float(abs(v)) for v in model.transmissibility(w, delay=0.0)[:, 0]],
            "theory_delayed": [float(abs(v)) for v in model.transmissibility(w, delay=model.loop_delay)[:, 0]],
            "theory_sampled": [float(abs(v)) for v in model.transmissibility(w, sampled=True)[:, 0]]}


def transmissibility_summary(system, t, signals: dict) -> dict | None:
    """The steady-state amplitude ratio x_i/xg of every plant a sine drives (``sine_drive``),
    over the whole periods of the analysis window (``analysis.sine_amplitude``), beside the
    linear model's |x_i/xg| (``LoopModel.transmissibility``), and how far each floor is
    from steady (``drift``, ``analysis.sine_drift``); None without a sine drive. With it,
    {plant: why not} of the plants a sine drives whose ratio could not be measured."""
    scn = system.scn
    roles = find_roles(scn, system.loaded)
    start = float(scn.analysis_start)
    out, unmeasured = {}, {}
    for plant in plant_instances(system.loaded):
        drive = sine_drive(scn, system.loaded, plant)
        ref = signals.get(f"{drive.instance}.y") if drive else None
        if drive is None or ref is None or drive.frequency_hz <= 0 or len(t) < 4:
            continue
        w = np.array([2.0 * np.pi * drive.frequency_hz])
        floors = [signals[f"{plant}.x{i}"] for i in range(1, plant_dofs(system.loaded[plant]) + 1)
                  if f"{plant}.x{i}" in signals]
        begin = max(start, drive.start_time)          # not before the sine starts
        try:
            a_ref = sine_amplitude(t, ref, drive.frequency_hz, begin)
            if a_ref == 0:
                unmeasured[plant] = f"the ground does not move ({drive.instance}'s sine has no amplitude)"
                continue
            ratios = [sine_amplitude(t, x, drive.frequency_hz, begin) / a_ref for x in floors]
            drift = [sine_drift(t, x, drive.frequency_hz, begin) for x in floors]
        except (ValueError, np.linalg.LinAlgError) as exc:
            unmeasured[plant] = str(exc)
            continue
        entry = {"frequency_hz": drive.frequency_hz, "excitation": drive.instance, "controlled": plant == roles.plant
                 and roles.loop, "measured": [float(abs(r)) for r in ratios],
                 "measured_phase_deg": [float(np.degrees(np.angle(r))) for r in ratios],
                 "drift": [None if d is None else float(d) for d in drift]}
        try:
            with np.errstate(all="ignore"):
                entry.update(_theory_transmissibility(system, plant, roles, w))
        except Exception as exc:   # degenerate parameters: the measured ratio still stands
            entry["theory_error"] = f"{type(exc).__name__}: {exc}"
        out[plant] = entry
    return (out or None), unmeasured


_CONTROLLERS: dict = {}     # the BLAS libraries loaded -> threadpoolctl's view of them


def small_problems():
    """BLAS on one thread while the study solves its small matrix problems (eigenvalues of
    matrices of a few dozen rows, the modal fit's products): OpenBLAS's threads cost a
    hand-over per call there and gain nothing, and on a busy machine they wait for cores
    (a lone-FMU ``run`` took 7.2 s with the default threads, 1.3 s with one). threadpoolctl
    sets it for the block and restores it after (the command line runs on one thread
    throughout: ``cli.entry`` says why, and there, ``cosim.blas.on_one_thread``, nothing is
    done: threadpoolctl's import and first scan were 10-18 ms of the command's time after
    its loop). Its scan of the process's libraries (3 ms) is made once for each set of BLAS
    libraries loaded (``_blas_libraries``): again once scipy's own is."""
    if on_one_thread():
        return contextlib.nullcontext()
    key = _blas_libraries()
    if key not in _CONTROLLERS:
        from threadpoolctl import ThreadpoolController
        _CONTROLLERS[key] = ThreadpoolController()
    return _CONTROLLERS[key].limit(limits=1, user_api="blas")


def _blas_libraries() -> frozenset:
    """The files of the BLAS libraries mapped into this process (Linux's
    /proc/self/maps, a fraction of a millisecond); elsewhere, which of scipy's modules that
    load one are imported."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            return frozenset(line.rsplit(None, 1)[-1] for line in maps if "blas" in line.lower())
    except OSError:
        return frozenset(name for name in ("scipy.linalg", "scipy.special", "scipy.sparse") if name in sys.modules)


def theory_of(system, margins: bool = True) -> dict | None:
    """``theory.analyze_system`` of a system (``margins``: with the margins), timed as the
    theory phase; an error entry where the linear analysis is not possible."""
    try:
        with phase("theory"), small_problems(), np.errstate(all="ignore"):
            return analyze_system(system, margins=margins)
    except Exception as exc:   # degenerate parameters (no stiffness, ...): the run's results still stand
        return {"error": f"linear analysis not possible: {type(exc).__name__}: {exc}"}


def last_excitation(scn, plant: str | None) -> tuple:
    """(time s, words) at which the last event on the plant's inputs ends (a force pulse's
    end, a step's instant), or (None, None): a free response only starts after it."""
    ends = [(ev.time + (ev.duration or 0), ev) for ev in scn.events if plant and ev.target.split(".", 1)[0] == plant]
    if not ends:
        return None, None
    end, ev = max(ends, key=lambda e: e[0])
    what = f"{ev.target} = {ev.value} at {float(ev.time):g} s" + (f" for {float(ev.duration):g} s" if ev.duration else "")
    return float(end), what


def _decrement(scn, t, x) -> dict:
    """The logarithmic decrement of the analysis signal from ``analysis.start``."""
    with phase("analysis"), small_problems():
        if x is None or len(t) <= 3:
            return {"damping_ratio": None, "method": "no data"}
        return log_decrement(t, x, float(scn.analysis_start), scn.analysis_peak_floor)


def _fit(scn, t, x, plant) -> dict:
    """The modal fit from ``analysis.start``, or from the end of the last excitation event
    where that is later (a fit across a pulse fits the pulse), to where the response has
    decayed below the decrement's floor (``stop``, s)."""
    with phase("analysis"), small_problems():
        start, floor = float(scn.analysis_start), scn.analysis_peak_floor
        usable = x is not None and len(t) > 3
        end, what = last_excitation(scn, plant)
        fit_start = max(start, end) if end is not None else start
        fit = {"modes": [], "method": "no data"}
        if usable and np.all(np.isfinite(x)) and fit_start < t[-1]:
            stop = fit_window_end(t, x, fit_start, floor)
            with np.errstate(over="ignore", invalid="ignore", under="ignore"):    # a response grown to 1e304 m
                fit = modal_fit(t, x, fit_start, stop=stop)
            fit["stop"] = stop
        fit["start"] = fit_start
        if fit_start > start:
            fit["method"] = (f"{fit['method']}; the fit starts at {fit_start:g} s, after the last excitation event "
                             f"({what}), not at analysis.start = {start:g} s")
        return fit


FIT_PERIODS = 1.0    # a modal fit over fewer periods of the slowest mode is not judged (its poles are ill-posed)


def fit_not_judged(fit: dict, slowest_hz: float | None) -> str | None:
    """Why a modal fit's dampings are not given (None: they are): its window holds less than
    ``FIT_PERIODS`` periods of the slowest mode (``slowest_hz``: the chain's or the loop's,
    ``_slowest_hz``; else the fit's own slowest), where the pencil's singular values no
    longer separate the modes (on ``sdof-paper``, a 0.1 s window fits one mode of 0.056 at
    3.19 Hz to a loop of 0.111 at 2.85 Hz and 0.199 at 3.41 Hz, with a misfit of 4e-6)."""
    if fit.get("stop") is None or not fit.get("modes"):
        return None
    own = [m["frequency_hz"] for m in fit["modes"] if m["oscillating"] and m["frequency_hz"] > 0]
    slowest = slowest_hz or (min(own) if own else None)
    window = float(fit["stop"]) - float(fit["start"])
    if not slowest or window >= FIT_PERIODS * (period := 1.0 / slowest):
        return None
    return (f"the fit's window of {window:.3g} s is shorter than {FIT_PERIODS:g} period of the slowest mode "
            f"({period:.3g} s at {slowest:.3g} Hz): its modes are not resolved")


def _fit_entry(fit: dict, slowest_hz: float | None = None) -> dict:
    """summary.json's ``modal_fit``: the method, window, residual and the oscillating modes;
    with ``not_judged`` (``fit_not_judged``) and no dominant damping where the window is too
    short to resolve them."""
    why_not = fit_not_judged(fit, slowest_hz)
    entry = {"method": fit.get("method"), "start": fit.get("start"), "stop": fit.get("stop"),
             "residual": fit.get("residual"), "dominant_damping": None if why_not else dominant_damping(fit),
             "modes": [m for m in fit.get("modes", []) if m["oscillating"]][:6]}
    if why_not:
        entry["not_judged"] = why_not
    return entry


FORCED_FIT = {"modes": [], "method": "forced response"}


def modal_fit_summary(system, run, theory=None) -> dict | None:
    """summary.json's ``modal_fit`` of a run of a PIPO system (None for another system), as
    ``pipo_summary`` gives it: for ``pipo_summary(..., fit=False)``, to be made later
    (``theory``: the run's, for its slowest mode)."""
    scn = system.scn
    roles = find_roles(scn, system.loaded)
    if not roles.any or not scn.analysis_signal:
        return None
    if roles.plant is not None and is_driven(system, roles.plant):
        return _fit_entry(dict(FORCED_FIT))
    return _fit_entry(_fit(scn, run.time, run.signals.get(scn.analysis_signal), roles.plant),
                      _slowest_hz(system, roles.plant, theory))


def _reference_summary(scn, reference, x, forced: bool = False, judged: bool = True) -> dict | None:
    """The reference's decrement, its gap to the run's analysis signal (m) and whether it
    grows (None where forced, or where the run is not judged: a window too short to tell
    growth from a first swing's rise, ``not_judged``)."""
    signal = scn.analysis_signal
    if reference is None or signal not in reference:
        return None
    with np.errstate(invalid="ignore", over="ignore"):      # a reference grown past the floats: nan, said as such
        ref_dec = {"damping_ratio": None, "method": "forced response"} if forced else \
            log_decrement(reference["time"], reference[signal], float(scn.analysis_start), scn.analysis_peak_floor)
        n = min(len(reference[signal]), len(x))
        return {"damping_ratio": ref_dec["damping_ratio"], "method": ref_dec["method"],
                "max_abs_error": float(np.max(np.abs(reference[signal][:n] - x[:n]))) if n else None,
                "grows": None if forced or not judged else _grows(reference["time"], reference[signal],
                                                                 float(scn.analysis_start))}


def _window(t, x, start):
    """(|x| over the analysis window from ``start`` s, the length of its quarter), or None
    where the window has fewer than 8 samples or a value that is not finite."""
    mask = t >= start
    if x is None or mask.sum() < 8 or not np.all(np.isfinite(x)):
        return None
    window = np.abs(x[mask])
    return window, max(1, len(window) // 4)


GROWING = 1.25     # a forced response whose envelope rises by this factor quarter on quarter grows,
NOT_SLOWING = 0.95  # where the rise does not slow: a build-up to a steady state (1 - e^(-t/tau)) rises
#                    1.5x, then 1.33x (0.89 of it) over a window short against tau: it slows
QUARTER_PERIODS = 4.0   # periods of the slowest mode a quarter needs for that reading


def _held_at_limit(t, start, limit: dict | None) -> str | None:
    """Why a forced response is not judged bounded or not (None: it is): the controller's
    command at its limit in the analysis window's last quarter, where the loop is not linear:
    a loop grown until its command saturated stays within what the limit allows (25 m on
    sdof-ground-sine at 120 ms of delay) as a stable one held at a tight limit does (26 mm
    with u_limit = 0.4 mm), and neither says the loop is stable or not."""
    if limit is None or not _at_limit_late(t, start, limit.get("until_s")):
        return None
    return (f"the controller's command sat at its limit u_limit = {limit['u_limit_m']:g} m in the analysis window's "
            "last quarter: the loop is not linear there, and a forced response held at the limit does not tell "
            "whether it is stable")


def _window_s(t, start) -> float:
    """The analysis window's length (s): from ``start`` (or the first row) to the last row."""
    return float(t[-1]) - max(float(start), float(t[0]))


def _at_limit_late(t, start, limit_until: float | None) -> bool:
    """The controller's command was at its limit (``limit_until``: the last time it was, s)
    in the last quarter of the analysis window: the loop ends it held, not linear."""
    return limit_until is not None and limit_until >= float(t[-1]) - _window_s(t, start) / 4


def _quarters_too_short(t, start, slowest_hz: float | None) -> str | None:
    """Why a forced response is not judged (None: it is): a quarter of its analysis window
    holds fewer than ``QUARTER_PERIODS`` periods of the slowest mode, too few peaks for its
    largest to tell a growth from a build-up to the steady state (sdof-ground-sine from rest
    over 1 s rose 1.32x, then 1.45x, stable; at 120 ms of delay over 2 to 4 s it grows by
    less than twice a quarter, unstable)."""
    if not slowest_hz or not len(t):
        return None
    quarter = _window_s(t, start) / 4       # s
    if quarter * slowest_hz >= QUARTER_PERIODS:
        return None
    return (f"a quarter of the analysis window ({quarter:.3g} s) holds fewer than {QUARTER_PERIODS:g} periods of the "
            f"slowest mode ({1.0 / slowest_hz:.3g} s at {slowest_hz:.3g} Hz): too short to tell a forced response's "
            "growth from its build-up")


def _bounded(status, t, x, start) -> bool:
    """A forced response is bounded: finite, the largest |x| over the last quarter of the
    analysis window at most twice the largest before it, and not rising by ``GROWING`` or
    more over each of the last two quarters with no slowing (``NOT_SLOWING``: an unstable
    loop's response under ground motion grew 1.9x a quarter, within twice, yet growing; one
    that approaches its steady state rises by less and less). Not judged at all: a response
    whose command is at its limit late (``_held_at_limit``), or whose window's quarters are
    too short to read the envelope from (``_quarters_too_short``)."""
    found = _window(t, x, start) if status in JUDGED else None
    if found is None:
        return False
    window, q = found
    second, third, last = [window[i * q:(i + 1) * q].max() for i in range(1, 3)] + [window[-q:].max()]
    rises = (third / second if second > 0 else 0.0, last / third if third > 0 else 0.0)
    growing = min(rises) >= GROWING and rises[1] >= NOT_SLOWING * rises[0]
    return bool(window[-q:].max() <= 2.0 * window[:-q].max() and not growing)


SETTLED = 1e-3       # an envelope this far below the first quarter's has decayed (noise may follow)
STILL_FALLING = 1e-3  # the last quarter's envelope at least this much below the third's


def _quarters(t, x, start):
    """The largest |x| over the first, third and last quarters of the analysis window
    (None: see ``_window``)."""
    found = _window(t, x, start)
    if found is None:
        return None
    window, q = found
    return window[:q].max(), window[len(window) - 2 * q:len(window) - q].max(), window[-q:].max()


def _decays(status, t, x, start, dec, limit_until: float | None = None) -> bool:
    """The response decays: its envelope over the last quarter of the analysis window is
    below that over the first quarter and still falling, below the third quarter's by
    ``STILL_FALLING`` (a limit cycle, such as a loop held at its command limit, stays
    level), unless it has settled to ``SETTLED`` of the first; the decrement, where
    defined, is positive, and it did not find the peaks rising (``grows``); and the
    controller's command was not at its limit in that last quarter (``limit_until``: the
    last time it was, s; a limit cycle at the limit wobbles by more than STILL_FALLING:
    on sdof-paper at g1 = 1000 its quarters' envelopes were 2.18, 2.07, 2.18, 2.04 m)."""
    quarters = _quarters(t, x, start) if status in JUDGED else None
    if quarters is None or dec.get("grows") or _at_limit_late(t, start, limit_until):
        return False
    first, third, last = quarters
    stable = bool(last < first and (last <= SETTLED * first or last < (1.0 - STILL_FALLING) * third))
    if dec.get("damping_ratio") is not None:
        stable = stable and dec["damping_ratio"] > 0
    return stable


JUDGED_PERIODS = 2.5    # an analysis window shorter than this many periods of the slowest mode is not judged
JUDGED = ("complete", "terminated")     # runs whose recorded response is judged (an FMU may end a run early)


def not_judged(status: str, t, start: float, slowest_hz: float | None) -> str | None:
    """Why a run's response is not judged to decay or stay bounded (None: it is): the run
    did not end on its own (failed, crashed, interrupted: a diverged run is judged, unstable),
    or its analysis window is shorter than ``JUDGED_PERIODS`` periods of the slowest mode
    (``slowest_hz``: of the chain or of the loop), so a quarter of it (``_decays`` compares
    quarters' envelopes) may hold no peak of |x| (one each half period: a quarter needs half
    a period, the window two, and a margin for the mode's own decay)."""
    if status == "interrupted":
        return "the run was interrupted"
    if status not in ("complete", "terminated", "diverged"):
        return f"the run {status}"
    if status == "diverged" or not slowest_hz or not len(t):
        return None
    window = _window_s(t, start)
    period = 1.0 / slowest_hz
    if window < JUDGED_PERIODS * period:
        return (f"the analysis window of {window:.3g} s is shorter than {JUDGED_PERIODS:g} periods of the slowest mode "
                f"({period:.3g} s at {slowest_hz:.3g} Hz): too short to judge the response")
    return None


def _slowest_hz(system, plant, theory) -> float | None:
    """The lowest frequency (Hz) of the plant's chain (eq. 11-12) and of the oscillating
    modes of the loop as scheduled (``theory``, its report, where made: a high gain brings a
    mode below the chain's), None without either."""
    found = [float(m["frequency_hz"]) for m in ((theory or {}).get("verdict") or {}).get("modes", [])
             if m.get("frequency_hz") and m.get("oscillating", True)]
    if plant is not None:
        from .stability import chain_natural_frequencies
        m, k, _ = plant_numbers(system.loaded[plant], system.scn.instances[plant].parameters)
        try:
            found += [float(w) / (2 * np.pi) for w in chain_natural_frequencies(m, k)]
        except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
            pass
    found = [f for f in found if np.isfinite(f) and f > 0]
    return min(found) if found else None


def _grows(t, x, start) -> bool | None:
    """A free response grows: its last quarter's envelope above its first's (None: too
    short or not finite to say, ``_window``)."""
    quarters = _quarters(t, x, start)
    return None if quarters is None else bool(quarters[2] > quarters[0])


def command_limit(system, roles, t, signals) -> dict | None:
    """How long the controller's command was held at its limit ``u_limit`` (m): {"u_limit_m"
    (the scenario's; an event may change it: each row is judged by the limit in force),
    "share" (of the recorded rows), "from_s" and "until_s" (the first and the last time at
    it, s)}; None without a
    controller or its recorded ``u_cmd``. At the limit the loop is not linear: the theory
    and the reference do not describe it."""
    ctrl = roles.controller
    u = signals.get(f"{ctrl}.u_cmd") if ctrl is not None else None
    limit = parameter_value(system.loaded[ctrl], system.scn.instances[ctrl].parameters, "u_limit") if u is not None \
        else None
    if limit is None or not len(u):
        return None
    in_force = np.full(len(u), float(limit))
    for ev in sorted(system.scn.events, key=lambda e: e.time):
        if ev.target == f"{ctrl}.u_limit":       # from the event on; a pulse: until it ends
            since = t >= float(ev.time)
            in_force[since if ev.duration is None else since & (t < float(ev.time + ev.duration))] = float(ev.value)
    held = np.abs(u) >= in_force
    return {"u_limit_m": float(limit), "share": float(held.mean()),
            "from_s": float(t[np.argmax(held)]) if held.any() else None,
            "until_s": float(t[len(held) - 1 - np.argmax(held[::-1])]) if held.any() else None}


def pipo_summary(system, run, reference=None, theory=True, fit: bool = True) -> dict:
    """The study's keys of summary.json for a run of a PIPO system ({} for another system);
    ``theory``: the analysis already made for this run (``theory_of``), True to make it, False
    for none; ``fit`` false: ``modal_fit`` is None, for ``modal_fit_summary`` to fill in
    (nothing else depends on it: a run's plot can be drawn meanwhile)."""
    scn = system.scn
    roles = find_roles(scn, system.loaded)
    if not roles.any or not scn.analysis_signal:
        return {}
    t, x = run.time, run.signals.get(scn.analysis_signal)
    start = float(scn.analysis_start)
    driven = roles.plant is not None and is_driven(system, roles.plant)
    if driven:       # a forced response: no free decay to estimate damping from
        dec = {"damping_ratio": None, "method": "forced response (ground motion or a force input): no free decay; "
               "see floors and transmissibility"}
        fitted = _fit_entry(dict(FORCED_FIT))
    else:
        dec = _decrement(scn, t, x)
    mask = t >= start
    theory = (theory if isinstance(theory, dict) else theory_of(system)) if theory else None
    slowest = _slowest_hz(system, roles.plant, theory)
    if not driven:
        fitted = _fit_entry(_fit(scn, t, x, roles.plant), slowest) if fit else None
    why_not = "the run was interrupted" if run.interrupted else not_judged(run.status, t, start, slowest)
    transmissibility, unmeasured = transmissibility_summary(system, t, run.signals)
    limit = command_limit(system, roles, t, run.signals)
    if why_not is None and driven and run.status in JUDGED:      # a diverged run is judged: unstable
        why_not = _held_at_limit(t, start, limit) or _quarters_too_short(t, start, slowest)
    out = {
        "loop_delay_s": loop_delay_of(system),
        "analysis": {"signal": scn.analysis_signal, "start": start, "method": dec.get("method"),
                     "peaks_used": dec.get("peaks_used")},
        "damping_ratio": dec.get("damping_ratio"),
        "modal_fit": fitted,
        "theory": theory,
        "peak_abs": float(np.max(np.abs(x[mask]))) if x is not None and mask.any() else None,
        "stable": None if why_not else _bounded(run.status, t, x, start) if driven else
        _decays(run.status, t, x, start, dec, (limit or {}).get("until_s")),
        "stable_not_judged": why_not,
        "reference": _reference_summary(scn, reference, x, driven, judged=not why_not),
        "command_limit": limit,
        "forced": driven,
        "floors": floors_summary(system, t, run.signals),
        "transmissibility": transmissibility,
    }
    if unmeasured:
        out["transmissibility_not_measured"] = unmeasured
    return out


FORCED_LABELS = {"theory_delayed": "delayed", "theory_continuous": "continuous",
                 "theory_sampled": "discrete controller and loop delay",   # not the lifted sampled model
                 "theory": "linear model"}


STEADY_DRIFT = 0.01     # a sine response whose amplitude changes more over the window is not steady yet


def forced_lines(s: dict) -> list:
    """What ``run`` prints of a forced run's summary: peak and RMS of every floor of every
    plant and of the uncontrolled response (mm), and each sine drive's x_i/xg beside the
    linear model's."""
    if not s.get("forced"):
        return []
    rows = [(p + (" (PIPO)" if p == (s.get("analysis") or {}).get("signal", "").split(".", 1)[0] else ""), f)
            for p, f in (s.get("floors") or {}).items()]
    unc = s.get("uncontrolled") or {}
    if unc.get("floors"):
        rows.append((f"uncontrolled ({unc['source'].split(':')[0]})", unc["floors"]))
    start = (s.get("analysis") or {}).get("start") or 0.0
    lines = [f"floors         peak / RMS (mm) from {start:g} s, absolute displacement"]
    for who, floors in rows:
        cells = "   ".join(f"{k} {v['peak_m'] * 1e3:.4g} / {v['rms_m'] * 1e3:.4g}" for k, v in floors.items())
        lines.append(f"  {who:<28} {cells}")
    for plant, why in (s.get("transmissibility_not_measured") or {}).items():
        lines.append(f"x1/xg          {plant}: not measured: {why}")
    for plant, tr in (s.get("transmissibility") or {}).items():
        theory = ", ".join(f"{tr[k][0]:.5g} {label}" for k, label in FORCED_LABELS.items() if k in tr)
        lines.append(f"x1/xg          {plant}: {tr['measured'][0]:.5g} at {tr['frequency_hz']:.4g} Hz "
                     f"(theory: {theory})")
        drift = (tr.get("drift") or [0.0])[0]
        if drift is not None and abs(drift) > STEADY_DRIFT:
            lines.append(f"               not steady yet: x1's amplitude changes by {drift:+.1%} from the window's "
                         f"first period to its last; a later analysis.start (--analysis-start) measures the steady state")
    return lines

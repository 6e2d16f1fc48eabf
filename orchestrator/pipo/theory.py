"""The linear analysis of a scenario, as ``pipo-cosim analyze`` prints it and ``run`` records it.

For a scenario with a Plant{n}DOF and a PIPOController (see ``linear.loop_model``):

- verdict: that of the loop as the scenario schedules it, from the most faithful of the
  sampled, delayed and continuous models that applies (``verdict.py``), with the ideal
  continuous loop's beside it (stable iff every eigenvalue of the closed-loop matrix has a
  negative real part, eq. 23-24; with the servo actuator its linear part is included), and
  the gain, delay and phase margins of both (``margins.py``);
- Routh-Hurwitz for the SISO case (one floor, one PIPO mode, ideal actuator): the Routh
  array of the characteristic polynomial ``(s^2 + c/m s + k/m)(s^2 + 2 zf w s + w^2) -
  g (c/m s + k/m)(2 zf w s + w^2)``, which is eq. (8) when the filter targets w = wn;
  with the exact gain interval of ``stability.sdof_gain_bounds`` beside the paper's eq. (9);
- modal tables: the chain's own modes (actuator held, u = 0) and the closed loop's, each with
  frequency (Hz) and damping ratio; each chain mode's closed-loop damping is the least damping
  among the closed-loop modes that belong to it (plant share >= 20 %, nearest in frequency);
- at each targeted frequency: the loop's phase continuous, and sampled (the FMU's own
  discretisation at its step, its moving average and the schedule's loop delay), so the
  phase that sampling and the master cost is visible.
"""
from __future__ import annotations

import math

import numpy as np

from ..cosim.fmu_access import parameter_value
from ..cosim.results import fmt
from .linear import loop_model
from .sampled import latency_text
from .roles import CONTROLLER, MODELLED_ACTUATORS, borrowed_names, find_roles, loop_delay_of, own_model, unmodelled_actuator
from .stability import (MARGINAL, chain_natural_frequencies, is_stable, modal_table, routh_hurwitz,
                        sdof_gain_bounds)
from .verdict import (assign, damping_of, format_verdict, margin_entries, radius_text, scheduled_verdict,
                      targeted_chain_modes)


def sdof_characteristic(m, k, c, w, g, zeta_f) -> np.ndarray:
    """Closed-loop characteristic polynomial of one floor under one PIPO filter at w (rad/s);
    equal to eq. (8) when w = sqrt(k/m)."""
    dp = np.array([1.0, c / m, k / m])
    npl = np.array([c / m, k / m])
    dh = np.array([1.0, 2.0 * zeta_f * w, w * w])
    nh = g * np.array([2.0 * zeta_f * w, w * w])
    return np.polysub(np.polymul(dp, dh), np.polymul(npl, nh))


def _mode_dict(md) -> dict:
    return {"frequency_hz": float(md.frequency_hz), "damping_ratio": float(md.damping_ratio),
            "oscillating": bool(md.damped_hz > 0),
            "real": float(md.eigenvalue.real), "imag": float(md.eigenvalue.imag),
            "plant_share": float(md.plant_share)}


def analyze_model(model, scenario_name: str = "") -> dict:
    """The report (a JSON-ready dict) of a ``LoopModel``."""
    acl = model.state_matrix(True)
    closed = modal_table(acl, model.n_plant_states, model.physical_basis())
    open_modes = modal_table(model.state_matrix(False))
    chain_hz = chain_natural_frequencies(model.m, model.k) / (2 * math.pi)
    owners = assign(closed, chain_hz)
    eig = np.linalg.eigvals(acl)
    report = {
        "scenario": scenario_name,
        "stable": is_stable(acl),
        "max_real_part": float(np.max(eig.real)),
        "floors": model.n,
        "actuator": "ideal" if model.actuator is None else "servo (linear part: PID, speed loop)",
        "pipo_modes": [{"omega": w, "hz": w / (2 * math.pi), "g": g} for w, g in model.modes],
        "zeta_f": model.zeta_f,
        "chain_modes": _chain_rows(model, chain_hz, closed, owners, open_modes),
        "closed_loop_modes": [dict(_mode_dict(md), chain_mode=(o + 1 if o is not None else None))
                              for md, o in zip(closed, owners)],
        "open_loop_modes": [_mode_dict(md) for md in open_modes],
        "routh": _routh_report(model),
        "targets": [_target_row(model, w) for w, _ in model.modes],
    }
    if model.modes and report["stable"]:
        report["delay"] = _delay_report(model)
    return report


def _chain_rows(model, chain_hz, closed, owners, open_modes) -> list:
    """One row per mode of the chain (Hz): the open-loop damping of the oscillating open-loop
    mode nearest it, the least closed-loop damping of the modes assigned to it, their ratio."""
    open_osc = [md for md in open_modes if md.damped_hz > 0]
    targeted = targeted_chain_modes(model)
    rows = []
    for j, f in enumerate(chain_hz):
        near = min(open_osc, key=lambda md: abs(md.frequency_hz - f)) if open_osc else None
        zc = min((md.damping_ratio for md, o in zip(closed, owners) if o == j), default=None)
        zo = near.damping_ratio if near else None
        rows.append({"mode": j + 1, "natural_hz": float(f), "open_loop_damping": zo,
                     "closed_loop_damping": zc, "targeted": j in targeted,
                     "gain_factor": (zc / zo) if (zc is not None and zo) else None})
    return rows


def _routh_report(model) -> dict | None:
    """Routh-Hurwitz of the paper's SDOF characteristic polynomial (eq. 6-9), for one floor,
    one PIPO mode and the ideal actuator; None otherwise."""
    if not (model.n == 1 and len(model.modes) == 1 and model.actuator is None):
        return None
    (w, g), = model.modes
    m, k, c = model.m[0], model.k[0], model.c[0]
    coeffs = sdof_characteristic(m, k, c, w, g, model.zeta_f)
    rh = routh_hurwitz(coeffs)
    wn = math.sqrt(k / m)
    zeta = c / (2 * m * wn) if wn > 0 else math.inf
    at_wn = wn > 0 and abs(w - wn) <= 1e-9 * wn
    return {"coefficients": [float(v) for v in coeffs], "first_column": rh.first_column,
            "stable": rh.stable, "roots_in_rhp": rh.sign_changes, "root_on_axis": rh.on_axis,
            "eq8": at_wn, "gain_bounds": list(sdof_gain_bounds(zeta, model.zeta_f)) if at_wn else None,
            "paper_eq9": bool(0.0 < g < 1.0)}


def _delay_report(model) -> dict:
    """The delay margin (s) of a stable loop and the least damping of its roots at the loop's
    own delay, the delay's own within reach too (``delay.delayed_roots``; a growing real
    root counts as -1)."""
    from .delay import delay_margin, delayed_roots
    dm = delay_margin(model)
    try:
        at_delay = delayed_roots(model, model.loop_delay) if model.loop_delay > 0 else None
    except ValueError:     # a loop far faster than its delay: no continuation
        at_delay = None
    return {"margin_s": dm["tau"] if math.isfinite(dm["tau"]) else None, "crossing_rad_s": dm["omega"],
            "loop_delay_s": model.loop_delay,
            "least_damping_at_loop_delay": (float(min(damping_of(r) for r in at_delay))
                                            if at_delay is not None and len(at_delay) else None)}


def _target_row(model, w: float) -> dict:
    """The controller's and the loop's phase (deg) at a targeted frequency w (rad/s),
    continuous and sampled, and what the schedule costs there."""
    at = np.array([w])
    cont = complex(model.loop_response(at)[0])
    samp = complex(model.loop_response(at, sampled=True)[0])
    hc = complex(model.controller_response(at)[0])
    hs = complex(model.sampled_controller_response(at)[0])
    return {"omega": w, "hz": w / (2 * math.pi),
            "controller_phase_deg": math.degrees(np.angle(hc)),
            "sampled_controller_phase_deg": math.degrees(np.angle(hs)),
            "loop_phase_deg": math.degrees(np.angle(cont)),
            "sampled_loop_phase_deg": math.degrees(np.angle(samp)),
            "phase_cost_deg": math.degrees(np.angle(samp / cont)) if cont != 0 else None,
            "period_s": model.period, "loop_delay_s": model.loop_delay, "ma_window": model.ma_window}


def run_warnings(system) -> list:
    """The lines to print before a run: ``model_warnings``, and one for a loop delay as long
    as the run; each named by the override that set its key, where one did."""
    from ..cosim.overrides import attribute
    from .excitation import aliasing_warnings
    out = _model_warnings(system, "; running anyway") + aliasing_warnings(system.scn, system.loaded)
    tau, stop = loop_delay_of(system), float(system.scn.stop_time)
    if tau is not None and tau >= stop:
        out.append(f"simulation.stop_time: {stop:g} s is not past the loop delay {tau:.6g} s: nothing fed back "
                   "round the loop arrives before the run ends")
    return attribute(out, getattr(system.scn, "origins", {}))


def model_warnings(system) -> list:
    """The lines to print before the linear analysis is shown or used (``analyze``,
    ``frequency``, ``tune``; ``run`` prints them in ``run_warnings``): one per PIPO gain
    outside the paper's stability range 0 < g < 1 (eq. 9), and one for an actuator the
    analysis has no model of; each named by the override that set its key."""
    from ..cosim.overrides import attribute
    return attribute(_model_warnings(system), getattr(system.scn, "origins", {}))


def _model_warnings(system, then: str = "") -> list:
    out = []
    for name, lf in system.loaded.items():
        if own_model(lf) != CONTROLLER:
            continue
        params = system.scn.instances[name].parameters
        for var in sorted(v for v in lf.variables if v[:1] == "g" and v[1:].isdigit()):
            g = parameter_value(lf, params, var)
            if isinstance(g, (int, float)) and g != 0 and not 0 < g < 1:
                out.append(f"instances.{name}.parameters.{var}: {g!r} is outside the PIPO stability range "
                           f"0 < g < 1 (paper eq. 9){then}")
    out += borrowed_names(system.loaded)
    foreign = unmodelled_actuator(system.scn, system.loaded)
    if foreign is not None:
        actuator = find_roles(system.scn, system.loaded).actuator
        out.append(f"instances.{actuator}: the linear analysis has no model of {foreign} (only of "
                   f"this project's {' and '.join(MODELLED_ACTUATORS)}): the theory and its verdict take it as ideal (u = u_cmd)")
    out += _unfed_rate(system)
    return out


def _unfed_rate(system) -> list:
    """A warning where the plant's ``u`` is driven but its ``du`` is not connected: the
    continuous and delayed models feed the damper c1 the command's rate; only the sampled
    model leaves it out as the co-simulation does."""
    roles = find_roles(system.scn, system.loaded)
    if not roles.loop or roles.actuator is None or any(c.dst == f"{roles.plant}.du" for c in system.scn.connections):
        return []
    return [f"instances.{roles.plant}: '{roles.plant}.du' is not connected (its damper c1 sees no actuator rate): "
            "the continuous and delayed models, which feed it the command's rate, do not describe this loop; "
            "the sampled model, where it applies, does"]


def verdict_warnings(report: dict | None, warn_damping: float = 0.0) -> list:
    """The verdict's lines to print before or during a run (after ``run_warnings``): an
    unstable loop as scheduled, or one whose least damping is below ``warn_damping``
    (``report`` from ``analyze_system``)."""
    v = (report or {}).get("verdict")
    if not v:
        return []
    where = f"{v['model']} model"
    least = v["least_damping"]
    if not v["stable"]:
        return [f"the loop as scheduled is UNSTABLE ({where}; least damping {fmt(least, missing='-')}"
                + (f", spectral radius {radius_text(v['spectral_radius'])}" if "spectral_radius" in v else "")
                + "; see `pipo-cosim analyze`); running it anyway"]
    if least is not None and least < warn_damping:
        return [f"the least damping of the loop as scheduled is {least:.4f} ({where}), below --warn-damping "
                f"{warn_damping:g}; running it anyway"]
    return []


def sampled_report(sl, why: str, verdict=None) -> dict:
    """The sampled loop of ``sampled.py`` (``sl``, or None and why not), as a JSON-ready dict;
    its least damping that of the loop's own modes (``verdict`` when it is the sampled one)."""
    if sl is None:
        return {"applicable": False, "reason": why}
    modes = sl.modes_table()
    radius = sl.spectral_radius()
    least = verdict.least_damping if verdict is not None and verdict.model.value == "sampled" else \
        min((m["damping_ratio"] for m in modes), default=None)
    return {"applicable": True, "stable": bool(radius < 1.0 - MARGINAL), "spectral_radius": radius,
            "period_s": sl.period, "plant_step_s": sl.plant_step, **sl.latency_entries(),
            "least_damping": least, "modes": modes}


def loop_parts(system) -> tuple:
    """(LoopModel with the schedule's loop delay, SampledLoop or None, why it is None) of a
    system; (None, None, reason) without a plant and a PIPO controller."""
    from .sampled import command_skew, sampled_loop_and_reason
    model = loop_model(system.scn, system.loaded, loop_delay_of(system) or 0.0)
    if model is None:
        return None, None, "no plant and PIPO controller"
    sl, why = sampled_loop_and_reason(system) if model.actuator is None else \
        (None, "the sampled model has the ideal actuator only")
    skew = command_skew(system) if sl is None else ""
    return model, sl, why + (f"; {skew}" if skew else "")


def analyze_system(system, parts=None, margins: bool = True) -> dict | None:
    """The report of a ``System`` (None when it has no plant and PIPO controller): the
    continuous analysis, the sampled loop, and the verdict and margins for the loop as
    scheduled (top-level ``stable``, and ``model``: the model that gave it), the ideal
    continuous verdict under ``continuous`` (its largest real part there, not at the top).
    ``parts``: ``loop_parts(system)`` when already made; ``margins=False`` leaves out the
    gain and delay margins (``margin_entries``), which a sweep point's row does not show."""
    model, sl, why = parts or loop_parts(system)
    if model is None:
        return None
    report = analyze_model(model, system.scn.name)
    foreign = unmodelled_actuator(system.scn, system.loaded)
    if foreign is not None:          # said wherever the actuator is named (format_report, theory_lines)
        report["actuator"] = f"ideal, taken for {foreign}, not modelled"
    verdict = scheduled_verdict(model, sl, why)
    report["sampled"] = sampled_report(sl, why, verdict)
    cont = {"stable": report["stable"], "max_real_part": report.pop("max_real_part"),
            "least_damping": min((m["damping_ratio"] for m in report["closed_loop_modes"]), default=None)}
    # one answer at the top: the loop as scheduled, and the model that gave it; the
    # continuous loop's own verdict under "continuous" (its modes: "closed_loop_modes")
    report.update(stable=verdict.stable, model=verdict.model, continuous=cont, verdict=verdict.to_dict())
    if foreign is not None:         # the model is exact for the loop with an ideal actuator, not for this one
        report["verdict"]["reason"] += f", with {foreign} taken as an ideal actuator (no model of it)"
    if margins:
        report.update(margin_entries(model, sl, verdict, cont["stable"]))
    return report


def format_report(rep: dict) -> str:
    lines = []
    if "verdict" in rep:
        lines += format_verdict(rep)
    else:
        lines.append(f"verdict: {'STABLE' if rep['stable'] else 'UNSTABLE'} (largest real part of the closed-loop "
                     f"eigenvalues {rep['max_real_part']:.4g} 1/s; eq. 23-24; actuator: {rep['actuator']})")
    if rep["pipo_modes"]:
        lines.append("PIPO modes: " + ", ".join(f"omega = {m['omega']:.4g} rad/s ({m['hz']:.4g} Hz) g = {m['g']:g}"
                                                for m in rep["pipo_modes"]) + f", zeta_f = {rep['zeta_f']:g}")
    r = rep["routh"]
    if r:
        col = ", ".join(f"{v:.4g}" for v in r["first_column"])
        rverdict = "stable" if r["stable"] else \
            "marginal, a root on the imaginary axis (a first-column entry 0 to rounding)" if r["root_on_axis"] else \
            f"unstable, {r['roots_in_rhp']} root(s) in the right half plane"
        kind = "eq. 8" if r["eq8"] else "SISO loop, filter off the natural frequency"
        lines.append(f"Routh-Hurwitz ({kind}): first column [{col}] -> {rverdict}")
        if r["gain_bounds"]:
            lo, hi = r["gain_bounds"]
            lines.append(f"  stable gains: {lo + 0.0:.4g} < g < {hi:g} (exact, from the array); paper eq. 9: 0 < g < 1 "
                         f"-> {'inside' if r['paper_eq9'] else 'outside'}")
    lines.append("chain modes (actuator held) and their damping, closed loop in the continuous model (eq. 23-24):")
    lines.append(f"  {'mode':>4} {'f (Hz)':>9} {'open loop':>10} {'closed loop':>12} {'factor':>8}  targeted")
    for cm in rep["chain_modes"]:
        lines.append(f"  {cm['mode']:>4} {cm['natural_hz']:>9.4f} {fmt(cm['open_loop_damping'], missing='-'):>10} "
                     f"{fmt(cm['closed_loop_damping'], missing='-'):>12} {fmt(cm['gain_factor'], '.1f', missing='-'):>8}  "
                     f"{'yes' if cm['targeted'] else 'no'}")
    lines.append("closed-loop modes of the continuous model (eq. 23-24):")
    lines.append(f"  {'f (Hz)':>9} {'damping':>9} {'Re (1/s)':>10} {'plant share':>12}  chain mode")
    for md in rep["closed_loop_modes"]:
        f = f"{md['frequency_hz']:>9.4f}" if md["oscillating"] else f"{'real':>9}"
        z = f"{md['damping_ratio']:>9.4f}" if md["oscillating"] else f"{'-':>9}"
        lines.append(f"  {f} {z} {md['real']:>10.4g} {md['plant_share']:>11.0%}  {md['chain_mode'] or '-'}")
    d = rep.get("delay")
    if d:
        margin = "none (stable for any delay)" if d["margin_s"] is None else \
            f"{d['margin_s'] * 1e3:.4g} ms (a root crosses at {d['crossing_rad_s'] / (2 * math.pi):.4g} Hz)"
        line = f"delay margin (continuous loop, 1 - L(s) e^(-s tau) = 0): {margin}"
        if d["least_damping_at_loop_delay"] is not None:
            line += (f"; at this schedule's loop delay {d['loop_delay_s'] * 1e3:.4g} ms the least damping is "
                     f"{d['least_damping_at_loop_delay']:.4f}")
            if "latency_du_s" in (rep.get("sampled") or {}):      # the delayed model delays both alike
                line += f" (u and du delayed alike; the schedule's latency is {latency_text(rep['sampled'])})"
        lines.append(line)
    sp = rep.get("sampled")
    if sp and sp.get("applicable"):
        lines.append(f"sampled loop (T = {sp['period_s'] * 1e3:.4g} ms, plant step {sp['plant_step_s'] * 1e3:.4g} ms, "
                     f"latency {latency_text(sp)}): {'STABLE' if sp['stable'] else 'UNSTABLE'}, "
                     f"spectral radius {radius_text(sp['spectral_radius'])}, {len(sp['modes'])} oscillating modes, "
                     f"least damping of the loop's own {fmt(sp['least_damping'], missing='-')}")
    elif sp:
        lines.append(f"sampled loop: not modelled ({sp['reason']})")
    for t in rep["targets"]:
        if t["period_s"] is None:
            continue
        if not all(math.isfinite(t[k] if t[k] is not None else math.nan)
                   for k in ("loop_phase_deg", "sampled_loop_phase_deg", "phase_cost_deg")):
            lines.append(f"at {t['hz']:.4g} Hz: loop phase not defined (a pole of the plant at this frequency: an "
                         "undamped plant's natural frequency)")
            continue
        lines.append(f"at {t['hz']:.4g} Hz: loop phase {t['loop_phase_deg']:.2f} deg continuous, "
                     f"{t['sampled_loop_phase_deg']:.2f} deg sampled (T = {t['period_s'] * 1e3:.4g} ms, "
                     f"loop delay {t['loop_delay_s'] * 1e3:.4g} ms, moving average {t['ma_window']}): "
                     f"the schedule costs {-t['phase_cost_deg']:.2f} deg (sampling, delay and averaging)")
    return "\n".join(lines)

"""The performance targets, each with the ratio ``bench`` measured and whether it is met
(from one report: every ratio comes from one interleaved run)."""
from __future__ import annotations


def _row(target: str, value, limit: float, fmt: str = ".2f", unit: str = "x") -> dict:
    if value is None:
        return {"target": target, "measured": "not measured", "met": None}
    shown = f"{value:{fmt}}{unit}" if unit == "x" else f"{value:{fmt}} {unit}"
    return {"target": target, "measured": shown, "met": bool(value <= limit)}


def targets(report: dict) -> list:
    """[{"target", "measured", "met"}] for the report's numbers (None: not measured)."""
    rows = []
    cases = {c["case"]: c for c in (report.get("end_to_end") or {}).get("cases", []) if "error" not in c}
    for name in ("sdof-paper", "mdof-paper"):
        c, alone = cases.get(f"run {name}"), cases.get(f"loop alone {name}")
        start = cases.get(f"FMUs' start + loop {name}")
        row = _row(f"`run {name}` at most 1.3x its stepping loop", c and c["over_loop"], 1.3)
        floors = ([f"the loop alone in a new process: {alone['over_loop']:.2f}x"] if alone else []) + \
            ([f"the FMUs' start with no master, plus the loop: {start['over_loop']:.2f}x"] if start else [])
        if c and floors:        # the floors under it: the same loop in a new process, nothing after
            row["measured"] += f" ({'; '.join(floors)})"
        rows.append(row)
    point = cases.get("sweep point sdof-paper")
    rows.append(_row("a sweep point's time beyond its loop at most 10 % of it",
                     point and 100 * point["beyond_loop"], 10.0, ".1f", "%"))
    for k, v in ((report.get("end_to_end") or {}).get("light") or {}).items():
        rows.append(_row(f"`pipo-cosim {k}` under 0.3 s of import", v.get("import_s"), 0.3, ".3f", "s"))
    fmus = report.get("fmu_calls") or []
    for kind, limit, label in (("get_real", 1.5, "fmi2GetReal"), ("set_real", 1.5, "fmi2SetReal"),
                               ("do_step", 2.0, "fmi2DoStep")):
        for r in fmus:
            rows.append(_row(f"{r['fmu']} {label} at most {limit:g}x the empty FMU's", r[f"{kind}_ratio"], limit))
    systems = list(report.get("systems", [])) + [s for group in (report.get("scaling") or {}).values() for s in group]
    for s in systems:      # the compiled loop against the same calls made from compiled code
        if "orchestrator_over_floor_same_calls_compiled" in s:
            rows.append(_row(f"orchestrator at most 1.15x its same-calls floor (compiled): {s['system']}",
                             s["orchestrator_over_floor_same_calls_compiled"], 1.15))
        else:
            rows.append(_row(f"orchestrator at most 1.15x its same-calls floor: {s['system']}",
                             s.get("orchestrator_over_floor_same_calls"), 1.15))
    single = next((s for s in report.get("systems", []) if "single-rate" in s["system"]), None)
    rows.append(_row("single-rate at most 1.0x Ecos pinned to one core",
                     single and single.get("orchestrator_over_ecos-1core"), 1.0))
    return rows


def markdown(report: dict) -> list:
    lines = ["", "| target | measured | met? |", "|---|---|---|"]
    for r in targets(report):
        met = "-" if r["met"] is None else ("yes" if r["met"] else "no")
        lines.append(f"| {r['target']} | {r['measured']} | {met} |")
    return lines

"""A sweep's report for the rows finished: ``sweep.md`` and its figures.

- ``sweep.md``: over the first two axes of more than one value (one: a column; the others
  at their first value), each cell the co-simulation's least damping (its modal fit, or
  "unstable") / the verdict's for the loop as scheduled, marked by the model it came from:
  none for the sampled loop (``sampled.py``), "(d)" for the continuous loop with the run's
  loop delay (``delay.py``; the servo, jitter), "(c)" for the continuous loop.
- ``damping_vs_delay.png``: least damping against the loop delay, one colour per value of
  the swept axes other than the delays (the controller period as T); the legend lists only
  what is drawn.
- ``stability_map.png``: over the first two swept axes, with their units.

Cells and points are found by their point key (exact values), not by rounded numbers.
"""
from __future__ import annotations

import math
from pathlib import Path

from ..cosim.figures import new_figure, save_figure
from ..cosim.results import atomic_text
from .sweep_grid import point_key


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _short(v, prefix="") -> str:
    f = _num(v)
    return "n/a" if math.isnan(f) else f"{prefix}{f:.4f}"


def theory_damping(row) -> tuple:
    """(least damping, model): the verdict's for the loop as scheduled (``theory_damping``,
    ``theory_model``); a row written before those columns: the sampled loop's where it
    applies, else the continuous loop's at the run's loop delay."""
    if row.get("theory_model"):
        return _num(row.get("theory_damping")), row["theory_model"]
    if not math.isnan(_num(row.get("sampled_damping"))):
        return _num(row["sampled_damping"]), "sampled"
    return _num(row.get("theory_delay_damping")), "delayed"      # the continuous loop at the loop delay


MARKS = {"sampled": "", "delayed": " (d)", "continuous": " (c)"}
NOTES = {" (d)": "(d): the verdict of the continuous loop with a transport delay equal to the run's loop delay "
                 "(the delayed model); the sampled-loop model does not cover that run (a servo actuator, jitter, or a "
                 "controller period that is no whole number of plant steps: sweep.csv's theory_reason says which).",
         " (c)": "(c): the verdict of the continuous loop (no sampling or delay modelled)."}


def _cell(r) -> str:
    if r is None:
        return ""
    if r["status"] != "complete":
        return r["status"]
    value, model = theory_damping(r)
    mark = MARKS.get(model, f" ({model})")
    if r["stable"] == "False":
        return f"unstable / {_short(value)}{mark}"
    if r["stable"] != "True":       # not judged (the window too short for the slowest mode)
        return f"not judged / {_short(value)}{mark}"
    return f"{_short(r['modal_damping'])} / {_short(value)}{mark}"


def write_pivot(out: Path, spec, rows: list, warnings=()) -> None:
    """sweep.md (see the module's docstring), with the sweep's ``warnings`` under its title."""
    multi = [a for a in spec.axes if len(a.values) > 1]
    total = len(spec.points())
    done = f"{len(rows)} run{'s' if len(rows) != 1 else ''}" + (
        f" of the {total} points (the sweep was stopped: rerun with the same --out to finish it)"
        if len(rows) < total else "")
    lines = [f"# sweep of {spec.scenario}", "", f"{done}; columns as in "
             "sweep.csv (swept values rounded there; exact in sweep.json).", ""]
    lines += [f"warning: {w}" for w in warnings] + ([""] if warnings else [])
    ax_r, ax_c = (multi + [None, None])[:2]
    if ax_r is None and spec.axes:
        ax_r = spec.axes[0]
    if ax_r is not None:
        lines += _table(spec, rows, ax_r, ax_c)
    atomic_text(out / "sweep.md", "\n".join(lines))


def _table(spec, rows: list, ax_r, ax_c) -> list:
    """The lines of the table over ``ax_r`` (rows) and ``ax_c`` (columns; None: one
    column), the other axes at their first value, and the notes its marks need."""
    first = {a.name: a.values[0] for a in spec.axes}
    by_key = {r["point"]: r for r in rows}
    col_values = ax_c.values if ax_c is not None else [None]

    def row_at(rv, cv):
        values = [rv if a is ax_r else cv if a is ax_c else first[a.name] for a in spec.axes]
        return by_key.get(point_key(spec.axes, values))

    cells = {(rv, cv): _cell(row_at(rv, cv)) for rv in ax_r.values for cv in col_values}
    others = [f"{a.name} = {spec.shown(a, a.values[0])}" for a in spec.axes if a not in (ax_r, ax_c)]
    lines = [f"least damping: co-simulation (modal fit) / theory (the verdict for the loop as scheduled, the sampled "
             f"loop unless marked); rows {ax_r.name}" + (f", columns {ax_c.name}" if ax_c is not None else "")
             + (f"; {', '.join(others)}" if others else ""), ""]
    heads = [spec.shown(ax_c, v) for v in col_values] if ax_c is not None else ["co-simulation / theory"]
    corner = f"{ax_r.name} \\ {ax_c.name}" if ax_c is not None else ax_r.name
    lines.append(f"| {corner} | " + " | ".join(heads) + " |")
    lines.append("|---" * (len(heads) + 1) + "|")
    for rv in ax_r.values:
        lines.append(f"| {spec.shown(ax_r, rv)} | " + " | ".join(cells[(rv, cv)] for cv in col_values) + " |")
    lines.append("")
    for mark, note in NOTES.items():
        if any(c.endswith(mark) for c in cells.values()):
            lines += [note, ""]
    return lines


def _axis_label(axis, units: dict) -> tuple:
    """(label, scale): times in ms; other values in their unit where known."""
    if axis.is_time:
        return f"{axis.name} (ms)", 1e3
    unit = units.get(axis.name)
    return (f"{axis.name} ({unit})" if unit else axis.name), 1.0


def _series_label(axis, value: str) -> str:
    if axis.kind == "step" and axis.target == "controller":
        return f"T = {_num(value) * 1e3:g} ms"
    return f"{axis.name} = {value}"


def _damping_vs_delay(out: Path, spec, rows: list) -> None:
    # one series per value of every swept axis but the delays (whose points the loop delay
    # orders): a line never joins points that differ in anything else
    series = [a for a in spec.axes if a.kind != "delay" and len(a.values) > 1]
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r.get(a.column) for a in series), []).append(r)
    fig, ax = new_figure(size=(8, 5))
    def order(kv):
        return [(_num(v) if math.isfinite(_num(v)) else math.inf, str(v)) for v in kv[0]]
    for i, (key, group) in enumerate(sorted(groups.items(), key=order)):
        group = sorted(group, key=lambda r: _num(r["loop_delay_s"]))
        d = [_num(r["loop_delay_s"]) * 1e3 for r in group]
        label = ", ".join(_series_label(a, v) for a, v in zip(series, key))
        # the theory at the swept points only, marked there: a line between them is no curve (a peak of
        # the damping between two delays is not on it)
        for column, style, what in (("modal_damping", "o", "co-sim, modal fit"),
                                    ("sampled_damping", "x-", "sampled theory at the swept points"),
                                    ("theory_delay_damping", "+:", "continuous theory at the loop delay, swept points")):
            y = [_num(r[column]) for r in group]
            if any(math.isfinite(v) for v in y):          # the legend lists only what is drawn
                ax.plot(d, y, style, color=f"C{i % 10}", lw=1 if style.endswith(":") else 1.0,
                        label=f"{label} ({what})" if label else what)
    ax.set_xlabel("loop delay (ms)")
    ax.set_ylabel("least damping ratio (-)")
    ax.set_title(f"sweep of {Path(spec.scenario).stem}")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    save_figure(fig, out / "damping_vs_delay.png")


def _stability_map(out: Path, ax_x, ax_y, rows: list, units: dict) -> None:
    (lx, sx), (ly, sy) = _axis_label(ax_x, units), _axis_label(ax_y, units)
    fig, ax = new_figure(size=(7, 5))
    for r in rows:
        x, y = _num(r[ax_x.column]) * sx, _num(r[ax_y.column]) * sy
        color = {"True": "tab:green", "False": "tab:red"}.get(r.get("stable"), "tab:gray")     # gray: not judged
        ax.plot(x, y, "s", ms=14, color=color, alpha=0.6)
        th = r.get("theory_stable") if r.get("theory_model") else r.get("sampled_stable")
        if th in ("True", "False"):
            ax.plot(x, y, "o" if th == "True" else "x", ms=6, color="k")
    ax.set_xlabel(lx)
    ax.set_ylabel(ly)
    ax.set_title("stability: squares the co-simulation (green stable, red not, gray not judged),\nmarks the theory's verdict for "
                 "the loop as scheduled (o stable, x unstable)", fontsize=8)
    save_figure(fig, out / "stability_map.png")


def write_plots(out: Path, spec, rows: list, units: dict | None = None) -> list:
    """damping_vs_delay.png and, with two swept axes, stability_map.png; the names written.
    ``units``: {axis name: unit} of the parameter axes."""
    if not rows:
        return []
    _damping_vs_delay(out, spec, rows)
    written = ["damping_vs_delay.png"]
    multi = [a for a in spec.axes if len(a.values) > 1]
    if len(multi) >= 2:
        _stability_map(out, multi[0], multi[1], rows, units or {})
        written.append("stability_map.png")
    return written

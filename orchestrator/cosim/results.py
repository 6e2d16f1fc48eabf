"""Result files of a run (results.csv, summary.json), written atomically, and the run's
general facts for summary.json.

Every file is written to ``NAME.part`` and renamed into place (``atomic_write``), so a
crash never leaves a half-written file under its final name; ``summary.json`` says whether
the run completed.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

from . import native


def atomic_write(path: Path, write, binary: bool = False) -> None:
    """Write ``path`` through ``write(fh)`` into ``path.part`` (``path.PID.part`` where that
    is taken: another process writing the same file), then rename it into place; a write
    that fails (a full disk) removes its part."""
    path = Path(path)
    part = path.with_name(path.name + ".part")
    options = {} if binary else {"encoding": "utf-8", "newline": ""}
    try:
        fh = open(part, "xb" if binary else "x", **options)
    except FileExistsError:
        part = path.with_name(f"{path.name}.{os.getpid()}.part")
        fh = open(part, "wb" if binary else "w", **options)
    try:
        with fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(part, path)
    except BaseException as exc:
        part.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:   # say which file
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise


def atomic_text(path: Path, text: str) -> None:
    atomic_write(path, lambda fh: fh.write(text))


def remove_stale(folder: Path, names, written) -> list:
    """Remove the files of ``names`` (outputs a command writes only in some cases) that are
    in ``folder`` but not in ``written`` (what this command wrote): an earlier command's in
    the same folder, which would be read as this one's. The names removed."""
    removed = []
    for name in names:
        if name not in written and (Path(folder) / name).is_file():
            (Path(folder) / name).unlink()
            removed.append(name)
    return removed


def fmt(value, spec: str = ".4f", missing: str = "n/a") -> str:
    """A number for a report line: ``missing`` for None."""
    return missing if value is None else format(value, spec)


HELPER_SHARE = 0.25         # of the rows a helper formats, after inking the plot (0.13-0.19 s for mdof-paper)
HELPER_VALUES = 32768       # fewer values (rows times columns, about 25 ms of formatting) are all formatted here


def write_csv(path: Path, time, signals: dict, header_lines=(), helper=None) -> None:
    """``time`` then one column per signal, 17 significant digits (reads back bit for bit);
    ``header_lines`` (each starting with ``#``) go before the column names. ``helper`` (a
    ``helper.Helper``), when the formatting is in pure Python (0.8 us a value, against 0.04
    compiled): the last ``HELPER_SHARE`` of the rows are formatted there while the first are
    formatted here; here if that fails. The file is the same either way."""
    names = list(signals)
    import numpy as np
    data = np.column_stack([time] + [signals[n] for n in names]) if len(time) else np.empty((0, len(names) + 1))
    shared = helper is not None and native.csv_text is None and data.size >= HELPER_VALUES
    split = len(data) - int(HELPER_SHARE * len(data)) if shared else len(data)
    tail = helper.submit(csv_text, data[split:]) if split < len(data) else None

    def write(fh):
        fh.writelines(f"{line}\n" for line in header_lines)
        fh.write(",".join(["time"] + names) + "\n")
        fh.writelines(csv_rows(data[:split]))
        if tail is not None:
            fh.write(_taken(tail, data[split:]))
    atomic_write(path, write)


def csv_text(data) -> str:
    """``csv_rows`` of ``data`` as one string (a helper's job)."""
    return "".join(csv_rows(data))


def _taken(job, data) -> str:
    from .helper import HelperFailed
    try:
        return job.result()
    except HelperFailed:
        return csv_text(data)


def csv_rows(data, block: int = 2048):
    """The rows of a 2-D array as CSV text, 17 significant digits (``%.17g``, what
    ``numpy.savetxt`` writes, character for character): compiled (``native.csv_text``)
    where it was built, else a block of rows per ``%``, or column by column when enough
    columns repeat another or hold one value (``_by_column``)."""
    if data.shape[1] == 0:
        return
    if native.csv_text is not None:
        import numpy as np
        rows = max(1, NATIVE_VALUES // data.shape[1])
        for i in range(0, len(data), rows):
            yield native.csv_text(np.ascontiguousarray(data[i:i + rows], dtype=np.float64))
        return
    yield from python_csv_rows(data, block)


NATIVE_VALUES = 1 << 14    # values per compiled call: about half a megabyte of text, written while the cache holds it


def python_csv_rows(data, block: int = 2048):
    """``csv_rows`` in pure Python (the compiled version's twin)."""
    if len(data) >= block:
        kinds = _column_kinds(data)
        if _repeated(kinds) >= REPEATS_BY_COLUMN:
            yield _by_column(data, kinds)
            return
    row = ",".join(["%.17g"] * data.shape[1]) + "\n"
    for i in range(0, len(data), block):
        part = data[i:i + block]
        yield (row * len(part)) % tuple(part.ravel().tolist())


REPEATS_BY_COLUMN = 3      # columns to skip formatting (0.8 us a value) that pay for joining rows of strings (1.4 us a row)


def _column_kinds(data) -> list:
    """Per column of ``data``: (its bytes, whether it holds one value throughout). Columns
    with the same bytes repeat each other."""
    return [(col.tobytes(), _one_value(col)) for col in data.T]


def _repeats(data) -> int:
    """How many of ``data``'s columns equal an earlier column or hold one value throughout."""
    return _repeated(_column_kinds(data))


def _repeated(kinds) -> int:
    """``_repeats`` from the ``_column_kinds``: the repeats, and each distinct one-value column."""
    distinct = set(kinds)
    return len(kinds) - len(distinct) + sum(one for _, one in distinct)


def _one_value(col) -> bool:
    """Whether every entry of ``col`` has the same bits (0.0 and -0.0 differ)."""
    bits = col.view(f"u{col.itemsize}")
    return bool((bits == bits[0]).all())


def _by_column(data, kinds) -> str:
    """``data`` as CSV text, each distinct column formatted once (a repeated one, or one of
    a single value, costs nothing more), then joined row by row; ``kinds`` its
    ``_column_kinds``."""
    n, done, columns = len(data), {}, []
    for col, (key, one) in zip(data.T, kinds):
        if key not in done:
            if one:
                done[key] = ["%.17g" % col[0]] * n
            else:
                done[key] = (("%.17g\n" * n) % tuple(col.tolist())).split("\n")[:n]
        columns.append(done[key])
    return "\n".join(map(",".join, zip(*columns))) + "\n"


RECORD = ("both", "outputs", "inputs")


def recorded(signals: dict, inputs, record: str = "both", keep=()) -> dict:
    """The columns of results.csv: ``record`` "both" (every signal), "outputs" (without the
    connected ``inputs``) or "inputs" (only those); the signals in ``keep`` always (the
    analysis signal, which the summary's numbers are read from)."""
    if record not in RECORD:
        raise ValueError(f"record = {record!r} is not one of {', '.join(RECORD)}")
    inputs, keep = set(inputs), set(keep)
    return {k: v for k, v in signals.items()
            if record == "both" or k in keep or (k in inputs) == (record == "inputs")}


def strict_json(value):
    """``value`` as strict JSON holds it (RFC 8259 has no NaN or Infinity, which ``json``
    writes by default and JavaScript, jq and most parsers refuse): a number that is not
    finite (nan, inf) becomes None, null in the file, as a value not computable is."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def write_summary(path: Path, summary: dict) -> None:
    """summary.json: strict JSON (``strict_json``); other values (a path) as their text."""
    atomic_write(path, lambda fh: json.dump(strict_json(summary), fh, indent=2, default=str, allow_nan=False))


def signal_units(loaded: dict, names) -> dict:
    """{"instance.variable": unit} of recorded signals whose unit is known
    (``fmu_access.variable_unit``: declared, or stated in parentheses in the description);
    ``loaded``: the system's FMUs by instance."""
    from .fmu_access import variable_unit
    out = {}
    for name in names:
        inst, _, var = name.partition(".")
        lf = loaded.get(inst)
        v = lf.variables.get(var) if lf is not None else None
        unit = variable_unit(lf, v) if v is not None else ""
        if unit:
            out[name] = unit
    return out


def run_facts(scn, system, run) -> dict:
    """What summary.json says of any run: the schedule, how it ended (``terminated_by`` when
    an FMU ended it), the step counts, and the outputs not recorded (String ones)."""
    t = run.time
    facts = {
        "scenario": scn.name,
        "source": str(scn.source) if scn.source else None,
        "status": run.status,
        "incomplete": run.status != "complete",
        "error": run.error,
        "stop_time": float(scn.stop_time),
        "simulated_until": float(t[-1]) if len(t) else 0.0,
        "algorithm": scn.algorithm.value,
        "order": system.order_names,
        "ticks_per_second": system.tb.ticks_per_second,
        "instances": {n: {"fmu": i.fmu, "path": str(system.paths[n]), "step_size": float(i.step_size),
                          "step_size_exact": str(i.step_size), "offset": float(i.offset)}
                      for n, i in scn.instances.items()},
        "connections": [{"from": c.src, "to": c.dst, "delay": float(c.delay)} for c in scn.connections],
        "signals": list(run.signals),
        "units": signal_units(system.loaded, run.signals),
        "wall_time_s": run.wall_time_s,
        "steps": run.steps,
    }
    facts.update(run.extra)
    not_recorded = getattr(system, "not_recorded", [])
    if not_recorded:
        facts["not_recorded"] = {"signals": not_recorded,
                                 "note": "String outputs are not recorded: results.csv holds numbers only"}
    return facts

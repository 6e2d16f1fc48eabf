"""Command-line style overrides of a scenario document, checked with the file as one.

``apply`` changes a copy of the document and remembers, for every key it set, the override
as the user wrote it (``origins``: ``instances.controller.parameters.g1`` ->
``--set controller.g1=0.2``). ``scenario_with_overrides`` checks the result with
``scenario.scenario_from_dict`` and names every problem and warning of an overridden key by
its override, so the file is not blamed for what the command line did, and the problems of
the overrides and of the file come in one message. ``attribute`` does the same for the
problems found later against the FMUs.
"""
from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field

from .errors import COMMAND_LINE, InputError
from .scenario import closest, parse_toml, scenario_from_dict


@dataclass(frozen=True)
class Applied:
    """One override: ``text`` as written, the document ``key`` it set, the file's value
    (``old``, None where the file had none) and the new one."""

    text: str
    key: str
    old: object
    new: object


@dataclass
class Overridden:
    doc: dict
    origins: dict = field(default_factory=dict)     # document key -> override text (a bad one: itself)
    problems: list = field(default_factory=list)    # overrides that name nothing
    applied: list = field(default_factory=list)     # Applied, in the order given


def _parse_value(text: str, where: str):
    try:
        return parse_toml(f"v = {text}", where)["v"]
    except InputError:
        return text  # a bare word: keep it as a string (e.g. mode:1), checked later


def cli_label(kind: str, target: str, value) -> str:
    """An override as typed on the command line: ``--set controller.g1=0.2``."""
    if kind == "instance_keys":            # --jitter INSTANCE=SECONDS[:SEED] sets jitter and jitter_seed
        inst, key = target.split(".", 1)
        return {"jitter": f"--jitter {inst}={value}", "jitter_seed": f"--jitter {inst}=...:{value}"}.get(
            key, f"{target}={value}")
    flag = {"set": "--set", "steps": "--step", "delays": "--delay"}.get(kind)
    if flag:
        return f"{flag} {target}={value}"
    return f"--{kind.replace('_', '-')} {value}"


def whole_items(instance_keys: dict, fallback=cli_label):
    """A ``label`` for ``apply`` that names a --jitter item whole, as given, for both keys it
    sets (``plant=1e-5:3``: jitter and jitter_seed); ``fallback`` names the rest.
    ``instance_keys``: the overrides' {"instance": {"jitter": s, "jitter_seed": n}}."""
    def label(kind, target, value):
        inst, _, key = target.partition(".")
        keys = instance_keys.get(inst, {}) if kind == "instance_keys" else {}
        if key in ("jitter", "jitter_seed") and "jitter" in keys:
            seed = f":{keys['jitter_seed']}" if "jitter_seed" in keys else ""
            return f"--jitter {inst}={keys['jitter']}{seed}"
        return fallback(kind, target, value)
    return label


def apply(doc: dict, set=None, steps=None, delays=None, stop_time=None, algorithm=None,
          instance_keys=None, output_interval=None, output_variables=None, analysis_start=None,
          label=cli_label) -> Overridden:
    """A copy of a scenario document with the overrides applied; never raises for a bad one.

    ``set``: {"instance.variable": value} parameters (a string value is parsed as TOML);
    ``steps``: {"instance": step size}; ``delays``: {"instance.input" or "src->dst": s};
    ``instance_keys``: {"instance": {"jitter": s, "jitter_seed": n, "offset": s}};
    ``output_interval`` (s), ``output_variables`` (glob patterns on "instance.variable"),
    ``analysis_start`` (s): ``simulation.output_interval``, ``simulation.output_variables``
    and ``analysis.start``;
    ``label(kind, target, value)``: how an override is named in messages (``cli_label``)."""
    out = Overridden(copy.deepcopy(doc))
    doc = out.doc
    instances = doc.get("instances", {}) if isinstance(doc.get("instances"), dict) else {}

    def put(table, key, value, path, kind, target, raw):
        text = label(kind, target, raw)
        out.applied.append(Applied(text, path, table.get(key), value))
        out.origins[path] = text
        table[key] = value

    def bad(text, message):
        if f"{text}: {message}" not in out.problems:       # one item setting two keys: said once
            out.problems.append(f"{text}: {message}")
        out.origins.setdefault(text, text)

    def parsed(value, where):
        return _parse_value(value, where) if isinstance(value, str) else value

    def instance(inst, kind, target, value):
        if inst in instances and isinstance(instances[inst], dict):
            return instances[inst]
        bad(label(kind, target, value), f"unknown instance '{inst}'{closest(inst, instances)}")
        return None

    for target, value in (set or {}).items():
        inst, _, var = str(target).partition(".")
        if not var:
            bad(label("set", target, value), "expected INSTANCE.VARIABLE=VALUE")
        elif (table := instance(inst, "set", target, value)) is not None:
            params = table.setdefault("parameters", {})
            if isinstance(params, dict):
                put(params, var, parsed(value, target), f"instances.{inst}.parameters.{var}", "set", target, value)
    for inst, value in (steps or {}).items():
        if (table := instance(inst, "steps", inst, value)) is not None:
            put(table, "step_size", parsed(value, inst), f"instances.{inst}.step_size", "steps", inst, value)
    for inst, keys in (instance_keys or {}).items():
        for key, value in keys.items():
            if (table := instance(inst, "instance_keys", f"{inst}.{key}", value)) is not None:
                put(table, key, parsed(value, key), f"instances.{inst}.{key}", "instance_keys", f"{inst}.{key}", value)
    _delays(out, delays or {}, label, parsed, put, bad)
    sim = doc.setdefault("simulation", {})
    if isinstance(sim, dict):
        if stop_time is not None:
            put(sim, "stop_time", parsed(stop_time, "stop_time"), "simulation.stop_time", "stop_time", "", stop_time)
        if algorithm is not None:
            put(sim, "algorithm", algorithm, "simulation.algorithm", "algorithm", "", algorithm)
        if output_interval is not None:
            put(sim, "output_interval", parsed(output_interval, "output_interval"), "simulation.output_interval",
                "output_interval", "", output_interval)
        if output_variables is not None:
            put(sim, "output_variables", list(output_variables), "simulation.output_variables", "output_variables",
                "", " ".join(output_variables))
    analysis = doc.setdefault("analysis", {}) if analysis_start is not None else None
    if isinstance(analysis, dict):
        put(analysis, "start", parsed(analysis_start, "analysis_start"), "analysis.start", "analysis_start", "",
            analysis_start)
    return out


def _delays(out: Overridden, delays: dict, label, parsed, put, bad) -> None:
    conns = out.doc.get("connections", []) if isinstance(out.doc.get("connections"), list) else []
    for key, value in delays.items():
        src, arrow, dst = str(key).partition("->")
        if not arrow:
            src, dst = None, str(key)
        matches = [(i, c) for i, c in enumerate(conns, start=1) if isinstance(c, dict) and c.get("to") == dst.strip()
                   and (src is None or c.get("from") == src.strip())]
        into = [c.get("from") for c in conns if isinstance(c, dict) and c.get("to") == dst.strip()]
        if not matches and into:        # the input is connected, from another output
            bad(label("delays", key, value), f"no connection from '{src.strip()}' to '{dst.strip()}': "
                f"'{dst.strip()}' is connected from {', '.join(repr(f) for f in into)}")
        elif not matches:
            bad(label("delays", key, value), f"no connection to '{dst.strip()}'"
                f"{closest(dst.strip(), [c.get('to') for c in conns if isinstance(c, dict)])}")
        for i, c in matches:
            put(c, "delay", parsed(value, key), f"connections[{i}].delay", "delays", key, value)


def attribute(messages, origins: dict) -> list:
    """Messages that begin with an overridden key ("instances.controller.step_size: ...")
    named by the override instead ("--step controller=0.2: ..."); a message of the file's
    own key that names an overridden one ("analysis.start: 25 s must be before stop_time")
    says which override set that ("...; stop_time set by --stop-time 3")."""
    out = []
    for m in messages:
        key = m.split(":", 1)[0]
        if key in origins:
            out.append(origins[key] + m[len(key):])
            continue
        named = [note for k, label in origins.items()
                 if k != key and k != label and _related(k, key)      # k == label: an override that set no key
                 and re.search(rf"(?<![\w.]){re.escape(k.rsplit('.', 1)[-1])}(?!\w)", m[len(key):])
                 and (note := f"{k.rsplit('.', 1)[-1]} set by {label}") not in m]     # once, named again or not
        out.append(m + (f" ({'; '.join(named)})" if named else ""))
    return out


def _related(overridden: str, key: str) -> bool:
    """Whether a message about ``key`` may be about the ``overridden`` key it names: a key
    of the whole scenario (``simulation.stop_time``), or one of the same instance."""
    if not overridden.startswith(("instances.", "connections")):
        return True
    parts = key.split(".")
    return key.startswith("instances.") and len(parts) > 1 and overridden.startswith(f"instances.{parts[1]}.")


def with_command_line(where: str | None) -> str:
    """Where problems of the command line's, said with those of ``where``, are: both."""
    return blamed(where, own=where not in (None, COMMAND_LINE), overridden=True)


def blamed(where: str | None, *, own: bool, overridden: bool) -> str | None:
    """Whose problems they are: ``where`` (the file) where they are its ``own`` alone, the
    command line where they are all the overrides', else both ("FILE and the command line")."""
    if not overridden:
        return where
    if not own or not where:
        return COMMAND_LINE
    if where == COMMAND_LINE or where.endswith(f" and the {COMMAND_LINE}"):
        return where
    return f"{where} and the {COMMAND_LINE}"


def attributed_error(exc: InputError, origins: dict, where: str | None) -> InputError:
    """``exc`` with its problems named by their overrides; blamed on ``where`` (the file),
    the command line, or both (``blamed``)."""
    problems = attribute(exc.problems, origins)
    labels = set(origins.values())
    own = [p for p in problems if not any(p.startswith(label + ":") for label in labels)]
    joint = any(f"set by {label}" in p for p in own for label in labels)    # the file's key, with an override's value
    return InputError(problems, blamed(where, own=bool(own), overridden=joint or len(own) < len(problems)))


def attributed_refusals(refusals, origins: dict, where: str | None) -> InputError:
    """An InputError of FMU refusals, each ``(key, message, words)``: "instances.X", the
    message naming it, and the FMU's own words in it. Each is named by the overrides of X's
    parameters that the FMU's words name ("--set plant.k1=-100 (instances.plant): ...");
    blamed on ``where``, the command line, or both (``blamed``)."""
    out, own, overridden = [], False, False
    for key, message, words in refusals:
        prefix = key + ".parameters."
        labels = [label for k, label in origins.items()
                  if k.startswith(prefix) and re.search(rf"(?<![\w.\[]){re.escape(k[len(prefix):])}(?![\w\[])", words)]
        own, overridden = own or not labels, overridden or bool(labels)
        rest = message[len(key):] if message.startswith(key) else ": " + message
        out.append(f"{', '.join(labels)} ({key}){rest}" if labels else message)
    return InputError(out, blamed(where, own=own, overridden=overridden))


def scenario_with_overrides(doc: dict, name: str, source=None, strict_times: bool = False,
                            label=cli_label, **overrides):
    """The checked ``Scenario`` of a document with overrides (``apply``), problems of the
    overrides and of the file together, each named as the user wrote it; the scenario
    keeps ``origins`` (for ``attribute``) and ``applied`` (for an echo)."""
    where = str(source) if source else name
    ov = apply(doc, label=label, **overrides)
    try:
        scn = scenario_from_dict(ov.doc, name, source, collect=True, strict_times=strict_times)
    except InputError as exc:
        raise attributed_error(InputError(ov.problems + exc.problems, where), ov.origins, where) from None
    scn.deferred_problems = attribute(ov.problems + scn.deferred_problems, ov.origins)
    scn.warnings = attribute(scn.warnings, ov.origins)
    scn.origins, scn.applied = ov.origins, ov.applied
    return scn


def echo(applied) -> str:
    """The overrides applied, as written, each with the value it replaced:
    "--set controller.g1=0.2 (file: 0.1), --stop-time 2 (file: 10.0)"."""
    olds: dict = {}
    for a in applied:            # an item that set two keys (--jitter SECONDS:SEED) said once
        olds.setdefault(a.text, []).append(a.old)
    return ", ".join(f"{text} ({_was(old)})" for text, old in olds.items())


def _was(olds: list) -> str:
    known = [str(o) for o in olds if o is not None]
    return f"file: {', '.join(known)}" if known else "not in the file"


def apply_overrides(doc: dict, **overrides) -> dict:
    """``apply``'s document; raises one InputError for overrides that name nothing."""
    ov = apply(doc, **overrides)
    if ov.problems:
        raise InputError(ov.problems, COMMAND_LINE)
    return ov.doc

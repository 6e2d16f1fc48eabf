"""The study's view of excitation: the ``Excitation`` FMU and the plant's ground motion.

- ``resolve_files``: a scenario check that makes an Excitation instance's relative
  ``file`` (kind 5, a CSV table) a path relative to the scenario's own folder, as an
  instance's ``fmu`` path is (one typed as an override: to the working directory), and
  reports a missing file before anything runs. (The FMU
  itself opens the path it is given, relative to the host's working directory.)
- ``ground_motion``: the ground displacement ``xg`` (m) and velocity ``vg`` (m/s) a plant
  sees, as functions of time for the continuous reference: from the model of the
  Excitation instance that drives them (``components.excitation``, the FMU's own code, a
  pure function of time), else from the recorded input (linear interpolation), else the
  input's constant value; ``ground_with_smoothness``: the same, with where it is smooth
  and how fast it varies, for the reference's steps.
- ``sine_drive``: the sine (frequency Hz, amplitude m) driving a plant's ``xg``, when one
  does: what a steady-state amplitude ratio is measured at.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from components import excitation as model

from ..cosim.fmu_access import parameter_value
from .roles import own_model

EXCITATION = "Excitation"
GROUND = ("xg", "vg")          # the plant's ground inputs: displacement (m), velocity (m/s)


def is_excitation(loaded) -> bool:
    return own_model(loaded) == EXCITATION


def resolve_files(scn, loaded: dict) -> list:
    """Make every Excitation ``file`` parameter an absolute path: a relative one from the
    scenario file is relative to the scenario's folder, one given as an override (the
    command line) to the working directory; the problems: a table (kind 5) whose file does
    not exist."""
    problems = []
    for name, lf in loaded.items():
        params = scn.instances[name].parameters
        file = params.get("file")
        if not is_excitation(lf) or not isinstance(file, str) or not file:
            continue
        typed = f"instances.{name}.parameters.file" in (getattr(scn, "origins", None) or {})
        path = Path(file).expanduser()
        if not path.is_absolute():
            path = (Path.cwd() if typed else scn.base_dir()) / path
            params["file"] = str(path)
        if parameter_value(lf, params, "kind") == model.Kind.TABLE and not path.is_file():
            relative = "the working directory" if typed else "the scenario's folder"
            problems.append(f"instances.{name}.parameters.file: {file!r} does not exist "
                            f"(looked for {path}; a relative path is relative to {relative})")
    return problems


def source_of(scn, port: str) -> str | None:
    """The output ("instance.variable") connected to the input ``port``, or None."""
    return next((c.src for c in scn.connections if c.dst == port), None)


def excitation_model(loaded, params: dict) -> model.Excitation:
    """The Excitation instance's signal as the FMU computes it (its own code and values)."""
    values = {name: parameter_value(loaded, params, name) for name in model.PARAMETERS if name in loaded.variables}
    return model.Excitation(**{name: v for name, v in values.items() if v is not None})


def _driven_by_excitation(scn, loaded, port: str):
    """(Excitation model, output name) when ``port`` is fed by an Excitation's y or dy."""
    src = source_of(scn, port)
    if src is None:
        return None
    inst, var = src.split(".", 1)
    if not is_excitation(loaded[inst]) or var not in ("y", "dy"):
        return None
    return excitation_model(loaded[inst], scn.instances[inst].parameters), var


def ground_from_run(scn, loaded: dict, plant: str) -> bool:
    """Whether ``ground_motion`` of the plant reads the run's recorded signals: a ground
    input connected to an FMU other than an Excitation (the reference then needs the run)."""
    return any(source_of(scn, f"{plant}.{var}") is not None and _driven_by_excitation(scn, loaded, f"{plant}.{var}")
               is None for var in GROUND)


def _one_model(scn, loaded: dict, plant: str):
    """The Excitation model whose y drives ``xg`` and whose dy drives ``vg``, or None."""
    both = [source_of(scn, f"{plant}.{var}") for var in GROUND]
    if both[0] is not None and both[0].endswith(".y") and both[1] == both[0][:-1] + "dy":
        driven = _driven_by_excitation(scn, loaded, f"{plant}.xg")
        if driven is not None:
            return driven[0]
    return None


def _port_sources(scn, loaded: dict, plant: str, signals=None) -> list:
    """For each ground input: ("model", Excitation model, 0 for y or 1 for dy), ("recorded",
    input name), or ("constant", value)."""
    out = []
    for var in GROUND:
        port = f"{plant}.{var}"
        driven = _driven_by_excitation(scn, loaded, port)
        if driven is not None:
            out.append(("model", driven[0], ("y", "dy").index(driven[1])))
        elif source_of(scn, port) is not None and signals is not None and port in signals:
            out.append(("recorded", port))
        else:
            out.append(("constant", float(parameter_value(loaded[plant], scn.instances[plant].parameters, var) or 0.0)))
    return out


def ground_motion(scn, loaded: dict, plant: str, time=None, signals=None):
    """``g(t) -> (xg m, vg m/s)`` of a plant, or None when neither input moves.

    Each input: from the Excitation model that drives it; else, when connected to another
    FMU, the recorded input (``signals`` on ``time``, linear interpolation); else its
    constant value (the scenario's, else the FMU's start value). An Excitation's y on
    ``xg`` and its dy on ``vg`` (its own rate, as the built-in ground scenarios connect
    them) is one evaluation of the model for both."""
    return _ground(scn, loaded, plant, time, signals)[0]


def ground_with_smoothness(scn, loaded: dict, plant: str, time=None, signals=None) -> tuple:
    """(``ground_motion``'s g, ``(rate rad/s, breaks s)``), or (None, None) when the ground
    does not move: both inputs are smooth between the times ``breaks`` and vary no faster
    than ``rate`` (``Excitation.smoothness``). A recorded input adds neither: it is a
    straight line between its samples, for a caller that integrates on their times ``time``."""
    g, models = _ground(scn, loaded, plant, time, signals)
    if g is None:
        return None, None
    rate, breaks = 0.0, set()
    for m in models:
        r, b = m.smoothness()
        rate = max(rate, r)
        breaks.update(b)
    return g, (rate, sorted(breaks))


def _ground(scn, loaded: dict, plant: str, time, signals) -> tuple:
    """(g or None, the Excitation models it evaluates): ``ground_motion``'s work, each
    model made once."""
    one = _one_model(scn, loaded, plant)
    if one is not None:
        return one.value, [one]            # t -> (y, dy): the same numbers as each part's
    parts, models = [], []
    moving = False
    for source in _port_sources(scn, loaded, plant, signals):
        if source[0] == "model":
            parts.append(lambda t, sig=source[1], j=source[2]: sig.value(t)[j])
            models.append(source[1])
            moving = True
        elif source[0] == "recorded":
            t_rec, v_rec = np.asarray(time, float), np.asarray(signals[source[1]], float)
            parts.append(lambda t, t_rec=t_rec, v_rec=v_rec: float(np.interp(t, t_rec, v_rec)))
            moving = True
        else:
            parts.append(lambda t, const=source[1]: const)
            moving = moving or source[1] != 0.0
    if not moving:
        return None, []
    xg, vg = parts
    return (lambda t: (xg(t), vg(t))), models


@dataclass(frozen=True)
class SineDrive:
    instance: str        # the Excitation instance
    frequency_hz: float
    amplitude: float     # m (peak)
    start_time: float    # s


def sine_drive(scn, loaded: dict, plant: str) -> SineDrive | None:
    """The sine on a plant's ``xg`` (an Excitation of kind 1 feeding it), or None."""
    src = source_of(scn, f"{plant}.xg")
    if src is None or not is_excitation(loaded[src.split('.', 1)[0]]) or not src.endswith(".y"):
        return None
    inst = src.split(".", 1)[0]
    lf, params = loaded[inst], scn.instances[inst].parameters
    if parameter_value(lf, params, "kind") != model.Kind.SINE:
        return None
    return SineDrive(inst, float(parameter_value(lf, params, "frequency")), float(parameter_value(lf, params, "amplitude")),
                     float(parameter_value(lf, params, "start_time")))


def excitation_signals(scn, loaded: dict) -> list:
    """The recorded outputs ``y`` of every Excitation instance ("instance.y")."""
    return [f"{name}.y" for name, lf in loaded.items() if is_excitation(lf)]


def top_frequency(loaded, params: dict) -> tuple | None:
    """(the highest frequency in an Excitation instance's signal, Hz; what it is) for the
    kinds that have one (``components.excitation``: a sine's frequency, a chirp's higher
    end, a noise's or a ground motion's ``bandwidth``), else None (a table, a pulse)."""
    kind = parameter_value(loaded, params, "kind")
    names = {model.Kind.SINE: ("frequency",), model.Kind.CHIRP: ("f_start", "f_stop"),
             model.Kind.NOISE: ("bandwidth",), model.Kind.GROUND: ("bandwidth",)}.get(kind)
    if names is None:
        return None
    values = [parameter_value(loaded, params, n) for n in names]
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return None
    what = {model.Kind.SINE: "sine", model.Kind.CHIRP: "chirp's top", model.Kind.NOISE: "noise's bandwidth",
            model.Kind.GROUND: "ground motion's bandwidth"}[kind]
    return float(max(values)), what


def aliasing_warnings(scn, loaded: dict) -> list:
    """One line per Excitation instance whose signal reaches above the Nyquist frequency of
    the interval an input takes it at: the consumer holds the source's value of its last
    communication point, so the signal is sampled at the slower of the two instances' steps
    (s), and above 1 / (2 step) Hz what arrives is aliased. The inputs named, by step."""
    late: dict = {}
    for c in scn.connections:
        name, consumer = c.src.split(".", 1)[0], c.dst.split(".", 1)[0]
        if name not in loaded or not is_excitation(loaded[name]) or consumer not in scn.instances:
            continue
        top = top_frequency(loaded[name], scn.instances[name].parameters)
        step = max(scn.instances[name].step_size or 0, scn.instances[consumer].step_size or 0)
        if top is not None and step and top[0] > 1.0 / (2.0 * float(step)):
            late.setdefault((name, top, float(step)), []).append(c.dst)
    return [f"instances.{name}: its {what} at {f:g} Hz is above {1.0 / (2.0 * step):g} Hz, the Nyquist frequency of "
            f"the {step:g} s steps at which {', '.join(inputs)} take{'s' if len(inputs) == 1 else ''} it: what "
            f"arrives is aliased" for (name, (f, what), step), inputs in late.items()]

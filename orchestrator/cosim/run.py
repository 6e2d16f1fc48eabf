"""One co-simulation of a planned ``System``: instantiate, initialise, step, record.

``run`` returns the recorded signals, the step counts and how the run ended; faults and
interrupts end it early but keep what was recorded (``status`` "failed", "diverged" or
"interrupted", with ``error``), up to and including the last communication point every
instance completed. An FMU that requests the end of the simulation (fmi2Discard with
fmi2Terminated true) ends it normally there: ``status`` "terminated", ``terminated_by``.
What the numbers mean is for the caller (a study) to say.

Before the first step, every connected input gets its producer's initial output (fetched
after fmi2ExitInitializationMode), instance by instance in the Gauss-Seidel order (also for
Jacobi), and a consumer's outputs are fetched again after its inputs are set where they
depend on them: the row at t = 0 shows outputs computed from the initial inputs.
"""
from __future__ import annotations

import gc
import time as _time
from dataclasses import dataclass, field

import numpy as np

from .algorithm import Stepper
from .errors import EndRequested, FmuCallError, InputError, PipoError
from . import fmu_access
from .fmu_access import FmuInstance, start_value
from .overrides import attributed_refusals
from .recording import DivergenceError, Recording

STATUSES = ("complete", "terminated", "failed", "diverged", "interrupted", "crashed")   # how a run ends
# (summary.json "status"; crashed: a run in a child process, ``run --isolate``, that died)


@dataclass
class Run:
    """What a co-simulation produced: ``time`` (s), ``signals`` {"instance.variable": array},
    ``steps`` {instance: number of steps}, ``status`` and ``error``, the stepping loop's
    ``wall_time_s`` (set-up and recording included, no analysis)."""

    time: np.ndarray
    signals: dict
    steps: dict
    status: str = "complete"
    error: str | None = None
    wall_time_s: float = 0.0
    extra: dict = field(default_factory=dict)     # "terminated_by": {"instance", "time"} of an FMU's request to end

    @property
    def interrupted(self) -> bool:
        return self.status == "interrupted"


def start_instances(system, names=None) -> dict:
    """Instantiate and initialise the system's instances (all, or ``names``) with the
    scenario's parameters and bind their stepped inputs and outputs: {name: FmuInstance}.

    An FMU that refuses its set-up is bad input: one InputError names every refusal. The
    caller closes the instances (``close_instances``), also after a failure."""
    scn, instances, refused = system.scn, {}, []
    try:
        for node in system.nodes:
            if names is not None and node.name not in names:
                continue
            inst = instances[node.name] = FmuInstance(node.name, system.loaded[node.name])
            try:
                inst.instantiate()
                inst.initialize(scn.instances[node.name].parameters, 0.0, float(scn.stop_time))
            except FmuCallError as exc:       # refused before anything ran: bad input
                words = exc.own_message() or str(exc.status)
                refused.append((f"instances.{node.name}", f"instances.{node.name}: "
                                f"{system.loaded[node.name].md.modelName} refused its set-up in {exc.function}: "
                                f"{words}", words))
        if refused:
            raise attributed_refusals(refused, getattr(scn, "origins", None) or {}, system.where)
        for node in system.nodes:
            if node.name in instances:
                instances[node.name].bind(node.inputs, node.outputs)
    except BaseException:
        close_instances(instances)
        raise
    return instances


def close_instances(instances: dict) -> None:
    for inst in instances.values():
        inst.close()


def _depends_on_inputs(loaded, inputs) -> bool:
    """Whether any output may depend on one of ``inputs`` (the model structure's
    dependencies; an output without a dependencies list depends on every input)."""
    names = set(inputs)
    if not loaded.md.outputs:            # no model structure to tell: assume they do
        return True
    for unknown in loaded.md.outputs:
        deps = unknown.dependencies
        if deps is None or any(v.name in names for v in deps):
            return True
    return False


def initial_exchange(system, instances: dict) -> list:
    """Every node's initial outputs after the initial exchange (see the module docstring):
    outputs fetched after initialisation; then, in ``system.init_order``, each consumer's
    inputs set from its producers' current initial outputs and its outputs fetched again
    where they depend on them."""
    nodes = system.nodes
    outs = [list(instances[n.name].get_outputs()) for n in nodes]
    for i in system.init_order:
        node = nodes[i]
        if not node.inputs:
            continue
        values = [0.0] * len(node.inputs)
        for ln in system.links:
            if ln.dst == i:
                values[ln.dst_pos] = outs[ln.src][ln.src_pos]
        inst = instances[node.name]
        inst.set_inputs(values)
        if node.outputs and _depends_on_inputs(system.loaded[node.name], node.inputs):
            outs[i] = list(inst.get_outputs())
    return outs


def _attach(system, instances: dict) -> None:
    """Give every node its FMU instance, initial outputs and expanded events."""
    initial = initial_exchange(system, instances)
    for node, outputs in zip(system.nodes, initial):
        inst = instances[node.name]
        node.slave = inst
        node.initial_outputs = outputs
        loaded = system.loaded[node.name]
        params = system.scn.instances[node.name].parameters
        starts = {v.name: start_value(v) for v in loaded.md.modelVariables}
        starts.update(params)
        node.events = system.events_for(node.name, starts)


def _recording(system, storage=None) -> Recording:
    """The run's rows: room for every record tick and the row ``record_stop`` may add."""
    return Recording([r[0] for r in system.record], len(system.record_ticks) + 1, system.scn.max_abs,
                     system.tb.seconds, system.stop, storage)


def _step(stepper, progress) -> None:
    # the loop makes no reference cycles: without the cyclic collector's passes over every
    # object made since the last (in the Python loop, the rows handed to the recording) a run
    # costs the same per step
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        stepper.run(progress)
    finally:
        if gc_was_enabled:
            gc.enable()


def run(system, progress=None, tee=None, storage=None) -> Run:
    """Co-simulate a planned system. ``progress(fraction)`` is called as it goes;
    ``tee(sink, system)`` returns a recorder to use in place of the run's own (it must call
    that one); ``storage`` (a ``rows_file.RowsFile``): the rows are recorded there, where
    another process reads them (``run --isolate``'s parent), and the Run's arrays are
    views of it."""
    wall0 = _time.perf_counter()
    status, error = "complete", None
    sink = recording = _recording(system, storage)
    if tee is not None:
        sink = tee(sink, system)
    stepper, instances, extra = None, {}, {}
    fmu_access.clear_pending_interrupt()     # one held by another run's last calls is not this run's
    try:
        try:
            instances = start_instances(system)
            _attach(system, instances)
            stepper = Stepper(system.nodes, system.links, system.stop, system.tb.ticks_per_second,
                              system.gauss_seidel, system.order, system.record, system.record_ticks, sink)
            _step(stepper, progress)
        except InputError:
            raise
        except KeyboardInterrupt:
            status, error = "interrupted", "interrupted by the user"
        except DivergenceError as exc:
            status, error = "diverged", str(exc)
        except EndRequested as exc:
            status, error = "terminated", str(exc)
            extra["terminated_by"] = {"instance": exc.instance, "time": exc.time}
        except PipoError as exc:
            status, error = "failed", str(exc)
            if isinstance(exc, FmuCallError) and exc.messages:     # the FMU's words in full (a traceback)
                extra["fmu_messages"] = {"instance": exc.instance, "messages": exc.messages}
        if status in ("interrupted", "terminated", "failed") and stepper is not None:
            _record_stop(stepper)
    finally:
        close_instances(instances)
    if stepper is not None:
        extra["loop"] = "compiled" if getattr(stepper, "compiled", False) else "python"   # compiled_loop
    steps = dict(zip(system.names, stepper.steps)) if stepper else {n: 0 for n in system.names}
    t = system.tb.seconds_of(recording.written_ticks())
    data = recording.rows()
    return Run(t, {label: data[:, j] for j, label in enumerate(recording.labels)}, steps, status, error,
               _time.perf_counter() - wall0, extra)


def _record_stop(stepper) -> None:
    """The rows up to the last completed communication point (``Stepper.record_stop``); a
    non-finite value there ends the recording, the run's status stays."""
    try:
        stepper.record_stop()
    except DivergenceError:
        pass

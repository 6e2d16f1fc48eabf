"""FMI 2.0 co-simulation wrappers (pythonfmu) around the pure model classes.

Standard library and pythonfmu only: this module is bundled into every FMU. Each FMU is
described by a table of variables (one row: name, type, causality, variability, start,
description with unit) and three small functions: ``create`` builds the model from the
parameter values, ``publish`` copies its state to the outputs (at initialisation), ``step``
advances it and leaves the outputs published. The class factory turns that table into an
``Fmi2Slave`` subclass that:

- refuses invalid parameters at ``exitInitializationMode`` with one error-level logged
  message naming every bad parameter; every later ``doStep`` then fails (``fmi2Discard``).
  No Python exception ever reaches pythonfmu: its C++ exception handling corrupts the
  host's memory (a later crash in the garbage collector), so errors are logged instead;
- never lets an exception escape ``doStep``: the traceback is logged at error level and the
  step returns ``fmi2Discard``; every later ``doStep`` fails the same way without running;
- lets a model's ``step`` return its own doStep for the steps that follow (a callable of
  the time and the step size, s, returning True or passing other cases back to the class's
  ``do_step``, with the exception if one was raised): pythonfmu then calls that directly,
  without the class's checks and its call of ``step`` (the plant's compiled step, one
  Python frame in place of three or four). An exception sends the step back through the
  class's ``do_step``, which runs it again (the own step writes nothing before it has
  finished) and logs the failure if it fails again; a KeyboardInterrupt is raised again in
  the class's ``do_step``, where a host's wrapper of that method (the orchestrator's
  guard) holds it. A failure, a retune and ``terminate`` put the class's back
  (``class_step``, bound in ``__init__``);
- checks that the bundled helper code it imported is the code it was built with (a digest
  of the helper package), so two FMUs whose helpers clash in one interpreter are detected;
- keeps the experiment's start time from ``setupExperiment`` as ``experiment_start`` (s),
  for models whose outputs at initialisation are those at that time (``Excitation``);
- answers ``fmi2GetReal`` and ``fmi2SetReal`` from tables made once per class, in place of
  pythonfmu's generic walk over its variable dictionary (a lookup, a type check and two
  Python calls per variable, on every call): a get is one C-level attribute read per value
  into the list pythonfmu needs, a set is one function per pattern of value references,
  compiled on first use, that assigns the values in one statement. A value reference that
  is not a Real variable is logged at error level and fails the instance, never raised;
- answers the Integer, Boolean and String getters and setters with pythonfmu's, guarded the
  same way (a wrong value reference or type fails the instance instead of raising);
- refuses what FMI 2.0 forbids, logged at error level and failing the instance (pythonfmu
  can return no fmi2Error without an exception, which would corrupt the host): setting an
  output, a local, or a fixed parameter once initialisation has ended (``settable``); a
  doStep with a step size that is not > 0 (NaN too) or after ``fmi2Terminate``; and
  fmi2GetFMUstate / fmi2SetFMUstate, which these FMUs do not declare (pythonfmu's own would
  save the variables only, not the model's internal state).
"""
from __future__ import annotations

import operator
import os
import traceback
from collections import namedtuple

from pythonfmu import Boolean, Fmi2Slave, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability

from .. import excitation, ideal, pipo, plant, servo
from ..errors import InputValueError, ParameterError
from .digest import package_digest

Var = namedtuple("Var", "name kind causality variability start description")
_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# Digest of the helper code as imported, taken once when this module is first imported: every
# model module is imported above, so this is the code in memory even if the folder it was
# loaded from (an FMU's extraction folder) is later deleted.
LOADED_DIGEST = package_digest(_PACKAGE_DIR)


def param(name, start, description, kind="Real", variability="fixed"):
    return Var(name, kind, "parameter", variability, start, description)


def inp(name, start, description, kind="Real"):
    return Var(name, kind, "input", "continuous" if kind == "Real" else "discrete", start, description)


def out(name, description, variability="continuous"):
    return Var(name, "Real", "output", variability, 0.0, description)


Spec = namedtuple("Spec", "description variables create step publish experiment retune")


def settable(var, running: bool) -> bool:
    """Whether FMI 2.0 lets a host set ``var``: an input or a tunable parameter at any time,
    a fixed parameter only before the end of initialisation (``running`` False), never an
    output or a local."""
    if var.causality == "input" or (var.causality == "parameter" and var.variability == "tunable"):
        return True
    return var.causality == "parameter" and not running


def _type_problem(variables, vrs, kind: str) -> str | None:
    """Why value references ``vrs`` are not all ``kind`` variables of this FMU, or None."""
    for vr in vrs:
        if not (isinstance(vr, int) and 0 <= vr < len(variables)) or variables[vr].kind != kind \
                or not variables[vr].name.isidentifier():
            return f"value reference {vr} is not a{'n' if kind[0] in 'AEIOU' else ''} {kind} variable of this FMU"
    return None


def _setting_problem(variables, vrs, kind: str, running: bool) -> str | None:
    """Why a set of ``kind`` variables ``vrs`` is refused (a value reference that is not a
    ``kind`` variable of this FMU, or one FMI 2.0 does not let a host set now), or None."""
    problem = _type_problem(variables, vrs, kind)
    if problem is not None:
        return problem
    for vr in vrs:
        var = variables[vr]
        if not settable(var, running):
            what = (f"a {var.variability} parameter, set only before initialisation ends" if var.causality == "parameter"
                    else f"an {var.causality}" if var.causality == "output" else f"a {var.causality} variable")
            return f"'{var.name}' is {what}"
    return None


def _real_tables(variables, tunable) -> tuple:
    """(getters, setter factory) of ``make_slave_class``'s fast ``get_real``/``set_real``:
    ``getters[vr]`` reads the Real variable of value reference ``vr`` (None for another
    type); ``setter_for(vrs, running)`` compiles the function that assigns a list of values
    to the variables ``vrs`` (a string, why not, if one is not a Real variable or may not be
    set now: ``settable``), marking a retune when one of them is tunable. Value references
    follow registration order (pythonfmu)."""
    names = [v.name if v.kind == "Real" else None for v in variables]
    getters = tuple(operator.attrgetter(name) if name else None for name in names)

    def setter_for(vrs: tuple, running: bool):
        problem = _setting_problem(variables, vrs, "Real", running)
        if problem is not None:
            return problem
        if not vrs:
            return lambda slave, values: None
        body = f"    {', '.join('slave.' + names[vr] for vr in vrs)}, = values"
        if any(names[vr] in tunable for vr in vrs):
            body += "\n    slave.needs_retune = True\n    slave.do_step = slave.class_step"
        namespace: dict = {}
        exec(f"def set_reals(slave, values):\n{body}\n", namespace)
        return namespace["set_reals"]
    return getters, setter_for


def make_slave_class(class_name: str, spec: Spec, expected_digest: str | None = None, module: str = __name__):
    """Build the ``Fmi2Slave`` subclass named ``class_name`` (defined in ``module``) from ``spec``."""
    bundle_problem = None
    if expected_digest is not None:
        found = LOADED_DIGEST
        if found != expected_digest:
            bundle_problem = (f"{class_name}: bundled helper code mismatch: the imported package at "
                              f"{_PACKAGE_DIR} has digest {found[:12]}, this FMU was built with "
                              f"{expected_digest[:12]} (another FMU with a helper of the same name "
                              f"was loaded first in this process, or the FMU was modified); refusing to run")
    tunable = {v.name for v in spec.variables if v.variability == "tunable"}
    getters, setter_for = _real_tables(spec.variables, tunable)
    setters: dict = {}              # tuple of value references -> compiled setter
    step, retune = spec.step, spec.retune

    def __init__(self, **kwargs):
        Fmi2Slave.__init__(self, **kwargs)
        self.model = None
        self.experiment_start = 0.0
        self.failed = False
        self.terminated = False
        self.needs_retune = False
        self.refusing = False        # the last step refused its input (InputValueError): said once
        # the doStep pythonfmu finds on the instance: the class's, bound once (a model's own
        # takes its place), made here and then only assigned: an instance whose __dict__ is
        # read or popped leaves CPython's inline-values layout, and every attribute access
        # of its model code gets slower (0.9 us a step of the ideal actuator)
        self.class_step = self.do_step = type(self).do_step.__get__(self)
        self.class_get_real = self.get_real = type(self).get_real.__get__(self)    # the same for fmi2GetReal
        for v in spec.variables:
            setattr(self, v.name, v.start)
            kwargs_v = dict(causality=getattr(Fmi2Causality, v.causality),
                            variability=getattr(Fmi2Variability, v.variability),
                            description=v.description)
            if v.causality == "output":
                kwargs_v["initial"] = Fmi2Initial.calculated
            setter = None
            if v.name in tunable:
                setter = _retuning_setter(self, v.name)
            self.register_variable(_KINDS[v.kind](v.name, setter=setter, **kwargs_v))

    def fail(self, message):
        self.failed = True
        self.do_step = self.class_step
        self.log(message, Fmi2Status.error)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.experiment_start = float(start_time)

    def enter_initialization_mode(self):
        self.get_real = init_get_real.__get__(self)      # the outputs' initial values, until exit

    def init_get_real(self, vrs):
        """fmi2GetReal in Initialization Mode: the calculated outputs as they would start
        with the parameters and inputs set so far (FMI 2.0 lets a host read its initial
        unknowns there; they read 0), from a model made for the reading and not kept."""
        if self.model is None and not self.failed and bundle_problem is None:
            try:
                self.model = spec.create(self)
                spec.publish(self)
            except Exception:        # invalid parameters: said at exit_initialization_mode, which refuses them
                pass
            finally:
                self.model = None
        return get_real(self, vrs)

    def exit_initialization_mode(self):
        if bundle_problem is not None:
            self.fail(bundle_problem)
            return
        self.get_real = self.class_get_real
        try:
            self.model = spec.create(self)
            spec.publish(self)
        except ParameterError as exc:
            self.fail(f"{self.instance_name} ({class_name}): invalid parameters: {exc}")
        except Exception:
            self.fail(f"{self.instance_name} ({class_name}): initialisation failed:\n{traceback.format_exc()}")

    def do_step(self, current_time, step_size, raised=None):
        if raised is not None and not isinstance(raised, Exception):
            raise raised       # an interrupt in the model's own doStep: here, where a host's guard expects it
        if self.failed or self.model is None:
            return False
        if self.terminated or not step_size > 0.0:      # NaN too
            self.fail(f"{self.instance_name} ({class_name}) at t = {current_time!r} s: "
                      + ("fmi2DoStep after fmi2Terminate" if self.terminated
                         else f"communication step size {step_size!r} s: it must be > 0"))
            return False
        try:
            if self.needs_retune:
                self.needs_retune = False
                retune(self)
            own = step(self, current_time, step_size)
            self.refusing = False
            if own is not None and not self.failed:
                self.do_step = self.wrap_own_step(own)      # pythonfmu calls it from the next step on
            return True
        except ParameterError as exc:
            self.fail(f"{self.instance_name} ({class_name}) at t = {current_time!r} s: invalid parameters: {exc}")
        except InputValueError as exc:      # a bad sample: held over, said once per run of them
            spec.publish(self)              # the command as the model holds it
            if not self.refusing:
                self.log(f"{self.instance_name} ({class_name}) at t = {current_time!r} s: {exc}", Fmi2Status.warning)
            self.refusing = True
            return True
        except Exception:
            self.fail(f"{self.instance_name} ({class_name}) at t = {current_time!r} s: doStep failed:\n"
                      f"{traceback.format_exc()}")
        return False

    def terminate(self):
        self.terminated = True
        self.do_step = self.class_step
        Fmi2Slave.terminate(self)

    def get_real(self, vrs):
        try:
            return [getters[vr](self) for vr in vrs]
        except Exception:          # a value reference that is not a Real variable: fail, never raise
            self.fail(f"{self.instance_name} ({class_name}): fmi2GetReal of value references {list(vrs)}: "
                      "not all are Real variables of this FMU")
            return [0.0] * len(vrs)

    def set_real(self, vrs, values):
        key = (tuple(vrs), self.model is not None)
        assign = setters.get(key)
        if assign is None:
            assign = setter_for(*key)
            if isinstance(assign, str):
                self.fail(f"{self.instance_name} ({class_name}): fmi2SetReal of value references {list(vrs)} "
                          f"refused: {assign}")
                return
            setters[key] = assign
        assign(self, values)

    def _typed_get(self, kind, vrs):
        problem = _type_problem(spec.variables, list(vrs), kind)
        if problem is None:
            try:
                return _unguarded(f"get_{kind.lower()}")(self, vrs)
            except Exception as exc:     # never raised into pythonfmu (module docstring)
                problem = f"{type(exc).__name__}: {exc}"
        self.fail(f"{self.instance_name} ({class_name}): fmi2Get{kind} of value references {list(vrs)}: {problem}")
        return [_DEFAULTS[kind]] * len(vrs)

    def _typed_set(self, kind, vrs, values):
        problem = _setting_problem(spec.variables, list(vrs), kind, self.model is not None)
        if problem is None:
            try:
                _unguarded(f"set_{kind.lower()}")(self, vrs, values)
                return
            except Exception as exc:
                problem = f"{type(exc).__name__}: {exc}"
        self.fail(f"{self.instance_name} ({class_name}): fmi2Set{kind} of value references {list(vrs)} refused: "
                  f"{problem}")

    def _get_fmu_state(self):
        self.fail(f"{self.instance_name} ({class_name}): fmi2GetFMUstate: this FMU does not declare "
                  "canGetAndSetFMUstate (its model's internal state is not in its variables)")
        return {}

    def _set_fmu_state(self, state):
        self.fail(f"{self.instance_name} ({class_name}): fmi2SetFMUstate: this FMU does not declare "
                  "canGetAndSetFMUstate")

    def _fmu_state_to_bytes(state):         # pythonfmu's json would raise on what it cannot write
        return b"{}"

    def _fmu_state_from_bytes(data):        # nor read: the state, if set, then fails the instance
        return {}

    namespace = dict(
        __init__=__init__, fail=fail, setup_experiment=setup_experiment, enter_initialization_mode=enter_initialization_mode,
        exit_initialization_mode=exit_initialization_mode, do_step=do_step, terminate=terminate,
        get_real=get_real, set_real=set_real, _get_fmu_state=_get_fmu_state, _set_fmu_state=_set_fmu_state,
        _fmu_state_to_bytes=staticmethod(_fmu_state_to_bytes), _fmu_state_from_bytes=staticmethod(_fmu_state_from_bytes),
        **{f"get_{kind.lower()}": _typed(_typed_get, kind) for kind in ("Integer", "Boolean", "String")},
        **{f"set_{kind.lower()}": _typed(_typed_set, kind) for kind in ("Integer", "Boolean", "String")},
        description=spec.description, author="pipo-cosim", version=(expected_digest or "dev")[:12],
        default_experiment=DefaultExperiment(*spec.experiment),
        # a host that times the FMU's Python (``pipo-cosim bench``) puts its wrapper here
        wrap_own_step=staticmethod(lambda own: own),
        __module__=module,
    )
    return type(class_name, (Fmi2Slave,), namespace)


_DEFAULTS = {"Integer": 0, "Boolean": False, "String": ""}


def _unguarded(name: str):
    """pythonfmu's own ``Fmi2Slave`` method, without a host's wrapper of it (a master may wrap
    the base class's getters and setters to catch what they raise: these wrappers catch it
    themselves, to fail the instance)."""
    fn = getattr(Fmi2Slave, name)
    return getattr(fn, "__wrapped__", fn)


def _typed(method, kind: str):
    """``method`` of one FMI type, as pythonfmu calls it (``get_integer(vrs)``, ...)."""
    return lambda self, *args: method(self, kind, *args)


def _retuning_setter(slave, name):
    def setter(value):
        setattr(slave, name, value)
        slave.needs_retune = True
        slave.do_step = slave.class_step
    return setter


def _values(slave, prefix, n):
    return [getattr(slave, f"{prefix}{i}") for i in range(1, n + 1)]


# ---------------------------------------------------------------- Plant{n}DOF

def plant_defaults(n: int):
    """Per-floor defaults (m kg, k N/m, c N s/m): n = 1 the paper's SDOF case (Fig. 5-6:
    wn = 20.1 rad/s, zeta = 0.01 with m = 1 kg); n >= 2 the paper's numerical chain
    (Fig. 13-15: m = 1 kg, k = 100 N/m, c = 0.1 N s/m on every floor)."""
    if n == 1:
        wn, zeta = 20.1, 0.01
        return [1.0], [wn * wn], [2.0 * zeta * wn]
    return [1.0] * n, [100.0] * n, [0.1] * n


def plant_spec(n: int) -> Spec:
    m, k, c = plant_defaults(n)
    floors = range(1, n + 1)
    variables = (
        [param(f"m{i}", m[i - 1], f"mass of floor {i} (kg)") for i in floors]
        + [param(f"k{i}", k[i - 1], f"stiffness between floor {i} and {'the actuator' if i == 1 else f'floor {i - 1}'} (N/m)") for i in floors]
        + [param(f"c{i}", c[i - 1], f"damping between floor {i} and {'the actuator' if i == 1 else f'floor {i - 1}'} (N s/m)") for i in floors]
        + [param(f"x{i}_start", 0.0, f"initial displacement of floor {i} (m)") for i in floors]
        + [param(f"v{i}_start", 0.0, f"initial velocity of floor {i} (m/s)") for i in floors]
        + [inp("u", 0.0, "actuator displacement at the base of spring k1 (m); extrapolated over a step with slope du"),
           inp("du", 0.0, "actuator velocity (m/s), held over a step"),
           inp("xg", 0.0, "ground displacement under the actuator's base (m): k1 and c1 act on x1 - (xg + u); "
                          "extrapolated over a step with slope vg"),
           inp("vg", 0.0, "ground velocity (m/s), held over a step")]
        + [inp(f"d{i}", 0.0, f"external force on floor {i} (N), held over a step") for i in floors]
        + [out(f"x{i}", f"absolute displacement of floor {i} (m)") for i in floors]
        + [out(f"v{i}", f"velocity of floor {i} (m/s)") for i in floors]
        + [out(f"a{i}", f"acceleration of floor {i} (m/s^2)") for i in floors]
    )
    force_names = [f"d{i}" for i in floors]

    def create(s):
        return plant.ShearChain(_values(s, "m", n), _values(s, "k", n), _values(s, "c", n),
                                [getattr(s, f"x{i}_start") for i in floors],
                                [getattr(s, f"v{i}_start") for i in floors])

    # the state is the outputs x_i, v_i themselves: each step is the model's compiled step
    # (ShearChain.compiled_step) bound to these attributes, reading the state and the
    # inputs from the slave and writing back (x, v, a)
    state = [f"x{i}" for i in floors] + [f"v{i}" for i in floors]
    attributes = (tuple(state + ["u", "du"] + force_names + ["xg", "vg"]), tuple(state + [f"a{i}" for i in floors]))

    def step(s, t, h):
        if h != s.plant_h:          # a new step size: compiled for it
            s.plant_h, s.plant_step = h, s.model.compiled_step(h, attributes)
            s.plant_step(s)
            return None
        s.plant_step(s)             # the second step of this size: the same step, bound, from now on
        return s.model.compiled_step(h, attributes, (s, s.class_step))

    out_names = [(f"x{i}", f"v{i}", f"a{i}") for i in floors]

    def publish(s):       # the accelerations with the inputs as the host set them (u, xg, d at the start)
        state = s.model.state
        acc = s.model.accelerations(s.u, s.du, [getattr(s, f) for f in force_names], s.xg, s.vg)
        for i, (x, v, a) in enumerate(out_names):
            setattr(s, x, state[i])
            setattr(s, v, state[n + i])
            setattr(s, a, acc[i])
        s.plant_h = None

    description = (f"{n}-DOF shear chain (paper eq. 10-13{'; eq. 1 for one floor' if n == 1 else ''}) on a series "
                   "displacement actuator u through spring k1 and damper c1; the actuator's base moves with "
                   "the ground xg. Exact integration with u and xg extrapolated linearly at slopes du and vg "
                   "and forces d held over each communication step.")
    return Spec(description, variables, create, step, publish, (0.0, 10.0, 1e-3, None), None)


# ---------------------------------------------------------------- PIPOController

def controller_spec() -> Spec:
    modes = range(1, pipo.N_MODES + 1)
    variables = (
        [param(f"omega{i}", 20.1 if i == 1 else 0.0, f"natural frequency targeted by PIPO filter {i} (rad/s)",
               variability="tunable") for i in modes]
        + [param(f"g{i}", 0.1 if i == 1 else 0.0, f"gain of PIPO filter {i} (-): stable for 0 < g < 1 (eq. 9); 0 = off",
                 variability="tunable") for i in modes]
        + [param("zeta_f", 0.3, "damping ratio of the PIPO filters (-), eq. 5", variability="tunable"),
           param("discretization", pipo.TUSTIN, "1 = Tustin pre-warped at each omega_i, 2 = exact (ZOH input)",
                 kind="Integer"),
           param("ma_window", 1, "moving-average window on the measured x (samples); 1 = off", kind="Integer"),
           param("ramp_time", 0.0, "raised-cosine switch-on time when enable becomes true (s); 0 = instant"),
           param("u_limit", 1.0, "command saturation |u_cmd| <= u_limit (m)", variability="tunable"),
           inp("x", 0.0, "measured displacement of floor 1 (m), sampled at each communication point"),
           inp("enable", True, "controller on; a rising edge starts the ramp", kind="Boolean"),
           out("u_cmd", "actuator displacement command (m), held over the sample", "discrete"),
           out("du_cmd", "rate of the command (m/s): the filters' own rate, consistent with u_cmd", "discrete")]
        + [out(f"u_mode{i}", f"output of PIPO filter {i} before ramp and saturation (m)", "discrete") for i in modes]
    )

    def create(s):
        return pipo.PIPOController(_values(s, "omega", pipo.N_MODES), _values(s, "g", pipo.N_MODES), s.zeta_f,
                                   s.discretization, s.ma_window, s.ramp_time, s.u_limit)

    def retune(s):
        s.model.retune(_values(s, "omega", pipo.N_MODES), _values(s, "g", pipo.N_MODES), s.zeta_f, s.u_limit)

    # publishing written out for the output names: one statement per group, no loop
    publishing = ("    s.u_cmd, s.du_cmd = model.u, model.du\n"
                  f"    {', '.join(f's.u_mode{i}' for i in modes)}, = model.u_modes\n")
    namespace: dict = {}
    exec("def publish(s):\n    model = s.model\n" + publishing +
         "def step(s, t, h):\n    model = s.model\n    model.sample(t, h, s.x, s.enable)\n" + publishing, namespace)
    publish, step = namespace["publish"], namespace["step"]

    description = ("SIMO PIPO controller (paper eq. 14-21): up to four PIPO filters H_i(s) = g_i (2 zf w_i s + "
                   "w_i^2) / (s^2 + 2 zf w_i s + w_i^2) (eq. 5) on the measured floor-1 displacement, summed into "
                   "the actuator command; digital, sampled at its communication step.")
    return Spec(description, variables, create, step, publish, (0.0, 10.0, 1e-3, None), retune)


# ---------------------------------------------------------------- actuators

def _actuator_ports():
    return [inp("u_cmd", 0.0, "displacement command (m)"),
            inp("du_cmd", 0.0, "rate of the command (m/s), used as velocity feed-forward"),
            out("u", "actuator displacement (m)"),
            out("du", "actuator velocity (m/s)")]


def _actuator_publish(s):
    s.u, s.du = s.model.u, s.model.du


def _actuator_step(s, t, h):
    model = s.model
    model.step(h, s.u_cmd, s.du_cmd)
    s.u, s.du = model.u, model.du


def servo_spec() -> Spec:
    defaults = servo.Servo()
    docs = dict(kp=("proportional gain, speed command per position error (1/s)", "tunable"),
                ki=("integral gain (1/s^2)", "tunable"),
                kd=("derivative gain on the error rate du_cmd - du (-)", "tunable"),
                kff=("velocity feed-forward weight on du_cmd (-)", "tunable"),
                deadband=("dead band: speed commands below it give no motion (m/s)", "tunable"),
                v_max=("speed saturation (m/s)", "tunable"),
                tau_v=("time constant of the motor's speed loop (s)", "fixed"),
                stroke=("stroke limit |u| <= stroke (m)", "fixed"),
                internal_step=("longest internal sub-step (s)", "fixed"))
    variables = [param(name, defaults.params[name], text, variability=var)
                 for name, (text, var) in docs.items()] + _actuator_ports()

    def create(s):
        return servo.Servo(**{name: getattr(s, name) for name in servo.PARAMETERS})

    def retune(s):
        new = servo.Servo(**{name: getattr(s, name) for name in servo.PARAMETERS})
        new.u, new.du, new.integral = s.model.u, s.model.du, s.model.integral
        s.model = new

    description = ("Linear servo actuator in speed mode: PID position loop -> dead band -> speed saturation -> "
                   "first-order speed loop -> stroke limits, sub-stepped internally.")
    return Spec(description, variables, create, _actuator_step, _actuator_publish, (0.0, 1.0, 1e-3, None), retune)


def ideal_spec() -> Spec:
    description = "Ideal actuator: u = u_cmd, du = du_cmd (published at the end of each step)."
    return Spec(description, _actuator_ports(), lambda s: ideal.Ideal(), _actuator_step, _actuator_publish,
                (0.0, 1.0, 1e-3, None), None)


# ---------------------------------------------------------------- Excitation

_EXCITATION_DOCS = dict(
    kind=("Integer", "signal: 1 sine, 2 chirp, 3 band-limited white noise, 4 Kanai-Tajimi ground motion, "
                     "5 CSV table, 6 half-sine pulse (-)"),
    amplitude=("Real", "peak (kinds 1, 2, 6) or RMS (kinds 3, 4) amplitude (unit of y, e.g. m)"),
    offset=("Real", "added to the signal at all times (unit of y)"),
    start_time=("Real", "the signal is offset + 0 before this time (s)"),
    frequency=("Real", "sine frequency (Hz)"),
    phase=("Real", "phase of the sine and the chirp at the start (rad)"),
    f_start=("Real", "chirp: frequency at the start (Hz)"),
    f_stop=("Real", "chirp: frequency at the end of the sweep, held after it (Hz)"),
    duration=("Real", "chirp: sweep duration; pulse: pulse length (s)"),
    sweep=("Integer", "chirp: 0 linear, 1 logarithmic (exponential) frequency sweep (-)"),
    seed=("Integer", "noise and ground motion: seed of the random phases (-)"),
    bandwidth=("Real", "noise: flat spectrum up to this frequency; ground motion: cut-off (Hz)"),
    record_length=("Real", "noise and ground motion: the signal repeats after this time; line spacing 1/record_length (s)"),
    omega_g=("Real", "Kanai-Tajimi soil frequency (rad/s)"),
    zeta_g=("Real", "Kanai-Tajimi soil damping ratio (-)"),
    t_rise=("Real", "ground motion envelope: quadratic rise time (s)"),
    t_strong=("Real", "ground motion envelope: duration of the strong phase (s)"),
    t_decay=("Real", "ground motion envelope: time constant of the exponential decay (s)"),
    file=("String", "table: CSV file of time (s), value rows; relative to the host's working directory (path)"),
)


def excitation_spec() -> Spec:
    defaults = excitation.PARAMETERS
    variables = ([param(name, (int(defaults[name]) if kind == "Integer" else defaults[name]), text, kind=kind)
                  for name, (kind, text) in _EXCITATION_DOCS.items()]
                 + [out("y", "the signal (unit of y, e.g. m for a ground displacement)"),
                    out("dy", "exact rate of y (unit of y per s, e.g. m/s)")])
    names = list(_EXCITATION_DOCS)

    def create(s):
        model = excitation.Excitation(**{name: getattr(s, name) for name in names})
        model.reset(s.experiment_start)
        return model

    def publish(s):
        s.y, s.dy = s.model.y, s.model.dy

    def step(s, t, h):
        s.model.step(t, h)
        publish(s)

    description = ("Signal source y(t) with its exact rate dy: sine, chirp, band-limited white noise, "
                   "Kanai-Tajimi ground motion with an envelope, CSV table, half-sine pulse; outputs at the end "
                   "of each step, a pure function of time (seeded noise is the same whatever the step).")
    return Spec(description, variables, create, step, publish, (0.0, 10.0, 1e-3, None), None)


def spec_for(fmu_name: str) -> Spec:
    """The spec of a built FMU by model name: ``Plant{n}DOF``, ``PIPOController``, ..."""
    if fmu_name.startswith("Plant") and fmu_name.endswith("DOF"):
        return plant_spec(int(fmu_name[5:-3]))
    return {"PIPOController": controller_spec, "ServoActuator": servo_spec, "IdealActuator": ideal_spec,
            "Excitation": excitation_spec}[fmu_name]()

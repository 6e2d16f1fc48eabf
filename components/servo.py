"""Linear servo actuator in speed mode with a PID position loop and a dead band.

Standard library only: this module runs inside the ServoActuator FMU.

Model (the paper's experiment, Sec. 4: a linear servo motor driven in speed mode by a PID
loop; its residual vibration is put down to the motor's dead band):

- position loop: ``e = u_cmd - u`` (m), speed command
  ``v_cmd = kff du_cmd + kp e + ki integral(e) + kd e'`` (m/s) with ``e' = du_cmd - du``;
- dead band: ``|v_cmd| < deadband`` (m/s) gives no motion (command set to 0);
- speed saturation at ``v_max`` (m/s); the integrator is frozen while saturated or inside
  the dead band (anti-windup);
- first-order speed loop: ``tau_v dv/dt + v = v_cmd`` (tau_v in s), ``du = v``;
- stroke limits ``|u| <= stroke`` (m): at a limit the motor stops.

Over one communication step the inputs are held (``u_cmd`` and ``du_cmd``) and the model
advances in equal sub-steps no longer than ``internal_step`` (s): the speed loop exactly
(exponential), position by the trapezoidal rule, the integrator by the rectangle rule.
"""
from __future__ import annotations

import math

from .errors import ParameterError, check

MAX_SUBSTEPS = 100_000      # sub-steps in one communication step: more is a typo, not a model (hours a step)
PARAMETERS = ("kp", "ki", "kd", "kff", "deadband", "v_max", "tau_v", "stroke", "internal_step")


def validate_servo(p: dict) -> None:
    problems: list = []
    for name in PARAMETERS:
        check(problems, math.isfinite(p[name]), f"{name} = {p[name]!r} must be finite")
    for name in ("kp", "ki", "kd", "kff", "deadband"):
        check(problems, not p[name] < 0.0, f"{name} = {p[name]!r} must be >= 0")
    for name, unit in (("v_max", "m/s"), ("tau_v", "s"), ("stroke", "m"), ("internal_step", "s")):
        check(problems, p[name] > 0.0, f"{name} = {p[name]!r} {unit} must be > 0")
    if problems:
        raise ParameterError(problems)


class Servo:
    """PID (speed mode) + dead band + speed saturation + first-order speed loop + stroke.

    Gains: ``kp`` (1/s), ``ki`` (1/s^2), ``kd`` (dimensionless), ``kff`` (velocity
    feed-forward weight on ``du_cmd``). See the module docstring for the equations.
    """

    def __init__(self, kp=150.0, ki=0.0, kd=0.0, kff=1.0, deadband=0.0, v_max=1.0, tau_v=0.005,
                 stroke=0.1, internal_step=1e-4):
        self.params = dict(kp=float(kp), ki=float(ki), kd=float(kd), kff=float(kff), deadband=float(deadband),
                           v_max=float(v_max), tau_v=float(tau_v), stroke=float(stroke),
                           internal_step=float(internal_step))
        validate_servo(self.params)
        self.__dict__.update(self.params)
        self._plans: dict = {}       # step h (s) -> its step function (``step_function``)
        self.reset()

    def reset(self) -> None:
        self.u = 0.0      # actuator displacement (m)
        self.du = 0.0     # actuator velocity (m/s)
        self.integral = 0.0  # integral of the position error (m s)
        self.v_cmd = 0.0  # speed command after dead band and saturation (m/s)

    def speed_command(self, u_cmd: float, du_cmd: float) -> float:
        """Speed command (m/s) after dead band and saturation; updates nothing."""
        e = u_cmd - self.u
        v = self.kff * du_cmd + self.kp * e + self.ki * self.integral + self.kd * (du_cmd - self.du)
        if abs(v) < self.deadband:
            return 0.0
        return max(-self.v_max, min(self.v_max, v))

    def step(self, h: float, u_cmd: float, du_cmd: float) -> None:
        """Advance ``h`` s with ``u_cmd`` (m) and ``du_cmd`` (m/s) held (``step_function``)."""
        fn = self._plans.get(h) or self.step_function(h)
        self.u, self.du, self.integral, self.v_cmd = fn(self.u, self.du, self.integral, u_cmd, du_cmd)

    def step_function(self, h: float):
        """The step of ``h`` s as one function of plain floats, made once per ``h``:
        ``f(u, du, integral, u_cmd, du_cmd)`` returns ``(u, du, integral, v_cmd)`` after it.

        Its sub-steps (count, length and speed-loop decay fixed by ``h``) are each
        ``speed_command`` and the update, written out with the parameters as constants
        (``repr`` of a float reads back exactly) and the same operations in the same order,
        so the same numbers; ``abs``, ``min``, ``max`` and ``copysign`` are written as the
        comparisons they make (NaN taking the same branches)."""
        fn = self._plans.get(h)
        if fn is None:
            n = max(1, int(math.ceil(h / self.internal_step - 1e-9)))
            if n > MAX_SUBSTEPS:
                raise ParameterError([f"internal_step = {self.internal_step!r} s makes {n} sub-steps of a "
                                      f"communication step of {h!r} s: at most {MAX_SUBSTEPS} (internal_step >= "
                                      f"{h / MAX_SUBSTEPS!r} s)"])
            dt = h / n
            fn = self._plans[h] = _compile_step(n, dt, math.exp(-dt / self.tau_v), self.params)
        return fn


def _compile_step(n: int, dt: float, decay: float, p: dict):
    """The function of ``Servo.step_function``: ``n`` sub-steps of ``dt`` s, the speed
    loop's decay ``exp(-dt / tau_v)`` over one of them, parameters ``p``."""
    kff, kp, ki, kd, db, vmax, stroke = (repr(p[k]) for k in ("kff", "kp", "ki", "kd", "deadband", "v_max", "stroke"))
    body = ["e = u_cmd - u",
            f"v = {kff} * du_cmd + {kp} * e + {ki} * integral + {kd} * (du_cmd - du)",
            f"if -{db} < v < {db}:",                          # abs(v) < deadband
            "    v_cmd = 0.0",
            "else:",
            f"    v_cmd = v if v < {vmax} else {vmax}",       # max(-v_max, min(v_max, v))
            f"    if not v_cmd > -{vmax}:",
            f"        v_cmd = -{vmax}",
            f"if v_cmd != 0.0 and -{vmax} < v_cmd < {vmax}:",   # anti-windup
            f"    integral += e * {dt!r}",
            f"v_new = v_cmd + (du - v_cmd) * {decay!r}",
            f"u_new = u + 0.5 * (du + v_new) * {dt!r}",
            f"if u_new >= {stroke}:",                         # abs(u_new) >= stroke: copysign
            f"    u_new, v_new = {stroke}, 0.0",
            f"elif u_new <= -{stroke}:",
            f"    u_new, v_new = -{stroke}, 0.0",
            "u, du = u_new, v_new"]
    indent = "        " if n > 1 else "    "
    lines = ["def servo_step(u, du, integral, u_cmd, du_cmd):", "    v_cmd = 0.0"]
    if n > 1:
        lines.append(f"    for _ in range({n}):")
    lines += [indent + line for line in body]
    lines.append("    return u, du, integral, v_cmd")
    namespace: dict = {}
    exec(compile("\n".join(lines), f"<servo step, {n} sub-steps of {dt!r} s>", "exec"), namespace)
    return namespace["servo_step"]

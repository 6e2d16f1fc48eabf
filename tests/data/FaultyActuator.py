from pythonfmu import Fmi2Slave, Real, Integer, Fmi2Causality, Fmi2Variability


class FaultyActuator(Fmi2Slave):
    """Fault injection: an ideal actuator that fails at fail_time (s): mode 1 raises in
    do_step, mode 2 returns False, mode 3 produces NaN."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u_cmd = 0.0
        self.du_cmd = 0.0
        self.u = 0.0
        self.du = 0.0
        self.fail_time = 0.5
        self.fail_mode = 1
        self.register_variable(Real("u_cmd", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        self.register_variable(Real("du_cmd", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        self.register_variable(Real("u", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self.register_variable(Real("du", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Integer("fail_mode", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time:
            if self.fail_mode == 1:
                raise RuntimeError(f"injected fault at t = {current_time}")
            if self.fail_mode == 2:
                return False
            self.u = float("nan")
            return True
        self.u, self.du = self.u_cmd, self.du_cmd
        return True

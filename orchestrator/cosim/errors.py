"""Exception hierarchy: users see one line per error, never a traceback (CLI exit codes)."""
from __future__ import annotations


COMMAND_LINE = "command line"      # where a problem of the options typed is said to be


class PipoError(Exception):
    """Base of every error the orchestrator reports to a user."""

    exit_code = 1


class InputError(PipoError, ValueError):
    """Bad input (scenario, FMU file, command-line override): exit code 2.

    ``problems`` holds every problem found, each naming what is wrong and where.
    """

    exit_code = 2

    def __init__(self, problems, where: str | None = None):
        if isinstance(problems, str):
            problems = [problems]
        self.problems = list(problems)
        self.where = where
        prefix = f"{where}: " if where else ""
        if len(self.problems) == 1:
            text = prefix + self.problems[0]
        else:
            text = prefix + f"{len(self.problems)} problems: " + "; ".join(self.problems)
        super().__init__(text)


class SimulationError(PipoError, RuntimeError):
    """A run failed while simulating (an FMU error, divergence): exit code 1."""

    exit_code = 1


class FmuCallError(SimulationError):
    """An FMI call returned Error or Fatal (or Discard where the step cannot be retried)."""

    def __init__(self, instance: str, function: str, status: str, time: float | None, messages):
        self.instance, self.function, self.status, self.time = instance, function, status, time
        self.messages = list(messages)
        at = f" at t = {time:.9g} s" if time is not None else ""
        own = [m for m in self.messages if m.startswith("[Error]")]  # the FMU's own words first
        first = (own or self.messages)[-1].strip().splitlines()[0] if self.messages else ""
        detail = f": {first}" if first else ""
        super().__init__(f"instance '{instance}': {function} returned {status}{at}{detail}")

    def own_message(self) -> str:
        """The FMU's own last error message (without the level tag), or its last message."""
        own = [m for m in self.messages if m.startswith(("[Error]", "[Fatal]"))] or self.messages
        if not own:
            return ""
        text = own[-1].split("] ", 1)[-1] if own[-1].startswith("[") else own[-1]
        return " | ".join(line.strip() for line in text.splitlines() if line.strip())


class EndRequested(PipoError):
    """An FMU ended the simulation: fmi2DoStep returned fmi2Discard and
    fmi2GetBooleanStatus(fmi2Terminated) is true. The run ends normally at ``time`` (s), the
    start of the step it refused (the last completed communication point)."""

    exit_code = 0

    def __init__(self, instance: str, time: float | None):
        self.instance, self.time = instance, time
        at = f" at t = {time:.9g} s" if time is not None else ""
        super().__init__(f"instance '{instance}' requested the end of the simulation{at} "
                         "(fmi2DoStep returned fmi2Discard with fmi2Terminated true)")

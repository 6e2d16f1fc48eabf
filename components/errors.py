"""Errors raised by the model classes (standard library only)."""


class ParameterError(ValueError):
    """A model parameter has a value the model refuses; the message names the parameter."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


def check(problems: list, ok: bool, message: str) -> None:
    """Append ``message`` to ``problems`` unless ``ok``: gathers every problem at once."""
    if not ok:
        problems.append(message)

"""Errors raised by the model classes (standard library only)."""


class ParameterError(ValueError):
    """A model parameter has a value the model refuses; the message names the parameter."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


class InputValueError(ValueError):
    """An input value the model cannot take (a measurement that is not finite); the message
    names the input."""


def check(problems: list, ok: bool, message: str) -> None:
    """Append ``message`` to ``problems`` unless ``ok``: gathers every problem at once."""
    if not ok:
        problems.append(message)

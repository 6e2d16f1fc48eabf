"""Ideal actuator: the displacement follows the command exactly. Standard library only.

``u = u_cmd`` (m) and ``du = du_cmd`` (m/s), published at the end of each step from the
inputs read at its start (a pure sample-and-hold pass-through).
"""
from __future__ import annotations


class Ideal:
    """Pass-through actuator: ``step`` copies the command to the output."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.u = 0.0
        self.du = 0.0

    def step(self, h: float, u_cmd: float, du_cmd: float) -> None:
        self.u, self.du = u_cmd, du_cmd

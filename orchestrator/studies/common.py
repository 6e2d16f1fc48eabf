"""What every study command uses: scenarios in any format (built-in, TOML, SSP)."""
from __future__ import annotations

from ..interop import READERS
from ..pipo import study
from ..pipo.study import open_system, simulate  # noqa: F401  (re-exported for the studies)


def load_scenario(name_or_path="sdof-paper", **overrides):
    return study.load_scenario(name_or_path, readers=READERS, **overrides)


def read_document(name_or_path) -> tuple:
    return study.read_document(name_or_path, readers=READERS)

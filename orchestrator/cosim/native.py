"""The master's compiled helpers (``_native.c``), each with a pure-Python twin it matches
exactly; ``None`` here where the extension was not built (no C compiler at install time) or
``PIPO_COSIM_NO_NATIVE`` is set, and the twin is used.

- ``csv_text(rows)``: a C-contiguous 2-D float64 array as CSV rows, each value as
  ``"%.17g" % value`` writes it (``results.csv_rows`` is the twin), about 0.04 us a value
  against 0.8 us.
"""
from __future__ import annotations

import os

try:
    if os.environ.get("PIPO_COSIM_NO_NATIVE"):
        raise ImportError("PIPO_COSIM_NO_NATIVE is set")
    from . import _native
except ImportError:
    _native = None

csv_text = _native.csv_text if _native is not None else None


def describe() -> str:
    """One line for reports: whether the compiled helpers are in use."""
    if _native is not None:
        return "compiled helpers in use"
    return "compiled helpers not in use (" + ("PIPO_COSIM_NO_NATIVE set" if os.environ.get("PIPO_COSIM_NO_NATIVE")
                                               else "the extension was not built") + "): pure Python"

"""numpy's set answers without numpy's set routines: ``np.unique`` and ``np.union1d`` import
``numpy.ma`` on their first call (15 ms of a command's time)."""
from __future__ import annotations

import numpy as np


def sorted_once(values: np.ndarray) -> np.ndarray:
    """``values`` sorted, each once: ``np.unique``'s answer (for values without NaN)."""
    values = np.sort(values)
    if len(values) < 2:
        return values
    return values[np.concatenate(([True], values[1:] != values[:-1]))]
